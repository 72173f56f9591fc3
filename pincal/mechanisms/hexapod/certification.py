"""Accuracy certificates of a calibrated hexapod (the glue to :mod:`pincal.certificate`).

What is certified is the *deployed* robot: the controller uses the calibrated
geometry (``calibrated.yaml``) to turn a desired pose ``q`` into readings
``s = IK(g_cal, q)``; the real robot, with its unknown true geometry, goes to
``FK(g_true, s)``. Its pose error at ``q`` is, to first order, ``c(q) z`` with
``z = δp_true − δp_cal`` the physical parameters' deviation (per leg ``l0``,
``a`` (3), ``b`` (3); and the six actuator gains ``k_i`` when the calibration
identified them: they are part of the deployed robot, since they turn readings
into leg lengths) and ``c(q)`` the model's Jacobian at ``g_cal`` and ``q``.
Readings may be in any unit (``l_i = l0_i + k_i s_i``). The measurement rows are
re-linearised at ``g_cal`` too, whatever model produced the calibration
(``physical``, ``placement``, even ``seed60``): the certificate is about the
geometry that was written out.

Measurement frames
    Frames the calibration identified (``instrument_T_base``, ``output_T_target``)
    join ``z`` as nuisance parameters: they move the measured poses, not the
    robot. With the instrument frame identified, a rigid motion of the base
    frame is invisible to the measurements, so the robot's pose error is only
    defined once the base frame is fixed (the gauge), by six exact linear
    equations that hold for the calibrated and for the true geometry alike, so
    that ``z`` satisfies them too. Two choices (``error_frame``):

    * ``"instrument"`` (default): the first session's instrument frame is held
      where the calibration put it (``z``'s six parameters of it are zero), so the
      base frame is the one in which that instrument, at ``calibrated.yaml``'s
      ``instrument_T_base``, sees the robot. The error bounded is the robot's as
      the instrument sees it -- what a user who converts the instrument's poses
      into base poses with ``instrument_T_base`` (README) gets, and the same
      conditioning as a calibration whose frame was known.
    * ``"base"``: calibrate's base frame, the one in which the base joints best
      match the nominal ones (least squares): ``Σ_i δb_i = 0`` and ``Σ_i (b_i,nom −
      b̄_nom) × δb_i = 0`` (the Kabsch fit is the identity). The error then includes
      how uncertain that frame is: on a 48-pose campaign with a pose instrument
      (seed robot, 1 mm errors, 0.01 mm noise) the largest standard deviation of a
      position component at the box's corners is 48 times that of ``"instrument"``
      (docs/certificate.md).

    Likewise when the target frame was identified: ``"instrument"`` holds the target
    frame where the calibration put it (``output_T_target``), so the platform frame is
    the one the target defines -- the error bounded is that of the robot's target as the
    instrument sees it, expressed as the platform frame's -- and ``"base"`` the platform
    joints' best fit to the nominal ones. With positions only the target's orientation is
    not measured, so holding the target frame would fix no rotation of the platform
    frame: the platform frame is then calibrate's under both choices (:func:`held_frames`).
    On the README's campaign (two sessions,
    gains, both frames identified, 106 poses) the 95 % statistical bound is 0.43 mm with
    ``"instrument"`` and 52.8 mm with ``"base"``. The identifiable count stated is
    calibrate's: the rank of the column-scaled weighted Jacobian over all the
    model's parameters (frames and gains included) at relative tolerance 1e-7
    (:mod:`pincal.identify.identifiability`); the gauge equations remove exactly
    the directions that rank misses.

Linearisation remainder (rigorous)
    At fixed readings a parameter deviation ``z`` moves the platform from
    ``(R, t)`` to ``(exp([δω]×) R, t + δt)``. Leg ``i``'s vector changes by
    ``Δ_i = (exp(δω) − I) R a_i + exp(δω) R δa_i + δt − δb_i`` and its length by
    exactly ``δl0_i + s_i δk_i``. Writing ``|v + Δ| − |v| = u·Δ + g`` with
    ``0 <= g <= |Δ⊥|² / (|v| + u·Δ)`` (``Δ⊥`` the part of ``Δ`` across the leg)
    and ``|exp(ω) − I − [ω]×| <= ½|ω|²``, ``|exp(ω) − I| <= |ω|``, the pose error is
    ``e = c z − J_leg⁻¹ n`` with per leg ``|n_i| <= g_i + ½|δω|²|a_i| + |δω||δa_i|``. The
    functionals involved (``|P⊥(R δa_i − δb_i)|``, ``|δa_i|``, ``|δl0_i + s_i δk_i|``,
    frame parameters) are bounded over the consistent set by its principal box;
    ``|δt|``, ``|δω|`` follow from the linear bound and the remainder itself (a
    fixed point, valid by continuity along ``t z``, ``t`` from 0 to 1). The
    weak combinations -- a base joint sliding along its leg with the leg offset
    -- hardly move ``Δ⊥``, which is why this stays small where a bound through
    Hessians in absolute values does not. Measured rows add the composition
    with the frames and with the instrument's rotation error
    (:func:`~pincal.certificate.remainder.rotation_composition_error`), boxes of
    the workspace use enclosures of ``J_leg⁻¹``, the leg lengths and directions over
    the box (:mod:`~pincal.mechanisms.hexapod.cell_bounds`).

The workspace is the geometry's workspace box, restricted to poses whose
readings are within the stroke and whose leg Jacobian condition number is
below ``max_condition`` (as for pose design); the branch and bound proves the
bound over the whole box (a superset).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate import (
    Certificate,
    CertificationProblem,
    InstrumentModel,
    SearchOptions,
    certify_problem,
)
from pincal.certificate.intervals import Interval
from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import WithMeasurementFrames
from pincal.exceptions import InputError
from pincal.identify.problem import build_problem, row_weights
from pincal.instruments import default_targets
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.design import DEFAULT_MAX_CONDITION, hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import inverse_kinematics

__all__ = [
    "certification_problem",
    "certify_hexapod",
    "certify_calibration",
    "instrument_model",
    "physical_hessians",
    "true_pose_errors",
    "gauge_fixed",
]

Array = NDArray[np.float64]
#: Finite-difference step of the Hessians [m or rad].
HESSIAN_STEP = 1e-5


def _physical_jacobian(a: Array, b: Array, R: Array, t: Array,
                       readings: Array | None = None) -> Array:
    """The ``physical`` model's Jacobian (..., 6, 42) for geometries ``a``, ``b`` (..., 6, 3)
    at platform poses ``R`` (..., 3, 3), ``t`` (..., 3) (batched over geometries and poses;
    the same formula as :class:`~pincal.mechanisms.hexapod.error_models.PhysicalModel`);
    with ``readings`` (..., 6) the six gain columns ``J_leg⁻¹ diag(s)`` are appended."""
    aR = np.einsum("...ij,...kj->...ki", R, a)
    v = aR + t[..., None, :] - b
    u = v / np.linalg.norm(v, axis=-1, keepdims=True)
    J_leg = np.concatenate([u, np.cross(aR, u)], axis=-1)  # (..., 6, 6)
    # J = J_leg^-1 M with M block diagonal (leg i's row holds its 7 parameters' terms
    # [1, -u_i^T R, u_i^T]): column block i of J is (J_leg^-1)[:, i] times that row.
    Jinv = np.linalg.inv(J_leg)
    m = np.concatenate([np.ones(u.shape[:-1] + (1,)),
                        -np.einsum("...ki,...ij->...kj", u, R), u], axis=-1)  # (..., 6, 7)
    J = Jinv[..., :, :, None] * m[..., None, :, :]  # (..., 6 [pose], 6 [leg], 7)
    J = J.reshape(J.shape[:-2] + (42,))
    if readings is None:
        return J
    return np.concatenate([J, Jinv * readings[..., None, :]], axis=-1)


def physical_hessians(geometry: HexapodGeometry, readings: Array, poses: Array,
                      step: float = HESSIAN_STEP, *, gains: bool = False) -> Array:
    """Second derivatives (N, 6, P, P) of the pose error at fixed ``readings`` with respect
    to the ``physical`` parameters (P = 42, or 48 with the six ``gains``), at ``geometry``
    (central differences of the Jacobian; ``H[n, i, j, k] = d J[n, i, j] / d p_k``). All
    2P perturbed forward kinematics run as one vectorised Newton iteration started at
    ``poses`` (the unperturbed solutions). Leg lengths are ``l0 + k s`` (readings in the
    geometry's reading unit)."""
    from pincal.rotations import rpy_to_matrix, so3_exp

    poses = np.atleast_2d(poses)
    s = np.asarray(readings, dtype=float)
    n = poses.shape[0]
    P = 48 if gains else 42
    D = np.concatenate([np.eye(P), -np.eye(P)]) * step  # (2P, P)
    d = D[:, :42].reshape(2 * P, 6, 7)
    a = geometry.a_platform[None] + d[:, :, 1:4]  # (2P, 6, 3)
    b = geometry.b_base[None] + d[:, :, 4:7]
    l0 = geometry.leg_offsets[None] + d[:, :, 0]
    if geometry.gains is None and not gains:
        target = l0[:, None, :] + s[None]  # (2P, N, 6)
    else:
        # Gain steps are relative to the gains' size so that they move legs by ~step.
        k = geometry.gain_values[None] + (D[:, 42:] * _gain_scale(geometry, s) if gains else 0.0)
        target = l0[:, None, :] + k[:, None, :] * s[None]
    if gains:
        D = D.copy()
        D[:, 42:] *= _gain_scale(geometry, s)
    R = np.broadcast_to(rpy_to_matrix(poses[:, 3:]), (2 * P, n, 3, 3)).copy()
    t = np.broadcast_to(poses[:, :3], (2 * P, n, 3)).copy()
    aa, bb = a[:, None], b[:, None]  # (2P, 1, 6, 3)
    for _ in range(8):
        aR = np.einsum("knij,kmj->knmi", R, a)
        v = aR + t[..., None, :] - bb
        lengths = np.linalg.norm(v, axis=-1)
        f = lengths - target
        if np.max(np.abs(f)) <= 1e-13:
            break
        u = v / lengths[..., None]
        J_leg = np.concatenate([u, np.cross(aR, u)], axis=-1)
        stp = -np.linalg.solve(J_leg, f[..., None])[..., 0]
        t += stp[..., :3]
        R = so3_exp(stp[..., 3:]) @ R
    J = _physical_jacobian(aa, bb, R, t, np.broadcast_to(s, (2 * P, n, 6)) if gains else None)
    steps = np.abs(np.diagonal(D[:P]))  # per parameter
    H = (J[:P] - J[P:]) / (2 * steps[:, None, None, None])  # (P [k], N, 6, P [j])
    return np.transpose(H, (1, 2, 3, 0))


def _gain_scale(geometry: HexapodGeometry, readings: Array) -> float:
    """Gain step per unit step: one that moves a leg by about one step."""
    smax = float(np.max(np.abs(readings))) if np.size(readings) else 1.0
    return 1.0 / max(smax, 1e-12)


def instrument_model(kind: str, geometry: HexapodGeometry, *,
                     targets_platform: Array | None = None,
                     angle_per_length: float | None = None) -> InstrumentModel:
    """The instrument description; ``points`` defaults to ``pincal simulate``'s targets."""
    if kind == "points" and targets_platform is None:
        targets_platform = default_targets(geometry.characteristic_length())
    return InstrumentModel(kind, targets_platform=targets_platform,
                           angle_per_length=angle_per_length)


# --------------------------------------------------------------------------- the gauge
#: The frames a certificate with an identified instrument frame may bound the pose error in.
ERROR_FRAMES = ("instrument", "base")


def held_frames(identified_frames: Sequence[str], error_frame: str,
                position_only: bool) -> tuple[str, ...]:
    """The identified frames the certificate's gauge holds at their calibrated values
    (``error_frame="instrument"``): the instrument, and the target unless the
    measurements are positions only (the target's orientation is then not measured, so
    holding it fixes no rotation of the platform frame); the others are fixed by their
    joints' best fit to the nominal ones (calibrate's gauge)."""
    if error_frame not in ERROR_FRAMES:
        raise ValueError(f"error_frame {error_frame!r}: expected one of {ERROR_FRAMES}")
    if error_frame == "base":
        return ()
    return tuple(f for f in identified_frames
                 if f == "instrument" or (f == "target" and not position_only))


def frame_note(identified_frames: Sequence[str], error_frame: str, position_only: bool,
               sessions: Sequence[str]) -> str:
    """What a certificate's pose error is measured in, in words (``Certificate.frame_note``):
    the frames :func:`held_frames` holds, the first of several ``sessions`` named, and the
    ones left to calibrate's gauge."""
    held = held_frames(identified_frames, error_frame, position_only)
    where = []
    if "instrument" in held:
        where.append("instrument_T_base" + (f" of session {sessions[0]!r} (the first)"
                                            if len(sessions) > 1 else ""))
    if "target" in held:
        where.append("output_T_target")
    fitted = [{"instrument": "base", "target": "platform"}[f] for f in identified_frames
              if f not in held]
    parts = []
    if where:
        parts.append("as the instrument sees it, at the calibrated " + " and ".join(where))
    if fitted:
        parts.append(f"the {' and '.join(fitted)} frame{'s' if len(fitted) > 1 else ''} "
                     "calibrate's (the joints' best fit to the nominal ones; its own "
                     "uncertainty included)")
    return ("the pose error " + "; ".join(parts)
            + ("; --frame base: in calibrate's frames" if held else ""))


def gauge_equations(nominal: HexapodGeometry, n_params: int,
                    identified_frames: Sequence[str], *, held: Sequence[str],
                    p_robot: int, sessions: int) -> Array:
    """(k, P) rows ``E`` with ``E z = 0`` for every deviation between two geometries in
    the certificate's gauge (module docstring): for a frame in ``held``
    (:func:`held_frames`) its six parameters at zero -- the first session's instrument
    frame (parameters ``p_robot`` .. ``p_robot + 5``), the target frame after the
    ``sessions`` instrument frames --; for another identified frame six equations on its
    joints (the base joints for the instrument, the platform joints for the target:
    their best fit to the nominal ones is the identity, calibrate's gauge)."""
    rows: list[Array] = []
    n_inst = 6 * sessions if "instrument" in identified_frames else 0
    for frame, first, points, offset in (("instrument", p_robot, nominal.b_base, 4),
                                         ("target", p_robot + n_inst, nominal.a_platform, 1)):
        if frame not in identified_frames:
            continue
        E = np.zeros((6, n_params))
        if frame in held:
            E[np.arange(6), first + np.arange(6)] = 1.0
            rows.append(E)
            continue
        centred = points - points.mean(axis=0)
        for i in range(N_LEGS):
            cols = slice(7 * i + offset, 7 * i + offset + 3)
            E[:3, cols] = np.eye(3)  # sum of the deviations
            p = centred[i]
            E[3:, cols] = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        rows.append(E)
    return np.vstack(rows) if rows else np.zeros((0, n_params))


def gauge_basis(E: Array) -> tuple[Array, NDArray[np.int64]]:
    """``N`` (P, P − k) with ``E N = 0`` that keeps ``P − k`` of the parameters as they are
    (the others, chosen by a pivoted QR, follow from the equations); their indices."""
    import scipy.linalg

    P = E.shape[1]
    if E.shape[0] == 0:
        return np.eye(P), np.arange(P)
    _, _, piv = scipy.linalg.qr(E, pivoting=True)
    k = E.shape[0]
    dep = np.sort(piv[:k])
    keep = np.setdiff1d(np.arange(P), dep)
    N = np.zeros((P, P - k))
    N[keep, np.arange(P - k)] = 1.0
    # E_dep z_dep + E_keep z_keep = 0
    N[dep] = -np.linalg.solve(E[:, dep], E[:, keep])
    return N, keep


def gauge_fixed(actual: HexapodGeometry, nominal: HexapodGeometry,
                identified_frames: Sequence[str], *, calibrated: HexapodGeometry | None = None,
                error_frame: str = "instrument", position_only: bool = False
                ) -> HexapodGeometry:
    """``actual`` (its ``instrument_T_base`` / ``output_T_target`` the true frames)
    re-expressed in the certificate's gauge: the robot whose pose errors a certificate of
    a calibration with identified frames bounds. A frame the gauge holds
    (:func:`held_frames`; needs ``calibrated``) moves the robot's frame so that it stands
    where the calibration put it: the base frame so that the instrument sees the robot
    from ``calibrated.instrument_T_base``, the platform frame so that the target is at
    ``calibrated.output_T_target``. Another identified frame moves the robot's frame so
    that its joints best match the nominal ones (calibrate's gauge)."""
    from pincal.error_models.frames import compose_poses
    from pincal.error_models.frames import invert_pose as inverse
    from pincal.mechanisms.hexapod.calibration import fix_gauge
    from pincal.rotations import pose_to_transform

    frames = set(identified_frames)
    if not frames:
        return actual
    held = held_frames(tuple(frames), error_frame, position_only)
    g, I, T = fix_gauge(actual, nominal, actual.instrument_T_base, actual.output_T_target,
                        base="instrument" in frames and "instrument" not in held,
                        platform="target" in frames and "target" not in held)
    if not held:
        return g.replace(instrument_T_base=I, output_T_target=T)
    if calibrated is None:
        raise ValueError("the instrument's gauge needs the calibrated geometry (its frames)")

    def pose(P: Array | None) -> Array:
        return np.zeros(6) if P is None else np.asarray(P, float)

    I, T = pose(I), pose(T)
    if "instrument" in held:
        # D = I_cal^-1 I_true moves the true base frame to where the instrument sees it.
        I_cal = pose(calibrated.instrument_T_base)
        R, t = pose_to_transform(compose_poses(inverse(I_cal), I))
        g, I = g.replace(b_base=g.b_base @ R.T + t), I_cal
    if "target" in held:
        # D = T_true T_cal^-1 moves the true platform frame to where the target defines it.
        T_cal = pose(calibrated.output_T_target)
        Ri, ti = pose_to_transform(inverse(compose_poses(T, inverse(T_cal))))
        g, T = g.replace(a_platform=g.a_platform @ Ri.T + ti), T_cal
    return g.replace(instrument_T_base=I, output_T_target=T)


# --------------------------------------------------------------------------- the problem
class _Layout:
    """Where the parameters sit in ``z`` (full) and how the problem's ``y`` maps to it."""

    def __init__(self, gains: bool, instrument: bool, target: bool, N: Array,
                 sessions: int = 1) -> None:
        self.gains = gains
        self.P_robot = 48 if gains else 42
        k = self.P_robot
        # one instrument frame per measurement session, consecutive (WithMeasurementFrames)
        self.inst = [slice(k + 6 * j, k + 6 * j + 6) for j in range(sessions)] if instrument \
            else []
        k += 6 * sessions if instrument else 0
        self.targ = slice(k, k + 6) if target else None
        k += 6 if target else 0
        self.P_full = k
        self.N = N  # (P_full, P)

    def l0(self, i: int) -> int:
        return 7 * i

    def a(self, i: int) -> slice:
        return slice(7 * i + 1, 7 * i + 4)

    def b(self, i: int) -> slice:
        return slice(7 * i + 4, 7 * i + 7)

    def k(self, i: int) -> int:
        return 42 + i


#: The remainder over a cell starts from an anchor pose at most this many cell widths
#: away per coordinate (:meth:`_Remainder._local_anchors`).
LOCAL_ANCHOR = 2.0


class _Remainder:
    """Rigorous bounds of the linearisation remainder (module docstring)."""

    def __init__(self, calibrated: HexapodGeometry, layout: _Layout,
                 measurements: Measurements, base_poses: Array, weights: Array,
                 comp: NDArray[np.int64], frames: tuple[Array | None, Array | None]) -> None:
        from pincal.rotations import rpy_to_matrix

        self.g = calibrated
        self.L = layout
        self.s = np.asarray(measurements.readings, dtype=float)
        self.x = np.asarray(base_poses, dtype=float)
        self.weights = weights
        self.comp = comp
        I, T = frames
        self.I = None if I is None else np.asarray(I, float)
        self.T = None if T is None else np.asarray(T, float)
        self.t_T = 0.0 if self.T is None else float(np.linalg.norm(self.T[:3]))
        self.a_norm = np.linalg.norm(calibrated.a_platform, axis=1)  # (6,)
        R = rpy_to_matrix(self.x[:, 3:])
        self.R = R
        aR = np.einsum("nij,kj->nki", R, calibrated.a_platform)
        v = aR + self.x[:, None, :3] - calibrated.b_base
        self.lengths = np.linalg.norm(v, axis=-1)
        self.u = v / self.lengths[..., None]
        J_leg = np.concatenate([self.u, np.cross(aR, self.u)], axis=-1)
        self.Gabs = np.abs(np.linalg.inv(J_leg)) * (1 + 1e-12)
        self.J_rows = _physical_jacobian(calibrated.a_platform, calibrated.b_base, R, self.x[:, :3],
                                         self.s if layout.gains else None)  # (n, 6, P_robot)
        # |p_observed - t_I| = |R t_T + t| (the instrument rotation keeps lengths)
        tT = np.zeros(3) if self.T is None else self.T[:3]
        self.lever = np.linalg.norm(np.einsum("nij,j->ni", R, tT) + self.x[:, :3], axis=1)

    # -- functionals of z (full), mapped to the problem's coordinates
    def _to_y(self, F: Array) -> Array:
        return F @ self.L.N

    def _perp_functionals(self, R: Array, u: Array) -> Array:
        """(n, 6 legs, 2, P) rows ``e_j·(R δa_i − δb_i)`` for two unit vectors ``e_j`` across
        each leg (``|P⊥ x|² = Σ_j (e_j·x)²``), in the problem's coordinates."""
        n = R.shape[0]
        Lz = self.L
        F = np.zeros((n, N_LEGS, 2, Lz.P_full))
        e1, e2 = self._perp_vectors(u)
        for i in range(N_LEGS):
            for j, e in enumerate((e1[:, i], e2[:, i])):
                F[:, i, j, Lz.a(i)] = np.einsum("nc,ncd->nd", e, R)
                F[:, i, j, Lz.b(i)] = -e
        return self._to_y(F)

    @staticmethod
    def _perp_vectors(u: Array) -> tuple[Array, Array]:
        """Two unit vectors perpendicular to each leg direction (..., 3)."""
        ref = np.where(np.abs(u[..., 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0]))
        e1 = np.cross(u, ref)
        e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
        return e1, np.cross(u, e1)

    def _coordinates(self, bounds: Any) -> dict[str, Array]:
        """LP bounds (cached per consistent set) of |δa_i|, |δb_i|, |δl0_i|, |δk_i| and of
        the frame parameters' rotation / translation norms."""
        cache = bounds.__dict__.setdefault("_hexapod", {})
        if "coords" in cache:
            return cache["coords"]
        Lz = self.L
        rows, tags = [], []
        for i in range(N_LEGS):
            for c in range(3):
                rows.append(Lz.a(i).start + c)
                tags.append(("a", i))
            for c in range(3):
                rows.append(Lz.b(i).start + c)
                tags.append(("b", i))
            rows.append(Lz.l0(i))
            tags.append(("l0", i))
            if Lz.gains:
                rows.append(Lz.k(i))
                tags.append(("k", i))
        frame_slices = [("inst", j, sl) for j, sl in enumerate(Lz.inst)]
        if Lz.targ is not None:
            frame_slices.append(("targ", 0, Lz.targ))
        for name, j, sl in frame_slices:
            for c in range(6):
                rows.append(sl.start + c)
                tags.append((name + ("_t" if c < 3 else "_r"), j))
        F = np.zeros((len(rows), Lz.P_full))
        F[np.arange(len(rows)), rows] = 1.0
        v = bounds.lp(self._to_y(F))
        out: dict[str, Array] = {k: np.zeros(N_LEGS) for k in ("a", "b", "l0", "k")}
        sq: dict[tuple[str, int], float] = {}
        for (t, i), x in zip(tags, v, strict=True):
            sq[(t, i)] = sq.get((t, i), 0.0) + float(x) ** 2 if t in ("a", "b") or "_" in t \
                else float(x)
        for i in range(N_LEGS):
            out["a"][i] = np.sqrt(sq[("a", i)])
            out["b"][i] = np.sqrt(sq[("b", i)])
            out["l0"][i] = sq[("l0", i)]
            if Lz.gains:
                out["k"][i] = sq[("k", i)]
        for t in ("targ_t", "targ_r"):
            out[t] = np.array(np.sqrt(sq.get((t, 0), 0.0)))
        # each row is seen through its own session's frame: the largest bounds them all
        out["inst_r"] = np.array(max([np.sqrt(sq.get(("inst_r", j), 0.0))
                                      for j in range(len(Lz.inst))], default=0.0))
        cache["coords"] = out
        return out

    def _anchors(self, bounds: Any) -> tuple[Array, Array, Array, Array]:
        """Anchor poses of the workspace (corners, face centres, centre) with LP bounds of
        each leg's ``|P⊥(R δa − δb)|`` there, their leg directions and rotations."""
        cache = bounds.__dict__.setdefault("_hexapod", {})
        if "anchors" in cache:
            return cache["anchors"]
        import itertools

        box = self.g.workspace_absolute()
        centre = box.mean(axis=1)
        pts = [centre] + [np.array(c) for c in itertools.product(*box)]
        for k in range(6):
            for side in (0, 1):
                p = centre.copy()
                p[k] = box[k, side]
                pts.append(p)
        Q = np.array(pts)
        N, u, R = self._anchor_values(bounds, Q)
        cache["anchors"] = (Q, N, u, R)
        return cache["anchors"]

    def _anchor_values(self, bounds: Any, Q: Array) -> tuple[Array, Array, Array]:
        """At poses ``Q``: LP bounds of each leg's ``|P⊥(R δa − δb)|``, leg directions and
        rotations (what an anchor holds)."""
        from pincal.rotations import rpy_to_matrix

        R = rpy_to_matrix(Q[:, 3:])
        aR = np.einsum("nij,kj->nki", R, self.g.a_platform)
        v = aR + Q[:, None, :3] - self.g.b_base
        u = v / np.linalg.norm(v, axis=-1, keepdims=True)
        return np.linalg.norm(bounds.lp(self._perp_functionals(R, u)), axis=-1), u, R

    def _local_anchors(self, bounds: Any, c0: Array, h: Array) -> tuple[Array, Array, Array]:
        """Per box an anchor near it: the centre of the box ``LOCAL_ANCHOR`` times wider per
        coordinate on the workspace's dyadic grid (shared by the cells inside it, computed
        once each), so that the remainder's change from the anchor stays of the cell's
        size instead of the workspace's (the fixed anchors are up to a quarter of the
        workspace away)."""
        cache = bounds.__dict__.setdefault("_hexapod", {}).setdefault("local", {})
        box = self.g.workspace_absolute()
        lo, span = box[:, 0], np.where(box[:, 1] > box[:, 0], box[:, 1] - box[:, 0], 1.0)
        # the smallest dyadic fraction of the span at least LOCAL_ANCHOR cell widths wide
        level = np.clip(np.floor(-np.log2(np.maximum(LOCAL_ANCHOR * 2 * h / span, 1e-300))),
                        0, 40).astype(np.int64)
        W = span * np.exp2(-level.astype(float))
        idx = np.floor((c0 - lo) / W).astype(np.int64)
        idx = np.minimum(np.maximum(idx, 0), (2 ** level) - 1)
        keys = [tuple(k) for k in np.concatenate([level, idx], axis=1)]
        new = list(dict.fromkeys(k for k in keys if k not in cache))
        if new:
            K = np.array(new)
            Q = lo + (K[:, 6:] + 0.5) * span * np.exp2(-K[:, :6].astype(float))
            N, u, R = self._anchor_values(bounds, Q)
            for j, k in enumerate(new):
                cache[k] = (N[j], u[j], R[j])
        vals = [cache[k] for k in keys]
        return (np.array([v[0] for v in vals]), np.array([v[1] for v in vals]),
                np.array([v[2] for v in vals]))

    def _frame_norms(self, bounds: Any) -> tuple[float, float, float]:
        """Bounds of ``|ρ_I|`` (instrument rotation), ``|τ_T|``, ``|ρ_T|`` (target)."""
        c = self._coordinates(bounds)
        return float(c["inst_r"]), float(c["targ_t"]), float(c["targ_r"])

    @staticmethod
    def _legs(Gabs: Array, lam_lo: Array, a_norm: Array, Nperp: Array, Na: Array, Npar: Array,
              L: Array, joint: bool = False) -> tuple[Array, Array, Array]:
        """Per pose (n, 6) bounds of the remainder of each pose component, and the bounds of
        |δt|, |δω| used: the remainder ``ρ(s)`` for bounds ``s = (|δt|, |δω|)`` grows with
        ``s``, and ``s >= |L + ρ(s)|``; iterated from the linear bound, then checked at
        ``s*`` slightly above the iterate: ``|L + ρ(s*)| <= s*`` means, by continuity along
        ``t z`` (``t`` from 0, where the error is 0), the error never reaches ``s*``.
        ``joint``: ``Nperp`` bounds the leg vectors' whole linear change across the leg
        (pose change and joint changes together, so that they may cancel), and only the
        remainder's own pose change is added; else it bounds the joints' part alone."""
        lam1 = lam_lo - Npar  # lower bound of |v + Δ| = λ + δl0 + s δk
        state = {"rho": np.zeros_like(L)}

        def rho_of(tau: Array, omega: Array) -> Array:
            rot2 = 0.5 * omega[:, None] ** 2 * a_norm[None] + omega[:, None] * Na
            if joint:
                r = state["rho"]
                rt = np.linalg.norm(r[:, :3], axis=1)[:, None]
                rw = np.linalg.norm(r[:, 3:], axis=1)[:, None]
                B = Nperp + rt + rw * a_norm[None] + rot2
            else:
                B = tau[:, None] + omega[:, None] * a_norm[None] + Nperp + rot2
            disc = lam1 ** 2 - 2.0 * B ** 2
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                g = np.where((lam1 > 0) & (disc > 0),
                             B ** 2 / (lam1 + np.sqrt(np.maximum(disc, 0.0))), np.inf)
                return np.einsum("npl,nl->np", Gabs, g + rot2) * (1 + 1e-12)

        def norms(rho: Array) -> tuple[Array, Array]:
            e = np.abs(L) + rho
            return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)

        rho = np.zeros_like(L)
        for _ in range(5):
            state["rho"] = rho
            rho = rho_of(*norms(rho))
        # The bound at s* (and rho* for the joint form) slightly above the iterate must
        # reproduce itself.
        tau, omega = norms(rho)
        tau_s, om_s = 1.001 * tau + 1e-300, 1.001 * omega + 1e-300
        rho_star = 1.001 * rho + 1e-300
        state["rho"] = rho_star
        rho_s = rho_of(tau_s, om_s)
        t2, o2 = norms(rho_s)
        ok = (t2 <= tau_s) & (o2 <= om_s) & np.all(np.isfinite(rho_s), axis=1)
        if joint:
            ok &= np.all(rho_s <= rho_star, axis=1)
        return np.where(ok[:, None], rho_s, np.inf), tau_s, om_s

    # -- measured rows
    def rows(self, bounds: Any, eta_rot: Array) -> Array:
        """(m,) bounds of the weighted measured rows' remainders (``eta_rot`` (n,) [rad]:
        the instrument's rotation error per measurement)."""
        from pincal.certificate.remainder import rotation_composition_error

        n = self.x.shape[0]
        co = self._coordinates(bounds)
        pad = np.zeros(self.J_rows.shape[:2] + (self.L.P_full - self.L.P_robot,))
        Jy = self._to_y(np.concatenate([self.J_rows, pad], axis=2))  # (n, 6, P)
        L = bounds.lp(Jy)  # (n, 6)
        # Leg vectors' linear change across each leg, pose and joints together:
        # e_j . ([I, -[R a_i]x] J z + R δa_i - δb_i).
        F = self._perp_functionals(self.R, self.u)  # (n, 6, 2, P): joints' part
        e1, e2 = self._perp_vectors(self.u)
        aR = np.einsum("nij,kj->nki", self.R, self.g.a_platform)
        for j, e in enumerate((e1, e2)):
            # e . (δt + δω x R a) = e . δt + (R a x e) . δω
            w = np.concatenate([e, np.cross(aR, e)], axis=-1)  # (n, 6 legs, 6)
            F[:, :, j] += np.einsum("nlc,ncp->nlp", w, Jy)
        Nperp = np.linalg.norm(bounds.lp(F), axis=-1)
        Na = np.broadcast_to(co["a"], (n, N_LEGS))
        Npar = co["l0"][None] + (np.abs(self.s) * co["k"][None] if self.L.gains else 0.0)
        rho, tau, omega = self._legs(self.Gabs, self.lengths, self.a_norm, Nperp, Na, Npar, L,
                                     joint=True)
        aI, tT, aT = self._frame_norms(bounds)
        tT0 = self.t_T
        if self.I is None and self.T is None and aI == 0 and aT == 0:
            pos = rho[:, :3]
            rot = rho[:, 3:] + rotation_composition_error(eta_rot, omega)[:, None]
        else:
            rt = np.linalg.norm(rho[:, :3], axis=1)
            rw = np.linalg.norm(rho[:, 3:], axis=1)
            p = (0.5 * aI ** 2 * self.lever + aI * (omega * tT0 + tT + tau)
                 + 0.5 * omega ** 2 * tT0 + omega * tT + rt + rw * tT0)
            ang = omega + aI + aT
            r = (rw + rotation_composition_error(aI, omega)
                 + rotation_composition_error(aI + omega, aT)
                 + rotation_composition_error(eta_rot, ang))
            pos = np.repeat(p[:, None], 3, axis=1)
            rot = np.repeat(r[:, None], 3, axis=1)
        out = np.concatenate([pos, rot], axis=1) * self.weights[None]
        return out[:, self.comp].reshape(-1)

    # -- boxes of commanded poses
    @staticmethod
    def _box_key(centres: Array, halfwidths: Array) -> tuple[bytes, bytes]:
        return np.asarray(centres).tobytes(), np.asarray(halfwidths).tobytes()

    def enclosures(self, centres: Array, halfwidths: Array) -> Any:
        """:func:`~pincal.mechanisms.hexapod.cell_bounds.cell_enclosures`, the last batch
        cached (the branch and bound asks for the curvature and the remainder of the same
        boxes in turn)."""
        from pincal.mechanisms.hexapod.cell_bounds import cell_enclosures

        key = self._box_key(centres, halfwidths)
        if getattr(self, "_enc_key", None) != key:
            self._enc = cell_enclosures(self.g, centres, halfwidths, gains=self.L.gains)
            self._enc_key = key
        return self._enc

    def legs(self, centres: Array, halfwidths: Array) -> Any:
        """The leg enclosures over the boxes: those of :meth:`enclosures` when it holds
        these boxes, else :func:`~pincal.mechanisms.hexapod.cell_bounds.leg_enclosures`
        (no curvature, much cheaper)."""
        from pincal.mechanisms.hexapod.cell_bounds import leg_enclosures

        if getattr(self, "_enc_key", None) == self._box_key(centres, halfwidths):
            return self._enc
        return leg_enclosures(self.g, centres, halfwidths)

    def perp_bounds(self, bounds: Any, c0: Array, h: Array, u: Interval, R: Interval) -> Array:
        """(n, 6) bounds over each box ``c0 ± h`` of every leg's ``|P⊥(q)(R(q) δa − δb)|``
        over the consistent set (``u``, ``R``: the box's enclosures of the leg directions
        and the rotation): from the nearest fixed anchor and, for boxes, from a local one
        (:meth:`_local_anchors`), the smaller (both hold for any anchor pose: over the box,
        ``P⊥(q) R(q)`` differs from the anchor's by at most ``2|u − u_a| + |R − R_a|``)."""
        n = len(c0)
        co = self._coordinates(bounds)
        AQ, AN, Au, AR = self._anchors(bounds)
        box = self.g.workspace_absolute()
        span = np.where(box[:, 1] > box[:, 0], box[:, 1] - box[:, 0], 1.0)
        k = np.argmin((((c0[:, None, :] - AQ[None]) / span) ** 2).sum(axis=2), axis=1)

        def from_anchor(N_a: Array, u_a: Array, R_a: Array) -> Array:
            du = np.linalg.norm(np.abs(u.m - u_a) + u.r, axis=-1)  # (n, 6)
            dR = np.linalg.norm((np.abs(R.m - R_a) + R.r).reshape(n, -1), axis=1)
            return N_a + (2 * du + dR[:, None]) * co["a"][None] + 2 * du * co["b"][None]

        Nperp = from_anchor(AN[k], Au[k], AR[k])
        boxes = np.any(h > 0, axis=1)
        if np.any(boxes):
            loc = self._local_anchors(bounds, c0[boxes], h[boxes])
            N_a, u_a, R_a = (np.zeros((n,) + x.shape[1:]) for x in loc)
            N_a[boxes], u_a[boxes], R_a[boxes] = loc
            Nl = np.where(boxes[:, None], from_anchor(N_a, u_a, R_a), np.inf)
            Nperp = np.minimum(Nperp, Nl)
        return Nperp

    def cells(self, centres: Array, halfwidths: Array, linear: Array, bounds: Any) -> Array:
        """(N, 6) bounds of the remainder of the pose error over each box (``linear``: the
        box's bounds of the linear part); a zero half-width gives the bound at a pose."""
        c0 = np.atleast_2d(centres)
        h = np.atleast_2d(halfwidths)
        E = self.legs(c0, h)
        out = np.full((len(c0), 6), np.inf)
        ok = E.ok & np.all(np.isfinite(np.asarray(linear)), axis=1)
        if not np.any(ok):
            return out
        c0, lin = c0[ok], np.asarray(linear)[ok]
        n = len(c0)
        co = self._coordinates(bounds)
        Nperp = self.perp_bounds(bounds, c0, h[ok], E.u[ok], E.R[ok])
        Na = np.broadcast_to(co["a"], (n, N_LEGS))
        Npar = co["l0"][None] + (E.readings.mag[ok] * co["k"][None] if self.L.gains else 0.0)
        rho, _, _ = self._legs(E.G.mag[ok], E.lengths.lo[ok], self.a_norm, Nperp, Na, Npar, lin)
        out[ok] = rho
        return out


