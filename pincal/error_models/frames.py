"""Measurement frames: an instrument that measures in its own frame a target
that is not the output frame.

An instrument (laser tracker, CMM) reports ``instrument_T_target``:

    instrument_T_target = instrument_T_base . base_T_output . output_T_target

:class:`WithMeasurementFrames` wraps any error model and adds the parameters
of the two unknown transforms (6 each, either or both): ``instrument.tx, ty,
tz`` [m] and ``instrument.rx, ry, rz`` [rad] perturb ``instrument_T_base`` on
the left (``R <- exp([r]x) R``, ``t <- t + δt`` in instrument coordinates);
``target.tx..tz`` [m] and ``target.rx..rz`` [rad] perturb ``output_T_target``
on the right (in output/target coordinates). Predicted poses are expressed in
the instrument frame; their errors (the residuals) are rotated back into the
robot's base frame, so that a component-wise maximum (L-infinity), a sum of
absolute values (L1) and per-axis weights mean the same whatever the
instrument's placement. Measurement sessions (the instrument moved between
them) each get their own instrument frame.

Frame parameters trade off with the mechanism's own (a rigid shift of all
base joints is an instrument translation); the identifiability analysis names
those combinations.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal._chunks import map_rows
from pincal.error_models.base import ErrorModel, Parameter
from pincal.rotations import matrix_to_rpy, pose_error, rpy_to_matrix, skew, so3_exp

__all__ = ["WithMeasurementFrames", "compose_poses", "observed_poses", "to_base_frame",
           "initial_frames", "frame_parameters", "FRAME_COMPONENTS"]

Array = NDArray[np.float64]
FRAME_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")


def frame_parameters(instrument: bool, target: bool,
                     sessions: Sequence[str] = ("",)) -> list[Parameter]:
    """The 6 (per session) + 6 parameters of the instrument and target frame perturbations.

    With one session the instrument's are ``instrument.tx`` ... ``instrument.rz``; with
    several, ``instrument[day1].tx`` ... one frame per measurement session."""
    out: list[Parameter] = []
    if instrument:
        for name in sessions:
            label = "instrument" if len(sessions) == 1 else f"instrument[{name}]"
            where = "" if len(sessions) == 1 else f" (session {name})"
            out += [Parameter(f"{label}.{c}", "rad" if c[0] == "r" else "m", "instrument",
                              f"instrument_T_base perturbation {c}{where}")
                    for c in FRAME_COMPONENTS]
    if target:
        out += [Parameter(f"target.{c}", "rad" if c[0] == "r" else "m", "target",
                          f"output_T_target perturbation {c}") for c in FRAME_COMPONENTS]
    return out


def compose_poses(A: Array, B: Array) -> Array:
    """Pose of ``A . B`` for poses (..., 6) ``[x, y, z, roll, pitch, yaw]``."""
    Ra, Rb = rpy_to_matrix(A[..., 3:]), rpy_to_matrix(B[..., 3:])
    t = np.einsum("...ij,...j->...i", Ra, B[..., :3]) + A[..., :3]
    return np.concatenate([t, matrix_to_rpy(Ra @ Rb)], axis=-1)


def invert_pose(P: Array) -> Array:
    """Pose of ``P⁻¹`` for a pose (6,) ``[x, y, z, roll, pitch, yaw]``."""
    R = rpy_to_matrix(P[3:])
    return np.concatenate([-R.T @ P[:3], matrix_to_rpy(R.T)])


def observed_poses(base_poses: Array, instrument_T_base: Array | None = None,
                   output_T_target: Array | None = None) -> Array:
    """What an instrument sees: ``instrument_T_base . base_T_output . output_T_target``
    for poses (N, 6) of the output in the base frame; a ``None`` frame is the identity.
    ``instrument_T_base`` may be one pose (6,) or one per row (N, 6)."""
    P = np.asarray(base_poses, dtype=float)
    if instrument_T_base is None and output_T_target is None:
        return P

    def block(Pb: Array) -> Array:
        if instrument_T_base is not None:
            Pb = compose_poses(np.broadcast_to(instrument_T_base, Pb.shape), Pb)
        if output_T_target is not None:
            Pb = compose_poses(Pb, np.broadcast_to(output_T_target, Pb.shape))
        return Pb

    return map_rows(block, P) if P.ndim == 2 else block(P)


def instrument_frame_per_row(by_session: Mapping[str, Array], sessions: Sequence[str],
                             default: Array | None = None) -> Array | None:
    """Each row's instrument frame (N, 6): its session's in ``by_session``, else
    ``default`` (the identity when ``None``); ``None`` when there are no frames at all."""
    if default is None and not by_session:
        return None
    d = np.zeros(6) if default is None else np.asarray(default, dtype=float)
    return np.array([np.asarray(by_session.get(s, d), dtype=float) for s in sessions]).reshape(-1, 6)


def to_base_frame(errors: Array, instrument_T_base: Array | None) -> Array:
    """Pose errors (N, 6) seen in the instrument frame, re-expressed in the robot's base
    frame (both the position and the rotation-vector part rotated by ``R_I^T``), so that
    residual components, their weights and a component-wise maximum do not depend on where
    the instrument stands. ``instrument_T_base``: one pose (6,) or one per row (N, 6)."""
    if instrument_T_base is None:
        return errors
    R_I = rpy_to_matrix(np.asarray(instrument_T_base, dtype=float)[..., 3:])
    e = np.asarray(errors, dtype=float)
    if R_I.ndim == 2:
        return np.concatenate([e[:, :3] @ R_I, e[:, 3:] @ R_I], axis=1)
    return np.concatenate([np.einsum("nji,nj->ni", R_I, e[:, :3]),
                           np.einsum("nji,nj->ni", R_I, e[:, 3:])], axis=1)


def _perturb_left(pose: Array, d: Array) -> Array:
    R = so3_exp(d[3:]) @ rpy_to_matrix(pose[3:])
    return np.concatenate([pose[:3] + d[:3], matrix_to_rpy(R)])


def _perturb_right(pose: Array, d: Array) -> Array:
    R = rpy_to_matrix(pose[3:]) @ so3_exp(d[3:])
    return np.concatenate([pose[:3] + d[:3], matrix_to_rpy(R)])


class WithMeasurementFrames(ErrorModel):
    """An error model plus unknown instrument and/or target frames.

    Measurement *sessions* (the instrument moved between them, the robot did not) each
    have their own instrument frame: ``session_index`` gives each measurement row's
    session (0 .. S-1) and ``instrument_T_base`` one pose per session (S, 6); the
    target frame and the robot's geometry are shared. Residuals are expressed in the
    robot's base frame (:func:`to_base_frame`), so they do not depend on the instrument's
    placement; the Jacobian is that of the base-frame residuals for a fixed rotation of
    the residual (the rotation's own derivative multiplies the residual and vanishes at
    an exact fit; a least-squares cost does not depend on it at all).
    """

    def __init__(
        self,
        inner: ErrorModel,
        *,
        instrument: bool = True,
        target: bool = True,
        instrument_T_base: Array | None = None,
        output_T_target: Array | None = None,
        session_names: Sequence[str] = ("",),
        session_index: Array | None = None,
    ) -> None:
        self.inner = inner
        self.name = inner.name
        self.estimate_instrument = instrument
        self.estimate_target = target
        self.session_names = tuple(session_names) or ("",)
        S = len(self.session_names)
        I = np.zeros(6) if instrument_T_base is None else np.array(instrument_T_base, float)
        self.instrument_T_base = np.broadcast_to(I, (S, 6)).copy() if I.ndim == 1 else I
        if self.instrument_T_base.shape != (S, 6):
            raise ValueError(f"instrument_T_base: expected one pose per session ({S}, 6), got "
                             f"{self.instrument_T_base.shape}")
        self.output_T_target = np.zeros(6) if output_T_target is None else np.array(output_T_target, float)
        self.session_index = None if session_index is None else np.asarray(session_index, dtype=int)
        self._params = tuple(inner.parameters) + tuple(
            frame_parameters(instrument, target, self.session_names))
        self._n_inner = inner.n_params

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    @property
    def residual_space(self) -> str:  # type: ignore[override]
        return self.inner.residual_space

    def for_rows(self, rows: Any) -> WithMeasurementFrames:
        if self.session_index is None:
            return self
        out = copy.copy(self)
        out.session_index = self.session_index[np.asarray(rows)]
        return out

    def geometry(self, delta: Array) -> Any:
        """The inner model's calibrated geometry (frames are reported separately)."""
        inner, _, _ = self.split(delta)
        return self.inner.geometry(inner)

    def split(self, delta: Array) -> tuple[Array, Array, Array]:
        """``(inner, d_instrument (S, 6), d_target (6,))``."""
        delta = np.asarray(delta, dtype=float)
        inner = delta[: self._n_inner]
        k = self._n_inner
        S = len(self.session_names)
        d_inst = np.zeros((S, 6))
        d_targ = np.zeros(6)
        if self.estimate_instrument:
            d_inst = delta[k : k + 6 * S].reshape(S, 6)
            k += 6 * S
        if self.estimate_target:
            d_targ = delta[k : k + 6]
        return inner, d_inst, d_targ

    def instrument_frames(self, delta: Array) -> Array:
        """(S, 6) ``instrument_T_base`` of every session for ``delta``."""
        _, d_inst, _ = self.split(delta)
        return np.array([_perturb_left(I, d) for I, d in zip(self.instrument_T_base, d_inst)])

    def frames(self, delta: Array) -> tuple[Array, Array]:
        """``(instrument_T_base, output_T_target)`` poses for ``delta`` (the first session's
        instrument frame; :meth:`instrument_frames` gives all)."""
        _, _, d_targ = self.split(delta)
        return self.instrument_frames(delta)[0], _perturb_right(self.output_T_target, d_targ)

    def _rows(self, I_all: Array, n: int) -> Array:
        """The instrument frame of each of ``n`` rows (N, 6)."""
        if self.session_index is None:
            return np.broadcast_to(I_all[0], (n, 6))
        if len(self.session_index) != n:
            raise ValueError(f"the model's session map has {len(self.session_index)} rows, the "
                             f"readings {n}: use for_rows() with the measurements' rows")
        return I_all[self.session_index]

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        inner, _, _ = self.split(delta)
        _, T = self.frames(delta)
        base_poses = self.inner.predict(inner, readings)
        return observed_poses(base_poses, self._rows(self.instrument_frames(delta),
                                                     len(base_poses)), T)

    def _alignment(self, delta: Array) -> Array | None:
        """The canonical base frame's rotation, when the instrument frame (the gauge) is
        identified and the inner model defines one."""
        if not self.estimate_instrument:
            return None
        inner, _, _ = self.split(delta)
        return self.inner.base_alignment(inner)

    def base_alignment(self, delta: Array) -> Array | None:
        inner, _, _ = self.split(delta)
        return self.inner.base_alignment(inner)

    #: ``"base"``: residuals expressed in the robot's base frame (the canonical one when
    #: the instrument frame is identified), so that a fit does not depend on where the
    #: instrument stood; ``"instrument"``: as the instrument measured them, the frame its
    #: error bounds hold in (what a certificate's consistent set needs).
    residual_frame: str = "base"

    def residuals(self, delta: Array, readings: Array, measured: Array,
                  *, initial: Array | None = None) -> tuple[Array, Array]:
        """Measured minus predicted instrument poses, expressed in the base frame (the
        canonical one when the instrument frame is identified) or, with
        ``residual_frame = "instrument"``, in the instrument's."""
        predicted = self.predict(delta, readings, initial=initial)
        if self.residual_frame == "instrument":
            return pose_error(measured, predicted), predicted
        I_rows = self._rows(self.instrument_frames(delta), len(predicted))
        r = to_base_frame(pose_error(measured, predicted), I_rows)
        A = self._alignment(delta)
        if A is not None:
            r = np.concatenate([r[:, :3] @ A.T, r[:, 3:] @ A.T], axis=1)
        return r, predicted

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        inner, _, _ = self.split(delta)
        I_all = self.instrument_frames(delta)
        _, T = self.frames(delta)
        base_poses = self.inner.predict(inner, readings)
        J_in = self.inner.jacobian(inner, readings, base_poses)  # (N, 6, P) base frame
        n = base_poses.shape[0]
        I_rows = self._rows(I_all, n)
        R_I = rpy_to_matrix(I_rows[:, 3:])  # (N, 3, 3)
        R_P = rpy_to_matrix(base_poses[:, 3:])
        R_T = rpy_to_matrix(T[3:])
        lever = np.einsum("nij,j->ni", R_P, T[:3])  # R_P t_T, base frame
        Jt, Jw = J_in[:, :3], J_in[:, 3:]
        # Base-frame residuals: the inner model's pose change moves the target by
        # δt + δω x (R_P t_T) and turns it by δω (the instrument's rotation cancels).
        blocks = [np.concatenate([Jt - skew(lever) @ Jw, Jw], axis=1)]
        if self.estimate_instrument:
            # A left perturbation [δt_I, δω_I] (instrument frame) of the session's frame
            # moves the seen target by R_I^T δt_I + (R_I^T δω_I) x p, p = the target in the
            # base frame, and turns it by R_I^T δω_I.
            p = base_poses[:, :3] + lever
            RIt = np.swapaxes(R_I, 1, 2)
            Ji = np.zeros((n, 6, 6))
            Ji[:, :3, :3] = RIt
            Ji[:, :3, 3:] = -skew(p) @ RIt
            Ji[:, 3:, 3:] = RIt
            S = len(self.session_names)
            which = np.zeros(n, dtype=int) if self.session_index is None else self.session_index
            Jall = np.zeros((n, 6, 6 * S))
            for s in range(S):
                rows = which == s
                Jall[rows, :, 6 * s : 6 * s + 6] = Ji[rows]
            blocks.append(Jall)
        if self.estimate_target:
            Jtg = np.zeros((n, 6, 6))
            Jtg[:, :3, :3] = R_P
            Jtg[:, 3:, 3:] = R_P @ R_T
            blocks.append(Jtg)
        J = np.concatenate(blocks, axis=2)
        if self.residual_frame == "instrument":  # r_instrument = R_I r_base, per row
            return np.concatenate([np.einsum("nij,njp->nip", R_I, J[:, :3]),
                                   np.einsum("nij,njp->nip", R_I, J[:, 3:])], axis=1)
        A = self._alignment(delta)
        if A is not None:  # residuals in the canonical base frame (see residuals())
            J = np.concatenate([np.einsum("ij,njp->nip", A, J[:, :3]),
                                np.einsum("ij,njp->nip", A, J[:, 3:])], axis=1)
        return J

    def update(self, delta: Array, step: Array) -> Array:
        inner, d_inst, d_targ = self.split(delta)
        s_inner, s_inst, s_targ = self.split(step)
        new_inner = self.inner.update(inner, s_inner)
        # Frame steps compose on the manifold; re-express as perturbations of the nominal.
        parts = [new_inner]
        if self.estimate_instrument:
            for I0, d, st in zip(self.instrument_T_base, d_inst, s_inst):
                parts.append(_left_delta(I0, _perturb_left(_perturb_left(I0, d), st)))
        if self.estimate_target:
            T_new = _perturb_right(_perturb_right(self.output_T_target, d_targ), s_targ)
            parts.append(_right_delta(self.output_T_target, T_new))
        return np.concatenate(parts)

    def describe(self, delta: Array) -> dict[str, Any]:
        inner, _, _ = self.split(delta)
        out = dict(self.inner.describe(inner))
        I, T = self.frames(delta)
        out["measurement_frames"] = {
            "instrument_T_base": I.tolist() if self.estimate_instrument else None,
            "output_T_target": T.tolist() if self.estimate_target else None,
        }
        if self.estimate_instrument and len(self.session_names) > 1:
            out["measurement_frames"]["instrument_T_base_by_session"] = {
                name: pose.tolist()
                for name, pose in zip(self.session_names, self.instrument_frames(delta))}
        return out


