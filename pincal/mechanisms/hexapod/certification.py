"""Accuracy certificates of a calibrated hexapod (the glue to :mod:`pincal.certificate`).

What is certified is the *deployed* robot: the controller uses the calibrated
geometry (``calibrated.yaml``) to turn a desired pose ``q`` into readings
``s = IK(g_cal, q)``; the real robot, with its unknown true geometry, goes to
``FK(g_true, s)``. Its pose error at ``q`` is, to first order, ``J_q z`` with
``z = δp_true − δp_cal`` the physical parameters' deviation (per leg
``l0``, ``a`` (3), ``b`` (3)) and ``J_q`` the ``physical`` model's Jacobian
at ``g_cal`` and ``q``. The measurement rows are re-linearised at ``g_cal``
too, whatever model produced the calibration (``physical``, ``placement``,
even ``seed60``): the certificate is about the geometry that was written out.
With unknown measurement frames the frames' parameters join ``z`` as
nuisance parameters (they move the measured poses, not the robot).

The workspace is the geometry's workspace box, restricted to poses whose
readings are within the stroke and whose leg Jacobian condition number is
below ``max_condition`` (as for pose design).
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
from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import WithMeasurementFrames
from pincal.exceptions import InputError
from pincal.identify.problem import build_problem, row_weights
from pincal.instruments import default_targets
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.design import DEFAULT_MAX_CONDITION, hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import inverse_kinematics

__all__ = [
    "certification_problem",
    "certify_hexapod",
    "certify_calibration",
    "instrument_model",
    "physical_hessians",
    "true_pose_errors",
]

Array = NDArray[np.float64]
#: Finite-difference step of the Hessians [m or rad].
HESSIAN_STEP = 1e-5


def _physical_jacobian(a: Array, b: Array, R: Array, t: Array) -> Array:
    """The ``physical`` model's Jacobian (..., 6, 42) for geometries ``a``, ``b`` (..., 6, 3)
    at platform poses ``R`` (..., 3, 3), ``t`` (..., 3) (batched over geometries and poses;
    the same formula as :class:`~pincal.mechanisms.hexapod.error_models.PhysicalModel`)."""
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
    return J.reshape(J.shape[:-2] + (42,))


def physical_hessians(geometry: HexapodGeometry, readings: Array, poses: Array,
                      step: float = HESSIAN_STEP) -> Array:
    """Second derivatives (N, 6, 42, 42) of the pose error at fixed ``readings`` with respect
    to the ``physical`` parameters, at ``geometry`` (central differences of the Jacobian;
    ``H[n, i, j, k] = d J[n, i, j] / d p_k``). All 84 perturbed forward kinematics run as
    one vectorised Newton iteration started at ``poses`` (the unperturbed solutions)."""
    from pincal.rotations import rpy_to_matrix, so3_exp

    poses = np.atleast_2d(poses)
    n = poses.shape[0]
    P = 42
    D = np.concatenate([np.eye(P), -np.eye(P)]) * step  # (2P, 42)
    d = D.reshape(2 * P, 6, 7)
    a = geometry.a_platform[None] + d[:, :, 1:4]  # (2P, 6, 3)
    b = geometry.b_base[None] + d[:, :, 4:7]
    l0 = geometry.leg_offsets[None] + d[:, :, 0]
    target = l0[:, None, :] + np.asarray(readings)[None]  # (2P, N, 6)
    R = np.broadcast_to(rpy_to_matrix(poses[:, 3:]), (2 * P, n, 3, 3)).copy()
    t = np.broadcast_to(poses[:, :3], (2 * P, n, 3)).copy()
    aa, bb = a[:, None], b[:, None]  # (2P, 1, 6, 3)
    for _ in range(6):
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
    J = _physical_jacobian(aa, bb, R, t)  # (2P, N, 6, 42)
    H = (J[:P] - J[P:]) / (2 * step)  # (42 [k], N, 6, 42 [j])
    return np.transpose(H, (1, 2, 3, 0))


def instrument_model(kind: str, geometry: HexapodGeometry, *,
                     targets_platform: Array | None = None,
                     angle_per_length: float | None = None) -> InstrumentModel:
    """The instrument description; ``points`` defaults to ``pincal simulate``'s targets."""
    if kind == "points" and targets_platform is None:
        targets_platform = default_targets(geometry.characteristic_length())
    return InstrumentModel(kind, targets_platform=targets_platform,
                           angle_per_length=angle_per_length)