def certification_problem(
    calibrated: HexapodGeometry,
    measurements: Measurements,
    *,
    rot_weight: float | None = None,
    axis_weights: Array | None = None,
    identified_frames: Sequence[str] = (),
    instrument_by_session: Mapping[str, Array] | None = None,
    gains: bool = False,
    nominal: HexapodGeometry | None = None,
    max_condition: float = DEFAULT_MAX_CONDITION,
    error_frame: str = "instrument",
) -> CertificationProblem:
    """The linearised rows of ``measurements`` at ``calibrated`` and its workspace.

    ``rot_weight`` [m/rad] and ``axis_weights`` must be the calibration's (they
    define the weighted rows; default: the geometry's characteristic length).
    The rows are predicted through the geometry's own measurement frames
    (``instrument_T_base``, ``output_T_target``, the gauge-fixed frames of a
    calibration); those named in ``identified_frames`` (``"instrument"``,
    ``"target"``) were calibration parameters: their deviations join ``z`` as
    nuisance parameters and the gauge of ``nominal`` (the geometry calibrate
    started from; required then) fixes the base / platform frame (module
    docstring). ``gains``: the calibration identified the actuator gains.
    ``instrument_by_session`` holds each measurement session's instrument frame (a
    calibration's ``frames.by_session``): the rows of a session are seen through its
    own frame, and with the instrument identified each session's frame is its own
    nuisance parameter, as in the fit. A session it does not name uses the geometry's
    ``instrument_T_base``. ``error_frame``: with the instrument identified, the pose
    error is the robot's as the instrument sees it (``"instrument"``, at the first
    session's frame, which ``calibrated.yaml`` records) or in calibrate's base frame
    (``"base"``; module docstring).
    """
    if calibrated.workspace is None:
        raise InputError(f"geometry {calibrated.name!r} has no workspace: a certificate over the "
                         "workspace needs a 'workspace:' block")
    frames = tuple(identified_frames)
    if frames and nominal is None:
        raise InputError("a certificate of a calibration with identified frames needs the nominal "
                         "geometry it started from (the gauge of its base frame)")
    L = calibrated.characteristic_length() if rot_weight is None else float(rot_weight)
    weights = row_weights(L, axis_weights)
    inner = PhysicalModel(calibrated)
    robot: ErrorModel = inner
    if gains:
        from pincal.mechanisms.hexapod.actuators import WithGains

        robot = WithGains(inner)
    em: ErrorModel = robot
    I, T = calibrated.instrument_T_base, calibrated.output_T_target
    by_session = dict(instrument_by_session or {})
    names = tuple(measurements.session_names)
    if I is not None or T is not None or frames or by_session:
        I0 = np.zeros(6) if I is None else np.asarray(I, float)
        em = WithMeasurementFrames(
            robot, instrument="instrument" in frames, target="target" in frames,
            instrument_T_base=np.array([np.asarray(by_session.get(n, I0), float)
                                        for n in names]),
            output_T_target=None if T is None else np.asarray(T, float),
            session_names=names, session_index=np.asarray(measurements.session_index))
        # The instrument's error bounds hold per component in its own frame: the consistent
        # set's rows must be the instrument's (the fit's base-frame rows are these rotated,
        # and a box rotated is not the same box).
        em.residual_frame = "instrument"
        if I is None and by_session:
            I = by_session.get(names[0], I0)
    P_full, P_robot = em.n_params, robot.n_params
    E = gauge_equations(nominal if nominal is not None else calibrated, P_full, frames,
                        held=held_frames(frames, error_frame, measurements.position_only),
                        p_robot=P_robot,
                        sessions=len(names) if isinstance(em, WithMeasurementFrames) else 1)
    Ng, keep = gauge_basis(E)
    names_full = em.parameter_names
    zero = em.zero()
    s_meas = measurements.readings
    r, pred = em.residuals(zero, s_meas, measurements.poses)
    J_full = em.jacobian(zero, s_meas, pred)
    comps = measurements.components
    prob_full = build_problem(r, J_full, components=comps, weights=weights,
                              parameter_names=names_full)
    from pincal.identify.identifiability import analyse_identifiability

    ident = analyse_identifiability(prob_full.A, list(names_full))
    A = prob_full.A @ Ng
    comp = np.nonzero(np.asarray(comps, dtype=bool) & (weights > 0))[0]
    space = hexapod_design_space(calibrated, max_condition=max_condition)
    identity = E.shape[0] == 0

    def directions(Q: Array) -> Array:
        Q = np.atleast_2d(Q)
        Jd = robot.jacobian(robot.zero(), inverse_kinematics(calibrated, Q), Q)
        out = np.zeros((Q.shape[0], 6, P_full))
        out[..., :P_robot] = Jd
        return out if identity else out @ Ng

    cache: dict[Any, Array] = {}

    def _reduce_hessians(H: Array) -> Array:
        return H if identity else np.einsum("...jk,ja,kb->...ab", H, Ng, Ng)

    def row_hessians() -> Array:
        if "rows" in cache:
            return cache["rows"]
        n = s_meas.shape[0]
        if em is inner:
            H = physical_hessians(calibrated, s_meas, pred)[:, comp] * weights[comp][None, :, None, None]
            cache["rows"] = H.reshape(n * len(comp), P_full, P_full)
            return cache["rows"]
        H = np.zeros((n, len(comp), P_full, P_full))
        for k in range(P_full):
            d = np.zeros(P_full)
            d[k] = HESSIAN_STEP
            Jp = em.jacobian(d, s_meas, em.predict(d, s_meas, initial=pred))
            Jm = em.jacobian(-d, s_meas, em.predict(-d, s_meas, initial=pred))
            H[:, :, :, k] = ((Jp - Jm)[:, comp, :] * weights[comp][None, :, None]) / (2 * HESSIAN_STEP)
        cache["rows"] = _reduce_hessians(H.reshape(n * len(comp), P_full, P_full))
        return cache["rows"]

    def direction_hessians(Q: Array) -> Array:
        """Hessians at ``Q``; poses already computed (both certificates use the corners)
        are taken from a cache."""
        Q = np.atleast_2d(Q)
        keys = [q.tobytes() for q in Q]
        todo = [i for i, k in enumerate(keys) if k not in cache]
        if todo:
            Qn = Q[todo]
            H = np.zeros((len(todo), 6, P_full, P_full))
            H[:, :, :P_robot, :P_robot] = physical_hessians(
                calibrated, inverse_kinematics(calibrated, Qn), Qn, gains=gains)
            H = _reduce_hessians(H)
            for j, i in enumerate(todo):
                cache[keys[i]] = H[j]
        return np.stack([cache[k] for k in keys])

    # Rigorous remainders and the branch and bound's curvature.
    from pincal.certificate.branch_bound import CellCurvature
    from pincal.mechanisms.hexapod.cell_bounds import tight_basis
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics

    layout = _Layout(gains, "instrument" in frames, "target" in frames, Ng,
                     sessions=len(names) if isinstance(em, WithMeasurementFrames) else 1)
    base_poses = forward_kinematics(calibrated, s_meas, initial_poses=None).poses
    rem = _Remainder(calibrated, layout, measurements, base_poses, weights, comp,
                     (None if I is None else np.asarray(I, float),
                      None if T is None else np.asarray(T, float)))
    Tb = tight_basis(calibrated, gains)
    basis = np.linalg.solve(Tb, Ng[:P_robot])  # ζ = T⁻¹ z_robot, z = N_g y

    def cell_curvature(centres: Array, halfwidths: Array) -> CellCurvature:
        Ec = rem.enclosures(np.atleast_2d(centres), np.atleast_2d(halfwidths))
        infeasible = None
        if calibrated.stroke is not None:
            lo, hi = calibrated.stroke
            s_iv = Ec.readings
            infeasible = np.any((s_iv.hi < lo) | (s_iv.lo > hi), axis=1) & Ec.ok
        return CellCurvature(Ec.d2.m, Ec.d2.r, Ec.ok, infeasible)

    return CertificationProblem(
        A=A, b=prob_full.b, row_pose=prob_full.row_pose, row_component=prob_full.row_component,
        pose_ids=measurements.ids, measured_poses=np.asarray(measurements.poses),
        components=tuple(comps), weights=weights, rot_weight=L,
        parameter_names=[names_full[i] for i in keep], bounds=calibrated.workspace_absolute(),
        feasible=space.feasible, directions=directions, row_hessians=row_hessians,
        direction_hessians=direction_hessians, cell_curvature=cell_curvature,
        curvature_basis=basis, cell_remainder=rem.cells, row_remainder=rem.rows,
        identifiable=(int(ident.rank), len(names_full), int(E.shape[0])))


