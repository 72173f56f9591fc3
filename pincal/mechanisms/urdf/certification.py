"""Accuracy certificates of a calibrated URDF robot (the glue to :mod:`pincal.certificate`).

What is certified
    The *deployed* robot in joint space: the controller turns a desired pose into
    joint readings ``q`` with the calibrated model (``calibrated.yaml``) and the real
    robot, with its unknown true geometry, goes to ``FK(true, q)``. Its pose error
    at ``q`` is ``e(q) = pose_error(FK(true, q), FK(calibrated, q))`` (position
    [m], rotation vector in the base frame [rad]) of the measured frame (the
    sidecar's ``measured_frame``), to first order ``J(q) z`` with ``z = δp_true −
    δp_cal`` the deviation of the placement parameters (joint placements, joint
    offsets, closure anchors; transmissions when the calibration identified them)
    and ``J(q)`` the placement Jacobian at the calibrated robot. This is the same
    quantity as the hexapod's (``q = IK(calibrated, x)`` for a desired pose ``x``),
    parametrised by the readings instead of the pose: the workspace is the robot's
    joint-space workspace (the sidecar's ``workspace: {joints: ...}`` or the URDF's
    limits, shrunk by 5 % of each range and restricted to configurations that
    assemble away from singularities, as ``pincal plan`` uses).

The measured rows
    Re-linearised at the calibrated robot with the calibration's error model,
    weights (``rot_weight``, axis weights) and measurement frames (each session's
    instrument frame); identified frames are nuisance parameters of ``z`` (they
    move the measured poses, not the robot).

The gauge (which parameters ``z`` has)
    The placement model proposes every joint placement, offset and anchor, most of
    them redundant; calibrate identifies a base set at the nominal robot (measurement
    frames first, then offsets, anchors, joint translations, joint rotations: a
    parameter is kept when it adds a direction the ones before it do not span) and
    holds the others at nominal. ``z`` holds that base set, re-linearised at the
    calibrated robot. Every other parameter is, at the nominal robot, a combination of
    them at every configuration (structure, not the pose set: it is checked by the
    rank of the measured rows stacked with the rows of 60 configurations spread over
    the joint-space workspace, and a parameter the workspace would identify but the
    measurements did not joins ``z``, where it leaves the polytope unbounded and a
    group whose error it moves UNBOUNDED rather than hidden). Holding them at their
    calibrated values is then a choice of parametrisation, except where they trade
    with an identified frame -- a rigid motion of the base (tool) against the
    instrument (target) frame -- where it fixes the gauge as calibrate does: the robot
    keeps its calibrated base and tool placements and the pose error is that in the
    calibrated robot's base frame. At the calibrated robot some of these exact
    redundancies are broken by second-order amounts (relative singular values of
    ~1e-7 on the Delta): the certificate does not treat those as identified -- the
    consistent set along them would be ~10^7 times wider than the instrument bound
    and the linearisation meaningless -- which neglects their effect, of second
    order in the parameter errors (module docstring of the remainder below).
    The identifiable count stated is ``(rank of the measured rows on z, parameters
    of the model, parameters held fixed)``.

Linearisation remainder (not rigorous)
    Second derivatives by central differences of the placement Jacobian (step
    ``1e-5`` in each parameter's SI unit), at the measured rows and at sampled
    configurations, doubled to cover the configurations in between: the
    certificate says ``remainder: Hessian estimate at sampled poses, doubled``.
    There is no rigorous enclosure of the remainder or of the curvature over boxes
    of the workspace for a general mechanism, so no branch and bound either: the
    workspace maximum is found by search (corners, faces, random configurations,
    local ascent) and proven only at the evaluated configurations, whatever
    ``prove`` asks (the certificate's ``search.guarantee`` says so).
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
from pincal.error_models.frames import WithMeasurementFrames
from pincal.exceptions import ConvergenceError, InputError, UsageError
from pincal.identify.problem import build_problem, row_weights
from pincal.measurements import Measurements
from pincal.mechanisms.urdf.calibration import UrdfPlacementModel, joint_design_space, make_model
from pincal.mechanisms.urdf.robot import UrdfRobot

__all__ = ["certification_problem", "certify_urdf", "instrument_model", "true_pose_errors",
           "NO_PROOF", "URDF_ASSUMPTIONS"]

Array = NDArray[np.float64]
#: Finite-difference step of the Hessians [m, rad or 1].
HESSIAN_STEP = 1e-5
#: Configurations over the workspace that decide the structural base set.
STRUCTURAL_CONFIGURATIONS = 60
#: Radius of the default points-instrument targets of a URDF robot [m] (as simulate's).
TARGET_RADIUS = 0.1
#: Directions are evaluated this many configurations at a time (bounded memory).
CHUNK = 2000

NO_PROOF = ("no branch and bound for a URDF robot: the proof over the workspace box needs "
            "rigorous enclosures of the linearisation remainder and of the curvature over boxes "
            "of the workspace, which exist for the hexapod only; the workspace maximum is the "
            "search's, proven only at the searched configurations")

URDF_ASSUMPTIONS = [
    "every measured coordinate's error is within the stated instrument bound (pose instrument: "
    "each position component within EPS, each base-frame rotation-vector component within the "
    "angle bound; points instrument: each point coordinate within EPS, propagated to the pose "
    "through the linearised rigid fit)",
    "the placement error model (joint placements, joint offsets, closure anchors, and the "
    "transmissions if they were identified) describes the real robot exactly: no other error "
    "source (joint compliance, backlash, gear errors)",
    "the deployed robot is commanded in joint space: the bound is on pose_error(FK(true, q), "
    "FK(calibrated, q)) at commanded readings q of the joint-space workspace",
    "parameters outside the structural base set are held at their calibrated values (with "
    "identified instrument / target frames: the pose error is that in the calibrated robot's "
    "base frame, as calibrate fixes the gauge)",
    "the true parameters are those consistent with the measurements near the calibrated ones; "
    "the linearisation remainder is a Hessian estimate (central differences at sampled "
    "configurations, doubled), not a rigorous bound; third-order terms are neglected",
    "points instrument: the rigid fit's own second-order terms (about eps^2 / target radius) "
    "are neglected",
    "the bound over the workspace is the maximum found by search (corners, faces, random "
    "configurations, local ascent), proven only at the evaluated configurations",
]


def instrument_model(kind: str, *, targets: Array | None = None,
                     angle_per_length: float | None = None) -> InstrumentModel:
    """The instrument description; ``points`` defaults to ``pincal simulate``'s targets of a
    URDF robot (radius 0.1 m about the measured frame)."""
    from pincal.instruments import default_targets

    if kind == "points" and targets is None:
        targets = default_targets(TARGET_RADIUS)
    return InstrumentModel(kind, targets_platform=None if targets is None
                           else np.asarray(targets, dtype=float),
                           angle_per_length=angle_per_length)


def _frame_model(calibrated: UrdfRobot, measurements: Measurements, frames: Sequence[str],
                 gains: bool, by_session: Mapping[str, Array], session_index: Array | None
                 ) -> Any:
    names = tuple(measurements.session_names)
    I0 = calibrated.instrument_T_base
    I: Array | None = None if I0 is None else np.asarray(I0, dtype=float)
    if by_session:
        base = np.zeros(6) if I0 is None else np.asarray(I0, dtype=float)
        I = np.array([np.asarray(by_session.get(n, base), dtype=float) for n in names])
    return make_model(calibrated, "placement", tuple(frames), gains=gains, instrument_T_base=I,
                      output_T_target=calibrated.output_T_target, session_names=names,
                      session_index=session_index)


def certification_problem(
    calibrated: UrdfRobot,
    measurements: Measurements,
    *,
    nominal: UrdfRobot,
    rot_weight: float | None = None,
    axis_weights: Array | None = None,
    identified_frames: Sequence[str] = (),
    instrument_by_session: Mapping[str, Array] | None = None,
    gains: bool = False,
    max_condition: float = 100.0,
    base_parameters: Sequence[str] | None = None,
    structural_configurations: int = STRUCTURAL_CONFIGURATIONS,
) -> CertificationProblem:
    """The linearised rows of ``measurements`` at ``calibrated`` and its joint-space workspace
    (module docstring). ``rot_weight`` [m/rad] and ``axis_weights`` must be the calibration's
    (default: the robot's characteristic length); ``identified_frames`` (``"instrument"``,
    ``"target"``) and ``gains``: what the calibration identified besides the placements;
    ``instrument_by_session``: each session's instrument frame (a calibration's
    ``frames.by_session``). ``max_condition``: largest closure-Jacobian condition number of
    a commandable configuration (as ``pincal plan``). ``base_parameters``: the names of the
    parameters calibrate identified (its base set), ``nominal`` the robot it started
    from (where the mechanism's redundancies are exact); without ``base_parameters`` the base
    set is chosen at ``nominal`` from the measured configurations, as calibrate chooses it."""
    from pincal.design import sample_feasible
    from pincal.identify.identifiability import analyse_identifiability

    frames = tuple(identified_frames)
    bad = set(frames) - {"instrument", "target"}
    if bad:
        raise UsageError(f"identified frames {sorted(bad)}: valid: instrument, target")
    L = calibrated.characteristic_length() if rot_weight is None else float(rot_weight)
    weights = row_weights(L, axis_weights)
    comps = tuple(bool(c) for c in measurements.components)
    comp = np.nonzero(np.asarray(comps, dtype=bool) & (weights > 0))[0]
    names_s = tuple(measurements.session_names)
    index = np.asarray(measurements.session_index) if len(names_s) > 1 else None
    by_session = dict(instrument_by_session or {})
    em = _frame_model(calibrated, measurements, frames, gains, by_session, index)
    if isinstance(em, WithMeasurementFrames):
        # The instrument's error bounds hold per component in its own frame (a box rotated
        # into the base frame is not the same box).
        em.residual_frame = "instrument"
    robot = UrdfPlacementModel(calibrated, estimate_gains=gains)
    P_full, P_robot = em.n_params, robot.n_params
    names_full = em.parameter_names
    units = [p.unit for p in em.parameters]
    zero = em.zero()
    s_meas = np.asarray(measurements.readings, dtype=float)
    try:
        r, pred = em.residuals(zero, s_meas, measurements.poses)
        J_full = em.jacobian(zero, s_meas, pred)
    except ConvergenceError as err:
        raise err.naming(measurements.source, measurements.ids,
                         "the calibrated robot does not assemble at those measured readings"
                         ) from None
    prob = build_problem(r, J_full, components=comps, weights=weights,
                         parameter_names=names_full)
    if not np.all(np.isfinite(prob.A)) or not np.all(np.isfinite(prob.b)):
        raise InputError("the measured rows are not finite at the calibrated robot (does it "
                         "assemble at every measured configuration?)", source=measurements.source)
    # The base set: calibrate's (at the nominal robot), completed by what the workspace's
    # structure identifies there and the measurements did not (module docstring).
    ref = nominal
    em_n = _frame_model(ref, measurements, frames, gains, by_session, index)
    if em_n.parameter_names != names_full:
        raise InputError(f"the nominal robot {ref.name!r} has other placement parameters than "
                         f"the calibrated one {calibrated.name!r}: not the robot it started from")
    prefer = np.asarray(em.identification_priority(), dtype=float)

    def rows(model: Any, Q: Array) -> Array:
        J = model.jacobian(model.zero(), Q, model.predict(model.zero(), Q))
        return (J[:, comp, :] * weights[comp][None, :, None]).reshape(-1, P_full)

    try:
        A_n = rows(em_n, s_meas)
    except ConvergenceError as err:
        raise err.naming(measurements.source, measurements.ids,
                         f"the nominal robot {ref.name!r} the calibration started from does "
                         "not assemble at those measured readings") from None
    if base_parameters is None:
        chosen = analyse_identifiability(A_n, list(names_full), units, prefer=prefer)
        calib = np.asarray(chosen.identifiable_index, dtype=np.int64)
    else:
        lookup = {n: i for i, n in enumerate(names_full)}
        missing = [n for n in base_parameters if n not in lookup]
        if missing:
            raise InputError(f"identified parameters {missing[:5]} are not parameters of "
                             f"{calibrated.name!r}'s placement model")
        calib = np.array([lookup[n] for n in base_parameters], dtype=np.int64)
    space_n = joint_design_space(ref, max_condition=max_condition)
    Qr = sample_feasible(space_n, max(int(structural_configurations),
                                      int(np.ceil(2 * P_full / max(len(comp), 1)))),
                         np.random.default_rng(12345))
    em_r = _frame_model(ref, measurements, frames, gains, by_session,
                        None if index is None else np.zeros(len(Qr), dtype=int))
    # calibrate's set first, completed by what the workspace rows add to it
    first = prefer + np.isin(np.arange(P_full), calib) * (np.ptp(prefer) + 1.0)
    structural = analyse_identifiability(np.vstack([A_n, rows(em_r, Qr)]), list(names_full),
                                         units, prefer=first)
    base = np.union1d(calib, np.asarray(structural.identifiable_index, dtype=np.int64))
    measured = analyse_identifiability(prob.A[:, base], [names_full[i] for i in base],
                                       [units[i] for i in base])
    space = joint_design_space(calibrated, max_condition=max_condition)
    Pb = base.size
    in_robot = base < P_robot
    base_robot = base[in_robot]  # robot columns of z, in z's order
    where_robot = np.nonzero(in_robot)[0]
    r0 = robot.zero()

    def _robot_jacobian(delta: Array, Q: Array) -> Array:
        return robot.jacobian(delta, Q, robot.predict(delta, Q))

    def directions(Q: Array) -> Array:
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        out = np.zeros((Q.shape[0], 6, Pb))
        for s in range(0, Q.shape[0], CHUNK):
            try:
                J = _robot_jacobian(r0, Q[s:s + CHUNK])
            except ConvergenceError as err:
                raise _not_assembled_in_workspace(err, Q[s:s + CHUNK], calibrated) from None
            out[s:s + CHUNK][..., where_robot] = J[..., base_robot]
        return out

    cache: dict[Any, Array] = {}

    def row_hessians() -> Array:
        """(m, Pb, Pb) second derivatives of the weighted measured rows (central differences
        of the Jacobian of the rows' model, frames included)."""
        if "rows" in cache:
            return cache["rows"]
        n = s_meas.shape[0]
        H = np.zeros((n, len(comp), Pb, Pb))
        for kk, j in enumerate(base):
            d = np.zeros(P_full)
            d[j] = HESSIAN_STEP
            Jp = em.jacobian(d, s_meas, em.predict(d, s_meas))
            Jm = em.jacobian(-d, s_meas, em.predict(-d, s_meas))
            H[:, :, :, kk] = ((Jp - Jm)[:, comp][:, :, base] * weights[comp][None, :, None]
                              / (2 * HESSIAN_STEP))
        cache["rows"] = H.reshape(n * len(comp), Pb, Pb)
        return cache["rows"]

    def direction_hessians(Q: Array) -> Array:
        """(N, 6, Pb, Pb) second derivatives of the pose error at readings ``Q``
        (configurations already computed are taken from a cache)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        keys = [q.tobytes() for q in Q]
        todo = [i for i, k in enumerate(keys) if k not in cache]
        if todo:
            Qn = Q[todo]
            H = np.zeros((len(todo), 6, Pb, Pb))
            for kk, j in zip(where_robot, base_robot):
                d = np.zeros(P_robot)
                d[j] = HESSIAN_STEP
                try:
                    dJ = (_robot_jacobian(d, Qn) - _robot_jacobian(-d, Qn)) / (2 * HESSIAN_STEP)
                except ConvergenceError as err:
                    raise _not_assembled_in_workspace(err, Qn, calibrated) from None
                H[:, :, where_robot, kk] = dJ[..., base_robot]
            for jj, i in enumerate(todo):
                cache[keys[i]] = H[jj]
        return np.stack([cache[k] for k in keys])

    return CertificationProblem(
        A=prob.A[:, base], b=prob.b, row_pose=prob.row_pose, row_component=prob.row_component,
        pose_ids=tuple(measurements.ids), measured_poses=np.asarray(measurements.poses),
        components=comps, weights=weights, rot_weight=L,
        parameter_names=[names_full[i] for i in base], bounds=np.asarray(space.bounds, float),
        feasible=space.feasible, directions=directions, row_hessians=row_hessians,
        direction_hessians=direction_hessians,
        coordinates=tuple(calibrated.actuated_joints),
        coordinate_units=tuple(calibrated.joint_units),
        identifiable=(int(measured.rank), int(P_full), int(P_full - Pb)))


def _not_assembled_in_workspace(err: ConvergenceError, Q: Array,
                                robot: UrdfRobot) -> ConvergenceError:
    """A forward-kinematics failure at workspace configurations the certificate evaluated
    (not measured ones: their row numbers mean nothing to the user), with the readings."""
    bad = [r for r in err.rows if 0 < r <= len(Q)]
    units = ", ".join(f"{j} [{u}]" for j, u in zip(robot.actuated_joints, robot.joint_units))
    first = "; ".join("[" + ", ".join(f"{v:.6g}" for v in Q[r - 1]) + "]" for r in bad[:3])
    return ConvergenceError(
        f"the calibrated robot {robot.name!r} does not assemble at {len(bad) or 'some'} "
        f"configuration(s) of its joint-space workspace that the certificate evaluated (not "
        f"measured ones; readings of {units}: {first}{' ...' if len(bad) > 3 else ''}): its "
        f"forward kinematics did not converge there ({err})", rows=bad)


def certify_urdf(
    calibrated: UrdfRobot,
    measurements: Measurements,
    *,
    instrument: InstrumentModel | str = "points",
    bound: float | None = None,
    angle_bound: float | None = None,
    confidence: float | None = 0.95,
    sigma: float | None = None,
    targets: Array | None = None,
    rot_weight: float | None = None,
    axis_weights: Array | None = None,
    identified_frames: Sequence[str] = (),
    instrument_by_session: Mapping[str, Array] | None = None,
    gains: bool = False,
    nominal: UrdfRobot,
    base_parameters: Sequence[str] | None = None,
    max_condition: float = 100.0,
    options: SearchOptions | None = None,
) -> Certificate:
    """Certify the deployed ``calibrated`` robot from the ``measurements`` it came from.

    ``bound``: the instrument's error bound per measured coordinate [m] (guaranteed
    certificate); ``angle_bound`` [rad] for a pose instrument's rotation components
    (default ``bound / rot_weight``). ``sigma`` [m]: the Gaussian noise level (default:
    estimated from the residuals). ``targets`` (k, 3) [m]: a points instrument's targets
    in the measured frame (default: simulate's). ``nominal``, ``base_parameters``: the
    robot the calibration started from and the parameters it identified
    (:func:`certification_problem`). The search's options apply except
    ``prove``: there is no branch and bound for a URDF robot (:data:`NO_PROOF`).
    """
    if isinstance(instrument, str):
        kappa = None
        if angle_bound is not None:
            if bound is None or not bound > 0:
                raise UsageError("an angle bound needs the length bound it pairs with")
            kappa = float(angle_bound) / float(bound)
        instrument = instrument_model(instrument, targets=targets, angle_per_length=kappa)
    problem = certification_problem(calibrated, measurements, nominal=nominal,
                                    base_parameters=base_parameters, rot_weight=rot_weight,
                                    axis_weights=axis_weights,
                                    identified_frames=identified_frames,
                                    instrument_by_session=instrument_by_session, gains=gains,
                                    max_condition=max_condition)
    cert = certify_problem(problem, instrument, bound=bound, confidence=confidence, sigma=sigma,
                           options=options)
    workspace = (f"joint space of {calibrated.name!r}: readings of "
                 + ", ".join(f"{j} [{u}]" for j, u in zip(calibrated.actuated_joints,
                                                          calibrated.joint_units))
                 + "; the pose error is pose_error(FK(true, q), FK(calibrated, q)) of the "
                 f"measured frame {calibrated.spec.output_frame!r}")
    g = cert.guaranteed
    if g is not None:
        g.assumptions = list(URDF_ASSUMPTIONS)
        g.search["workspace"] = workspace
        g.search["proof_unavailable"] = NO_PROOF
        if "guarantee" in g.search:
            g.search["guarantee"] += f" ({NO_PROOF})"
    s = cert.statistical
    if s is not None:
        s.search["workspace"] = workspace
    return cert


def true_pose_errors(calibrated: UrdfRobot, actual: UrdfRobot, readings: Array) -> Array:
    """Pose errors (N, 6) [m, rad] of the real robot ``actual`` commanded at joint ``readings``
    by a controller that believes ``calibrated``: ``pose_error(FK(actual, q),
    FK(calibrated, q))`` -- what the certificate bounds."""
    from pincal.mechanisms.urdf.kinematics import forward_poses
    from pincal.rotations import pose_error

    q = np.atleast_2d(np.asarray(readings, dtype=float))
    return pose_error(forward_poses(actual, q), forward_poses(calibrated, q))