def _left_delta(nominal: Array, pose: Array) -> Array:
    from pincal.rotations import so3_log

    R = rpy_to_matrix(pose[3:]) @ rpy_to_matrix(nominal[3:]).T
    return np.concatenate([pose[:3] - nominal[:3], so3_log(R)])


def _right_delta(nominal: Array, pose: Array) -> Array:
    from pincal.rotations import so3_log

    R = rpy_to_matrix(nominal[3:]).T @ rpy_to_matrix(pose[3:])
    return np.concatenate([pose[:3] - nominal[:3], so3_log(R)])


def initial_frames_by_session(measurements: Any, base_poses: Array, frames: Sequence[str], *,
                              instrument_T_base: Array | None = None,
                              output_T_target: Array | None = None) -> tuple[Array, Array]:
    """Closed-form first estimates of the unknown ``frames`` for ``measurements`` whose
    platform poses ``base_poses`` (N, 6) a mechanism's forward kinematics gave:
    ``(instrument_T_base, output_T_target)``, one instrument frame per measurement session
    (S, 6) when there are several. The target (shared) is estimated with the largest
    session's instrument frame; each other session's instrument frame then with that
    target."""
    names, index = measurements.session_names, measurements.session_index
    inst, targ = "instrument" in frames, "target" in frames
    order = np.argsort([-np.count_nonzero(index == k) for k in range(len(names))], kind="stable")
    rows = index == order[0]
    I_first, T0 = initial_frames(
        measurements.poses[rows], base_poses[rows], instrument=inst, target=targ,
        position_only=measurements.position_only, instrument_T_base=instrument_T_base,
        output_T_target=output_T_target)
    if len(names) == 1:
        return I_first, T0
    I0 = np.zeros((len(names), 6))
    I0[order[0]] = I_first
    for k in order[1:]:
        rows = index == k
        I0[k], _ = initial_frames(measurements.poses[rows], base_poses[rows], instrument=inst,
                                  target=False, position_only=measurements.position_only,
                                  instrument_T_base=instrument_T_base, output_T_target=T0)
    return I0, T0