def certification_problem(
    calibrated: HexapodGeometry,
    measurements: Measurements,
    *,
    rot_weight: float | None = None,
    axis_weights: Array | None = None,
    identified_frames: Sequence[str] = (),
    instrument_by_session: Mapping[str, Array] | None = None,
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> CertificationProblem:
    """The linearised rows of ``measurements`` at ``calibrated`` and its workspace.

    ``rot_weight`` [m/rad] and ``axis_weights`` must be the calibration's (they
    define the weighted rows; default: the geometry's characteristic length).
    The rows are predicted through the geometry's own measurement frames
    (``instrument_T_base``, ``output_T_target``, the gauge-fixed frames of a
    calibration); those named in ``identified_frames`` (``"instrument"``,
    ``"target"``) were calibration parameters, and their deviations join ``z``
    as nuisance parameters (they move the measured poses, not the robot).
    ``instrument_by_session`` holds each measurement session's instrument frame (a
    calibration's ``frames.by_session``): the rows of a session are seen through its
    own frame, and with the instrument identified each session's frame is its own
    nuisance parameter, as in the fit. A session it does not name uses the geometry's
    ``instrument_T_base``.
    """
    if calibrated.workspace is None:
        raise InputError(f"geometry {calibrated.name!r} has no workspace: a certificate over the "
                         "workspace needs a 'workspace:' block")
    L = calibrated.characteristic_length() if rot_weight is None else float(rot_weight)
    weights = row_weights(L, axis_weights)
    inner = PhysicalModel(calibrated)
    em: ErrorModel = inner
    I, T = calibrated.instrument_T_base, calibrated.output_T_target
    by_session = dict(instrument_by_session or {})
    names = tuple(measurements.session_names)
    if I is not None or T is not None or identified_frames or by_session:
        I0 = np.zeros(6) if I is None else np.asarray(I, float)
        em = WithMeasurementFrames(
            inner, instrument="instrument" in identified_frames,
            target="target" in identified_frames,
            instrument_T_base=np.array([np.asarray(by_session.get(n, I0), float)
                                        for n in names]),
            output_T_target=None if T is None else np.asarray(T, float),
            session_names=names, session_index=np.asarray(measurements.session_index))
    P, P_in = em.n_params, inner.n_params
    zero = em.zero()
    s_meas = measurements.readings
    r, pred = em.residuals(zero, s_meas, measurements.poses)
    J = em.jacobian(zero, s_meas, pred)
    comps = measurements.components
    prob = build_problem(r, J, components=comps, weights=weights,
                         parameter_names=em.parameter_names)
    comp = np.nonzero(np.asarray(comps, dtype=bool) & (weights > 0))[0]
    space = hexapod_design_space(calibrated, max_condition=max_condition)

    def directions(Q: Array) -> Array:
        Q = np.atleast_2d(Q)
        Jd = inner.jacobian(inner.zero(), inverse_kinematics(calibrated, Q), Q)
        if P == P_in:
            return Jd
        out = np.zeros((Q.shape[0], 6, P))
        out[..., :P_in] = Jd
        return out

    cache: dict[Any, Array] = {}

    def row_hessians() -> Array:
        if "rows" in cache:
            return cache["rows"]
        n = s_meas.shape[0]
        if em is inner:
            H = physical_hessians(calibrated, s_meas, pred)[:, comp] * weights[comp][None, :, None, None]
            cache["rows"] = H.reshape(n * len(comp), P, P)
            return cache["rows"]
        H = np.zeros((n, len(comp), P, P))
        for k in range(P):
            d = np.zeros(P)
            d[k] = HESSIAN_STEP
            Jp = em.jacobian(d, s_meas, em.predict(d, s_meas, initial=pred))
            Jm = em.jacobian(-d, s_meas, em.predict(-d, s_meas, initial=pred))
            H[:, :, :, k] = ((Jp - Jm)[:, comp, :] * weights[comp][None, :, None]) / (2 * HESSIAN_STEP)
        cache["rows"] = H.reshape(n * len(comp), P, P)
        return cache["rows"]

    def direction_hessians(Q: Array) -> Array:
        """Hessians at ``Q``; poses already computed (both certificates use the corners)
        are taken from a cache."""
        Q = np.atleast_2d(Q)
        keys = [q.tobytes() for q in Q]
        todo = [i for i, k in enumerate(keys) if k not in cache]
        if todo:
            Qn = Q[todo]
            H = np.zeros((len(todo), 6, P, P))
            H[:, :, :P_in, :P_in] = physical_hessians(calibrated,
                                                      inverse_kinematics(calibrated, Qn), Qn)
            for j, i in enumerate(todo):
                cache[keys[i]] = H[j]
        return np.stack([cache[k] for k in keys])

    return CertificationProblem(
        A=prob.A, b=prob.b, row_pose=prob.row_pose, row_component=prob.row_component,
        pose_ids=measurements.ids, measured_poses=np.asarray(measurements.poses),
        components=tuple(comps), weights=weights, rot_weight=L,
        parameter_names=em.parameter_names, bounds=calibrated.workspace_absolute(),
        feasible=space.feasible, directions=directions, row_hessians=row_hessians,
        direction_hessians=direction_hessians)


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
    max_condition: float = DEFAULT_MAX_CONDITION,
    options: SearchOptions | None = None,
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
                                    instrument_by_session=instrument_by_session,
                                    max_condition=max_condition)
    return certify_problem(problem, instrument, bound=bound, confidence=confidence, sigma=sigma,
                   options=options)


def certify_calibration(result: Any, measurements: Measurements, **kwargs: Any) -> Certificate:
    """:func:`certify_hexapod` for a :class:`~pincal.identify.calibrate.CalibrationResult`."""
    if result.calibrated is None:
        from pincal.exceptions import InputError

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
    return certify_hexapod(result.calibrated, measurements, rot_weight=L,
                           axis_weights=None if np.allclose(axis, 1.0) else axis,
                           identified_frames=identified, **kwargs)


def true_pose_errors(calibrated: HexapodGeometry, actual: HexapodGeometry, poses: Array) -> Array:
    """Pose errors (N, 6) of the real robot ``actual`` commanded by ``calibrated`` at ``poses``."""
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics
    from pincal.rotations import pose_error

    poses = np.atleast_2d(poses)
    s = inverse_kinematics(calibrated, poses)
    return pose_error(forward_kinematics(actual, s, initial_poses=poses).poses, poses)