def certify_hexapod(
    calibrated: HexapodGeometry,
    measurements: Measurements,
    *,
    instrument: InstrumentModel | str = "pose",
    bound: float | None = None,
    angle_bound: float | None = None,
    confidence: float | None = 0.95,
    sigma: float | None = None,
    rot_weight: float | None = None,
    axis_weights: Array | None = None,
    identified_frames: Sequence[str] = (),
    instrument_by_session: Mapping[str, Array] | None = None,
    gains: bool = False,
    nominal: HexapodGeometry | None = None,
    max_condition: float = DEFAULT_MAX_CONDITION,
    options: SearchOptions | None = None,
    error_frame: str = "instrument",
) -> Certificate:
    """Certify the deployed ``calibrated`` geometry from the ``measurements`` it came from.

    ``bound``: the instrument's error bound per measured coordinate [m]
    (guaranteed certificate); ``angle_bound`` [rad] for a pose instrument's
    rotation components (default ``bound / rot_weight``). ``sigma`` [m]: the
    Gaussian noise level (default: estimated from the residuals).
    """
    L = calibrated.characteristic_length() if rot_weight is None else float(rot_weight)
    if isinstance(instrument, str):
        kappa = None
        if angle_bound is not None:
            if bound is None or not bound > 0:
                raise InputError("an angle bound needs the length bound it pairs with")
            kappa = float(angle_bound) / float(bound)
        instrument = instrument_model(instrument, calibrated, angle_per_length=kappa)
    problem = certification_problem(calibrated, measurements, rot_weight=L,
                                    axis_weights=axis_weights,
                                    identified_frames=identified_frames,
                                    instrument_by_session=instrument_by_session, gains=gains,
                                    nominal=nominal, max_condition=max_condition,
                                    error_frame=error_frame)
    cert = certify_problem(problem, instrument, bound=bound, confidence=confidence,
                           sigma=sigma, options=options)
    if identified_frames:
        cert.error_frame = error_frame
        cert.frame_note = frame_note(tuple(identified_frames), error_frame,
                                     measurements.position_only, measurements.session_names)
    return cert