def initial_frames(
    measured: Array,
    base_poses: Array,
    *,
    instrument: bool = True,
    target: bool = True,
    position_only: bool = False,
    instrument_T_base: Array | None = None,
    output_T_target: Array | None = None,
    iterations: int = 20,
) -> tuple[Array, Array]:
    """Closed-form first estimates of ``instrument_T_base`` and ``output_T_target``.

    ``measured`` (N, 6) are instrument readings of the target, ``base_poses``
    (N, 6) the model's output poses for the same readings. With full poses:
    the instrument rotation maps the rotation axes of pose-to-pose motions in
    the base frame onto those seen by the instrument (``R_M,k R_M,0^T =
    R_I (R_P,k R_P,0^T) R_I^T``), solved by an SVD fit of the rotation
    vectors; the target rotation is the chordal mean of ``R_P^T R_I^T R_M``;
    the translations follow by linear least squares. With positions only, a
    rigid registration of the output positions onto the measured points,
    alternated with a least-squares target offset. Frames that are known
    (``instrument`` / ``target`` False) keep the given (or identity) values.
    Needs poses that rotate about at least two different axes.
    """
    from pincal.instruments import fit_pose_to_points
    from pincal.rotations import pose_to_transform, so3_log

    I0 = np.zeros(6) if instrument_T_base is None else np.asarray(instrument_T_base, float)
    T0 = np.zeros(6) if output_T_target is None else np.asarray(output_T_target, float)
    R_I, t_I = pose_to_transform(I0)
    R_T, t_T = pose_to_transform(T0)
    Rp, tp = pose_to_transform(np.asarray(base_poses, float))
    Rm, tm = pose_to_transform(np.asarray(measured, float))
    n = len(Rp)

    def solve_translations(R_I: Array) -> tuple[Array, Array]:
        # t_M = R_I R_P t_T + R_I t_P + t_I  (linear in t_T, t_I)
        cols, rhs = [], (tm - np.einsum("ij,nj->ni", R_I, tp)).reshape(-1)
        if target:
            cols.append(np.einsum("ij,njk->nik", R_I, Rp).reshape(3 * n, 3))
        if instrument:
            cols.append(np.tile(np.eye(3), (n, 1)))
        if not cols:
            return t_T, t_I
        A = np.hstack(cols)
        x, *_ = np.linalg.lstsq(A, rhs - (0 if target else np.einsum("ij,njk,k->ni", R_I, Rp, t_T).reshape(-1))
                                - (0 if instrument else np.tile(t_I, n)), rcond=None)
        tt = x[:3] if target else t_T
        ti = x[-3:] if instrument else t_I
        return tt, ti

    if position_only:
        for _ in range(iterations):
            pts = np.einsum("nij,j->ni", Rp, t_T) + tp  # target positions, base frame
            if instrument:
                reg = fit_pose_to_points(pts, tm[None])[0]
                R_I, t_I = pose_to_transform(reg)
            t_T, t_I = solve_translations(R_I)
        return (np.concatenate([t_I, matrix_to_rpy(R_I)]), np.concatenate([t_T, matrix_to_rpy(R_T)]))

    if instrument:
        # Rotation axes of relative motions, seen in the base frame and by the instrument.
        a = so3_log(Rp @ np.swapaxes(Rp[:1], 1, 2))
        b = so3_log(Rm @ np.swapaxes(Rm[:1], 1, 2))
        keep = np.linalg.norm(a, axis=1) > 1e-6
        if np.count_nonzero(keep) >= 2:
            H = a[keep].T @ b[keep]
            U, _, Vt = np.linalg.svd(H)
            d = np.sign(np.linalg.det(Vt.T @ U.T))
            R_I = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    if target:
        S = np.einsum("nji,kj,nkl->il", Rp, R_I, Rm)  # Σ R_P^T R_I^T R_M
        U, _, Vt = np.linalg.svd(S)
        R_T = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    t_T, t_I = solve_translations(R_I)
    return (np.concatenate([t_I, matrix_to_rpy(R_I)]), np.concatenate([t_T, matrix_to_rpy(R_T)]))