def certify_calibration(result: Any, measurements: Measurements, *,
                        nominal: HexapodGeometry | None = None, **kwargs: Any) -> Certificate:
    """:func:`certify_hexapod` for a :class:`~pincal.identify.calibrate.CalibrationResult`
    (``nominal``: the geometry it started from, needed when it identified frames)."""
    if result.calibrated is None:
        reason = (result.notes.get("geometry") or {}).get("reason", "no geometry was written")
        raise InputError(f"a certificate needs a calibrated geometry, and this {result.model} "
                         f"calibration has none: {reason}")
    w = np.asarray(result.weights, dtype=float)
    L = float(w[3]) if w[3] > 0 else None
    base = row_weights(L if L else 1.0)
    axis = w / base
    frames = result.notes.get("measurement_frames") or {}
    identified = [name for name, key in (("instrument", "instrument_T_base"),
                                         ("target", "output_T_target")) if frames.get(key) is not None]
    gains = any(p.name == "k_1" for p in result.parameters)
    return certify_hexapod(result.calibrated, measurements, rot_weight=L,
                           axis_weights=None if np.allclose(axis, 1.0) else axis,
                           identified_frames=identified, gains=gains, nominal=nominal, **kwargs)


def true_pose_errors(calibrated: HexapodGeometry, actual: HexapodGeometry, poses: Array) -> Array:
    """Pose errors (N, 6) of the real robot ``actual`` commanded by ``calibrated`` at ``poses``."""
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics
    from pincal.rotations import pose_error

    poses = np.atleast_2d(poses)
    s = inverse_kinematics(calibrated, poses)
    return pose_error(forward_kinematics(actual, s, initial_poses=poses).poses, poses)
