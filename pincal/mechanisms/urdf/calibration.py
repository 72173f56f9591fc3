"""Calibrating any URDF robot: its error model, the fit, the record, plausibility, design.

The error model is the generic :class:`~pincal.error_models.placement.PlacementModel`
on the robot's mechanism: every joint placement (6 each), every actuated joint's
offset and every closure anchor (3 each, 6 for a weld) is proposed -- or the
sidecar's ``calibration_parameters`` -- and the identification keeps a base set
(QR with column pivoting; the dropped parameters stay at nominal and the record
names the combination that absorbs each). Measurement frames are preferred in
the base set, so that an unknown instrument frame takes the base's placement and
an unknown target frame the tool's: the robot keeps its nominal base and tool.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pincal.choices import FRAME_CHOICES, OUTLIER_MODES
from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import WithMeasurementFrames
from pincal.error_models.placement import (
    PlacementModel,
    PlacementParameter,
    all_placement_parameters,
    parameters_from_spec,
)
from pincal.exceptions import ConvergenceError, InputError, UsageError, warn
from pincal.mechanisms.urdf.robot import UrdfRobot

if TYPE_CHECKING:
    from pincal.calibration import Calibration
    from pincal.design import DesignSpace
    from pincal.measurements import Measurements

__all__ = ["UrdfPlacementModel", "UrdfFramesModel", "make_model", "calibrate_robot",
           "check_plausibility", "joint_design_space", "random_errors", "proposed_parameters"]

Array = NDArray[np.float64]
#: Model names a URDF robot accepts (``physical`` is its placement model).
URDF_MODELS = ("physical", "placement")


def proposed_parameters(robot: UrdfRobot) -> list[PlacementParameter]:
    """The sidecar's ``calibration_parameters``, or every placement, offset and anchor."""
    entries = robot.spec.extra.get("calibration_parameters")
    if entries is not None:
        return parameters_from_spec(entries, chain=robot.chain,
                                    source=f"{robot.source}: calibration_parameters")
    return all_placement_parameters(robot.chain)


#: Which placement parameters the identifiable set keeps first, by kind (higher first).
KIND_PRIORITY = {"offset": 4, "anchor": 3, "joint-t": 2, "joint-r": 1}


class UrdfPlacementModel(PlacementModel):
    """:class:`PlacementModel` of a :class:`UrdfRobot`, whose geometry is a robot again.

    The identifiable (base) set is chosen in a fixed order -- joint offsets, then closure
    anchors, joint translations, joint rotations, each in tree order -- keeping a
    parameter when it adds a direction the ones before it do not span. The choice then
    depends on the mechanism's structure, not on the pose set: parameters redundant only
    to first order (two with the same effect at nominal, different further away) are
    resolved the same way by every calibration of the robot."""

    def __init__(self, robot: UrdfRobot, select: Sequence[PlacementParameter] | None = None, *,
                 estimate_gains: bool = False) -> None:
        self.robot = robot
        super().__init__(robot.chain, proposed_parameters(robot) if select is None else select,
                         gains=np.array(robot.gains), offsets=np.array(robot.offsets),
                         estimate_gains=estimate_gains, gain_unit="1")

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        from pincal.mechanisms.urdf.kinematics import batched_evaluator

        ev = batched_evaluator(self.perturbed_chain(delta))
        if ev is None:
            return super().predict(delta, readings, initial=initial)
        q = ev.forward(self.joint_values(delta, readings), tol=self.fk_tol)
        self._batched = (bytes(np.ascontiguousarray(delta).tobytes()) + np.ascontiguousarray(
            readings, dtype=float).tobytes(), ev, q)
        return ev.poses(q)

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        from pincal.mechanisms.urdf.kinematics import batched_evaluator

        ev = batched_evaluator(self.perturbed_chain(delta))
        if ev is None:
            return super().jacobian(delta, readings, poses)
        key = bytes(np.ascontiguousarray(delta).tobytes()) + np.ascontiguousarray(
            readings, dtype=float).tobytes()
        cached = getattr(self, "_batched", None)
        if cached is not None and cached[0] == key:
            q = cached[2]
        else:
            q = ev.forward(self.joint_values(delta, readings), tol=self.fk_tol)
        return self.batched_jacobian(ev, q, delta, np.atleast_2d(readings))

    def identification_priority(self) -> Array:
        n = self.n_params
        out = np.zeros(n)
        for k, p in enumerate(self.select):
            kind = p.kind if p.kind != "joint" else f"joint-{p.component[0]}"
            out[k] = KIND_PRIORITY[kind] * 10 * n + (n - k)
        out[self._n_place:] = 0.5 * (n - np.arange(self._n_place, n))  # gains last
        return out

    def geometry(self, delta: Array) -> UrdfRobot:
        return self.robot.with_chain(self.perturbed_chain(delta), gains=self.gain_values(delta),
                                     offsets=self.offset_values(delta))


class UrdfFramesModel(WithMeasurementFrames):
    """Measurement frames on a URDF robot's model, preferred in the identifiable set."""

    def identification_priority(self) -> Array:
        inner = np.asarray(self.inner.identification_priority(), dtype=float)
        top = (inner.max() if inner.size else 0.0) + 1.0
        n = self.n_params - inner.size
        return np.concatenate([inner, top + (n - np.arange(n))])


def make_model(robot: UrdfRobot, name: str = "placement", unknown_frames: Sequence[str] = (), *,
               gains: bool = False, residual: str = "pose",
               instrument_T_base: Array | None = None, output_T_target: Array | None = None,
               session_names: Sequence[str] = ("",), session_index: Array | None = None,
               select: Sequence[PlacementParameter] | None = None) -> ErrorModel:
    """The error model of ``robot`` (``physical`` and ``placement`` are the same here)."""
    frames = set(unknown_frames)
    bad = frames - set(FRAME_CHOICES)
    if bad:
        raise UsageError(f"unknown frame(s) {sorted(bad)}; valid: {', '.join(FRAME_CHOICES)}")
    if name not in URDF_MODELS:
        raise UsageError(f"model {name!r}: a URDF robot's error model is its joint placements, "
                         f"offsets and closure anchors: {' or '.join(URDF_MODELS)} (the same); "
                         "seed60 is the paper's hexapod model")
    if residual != "pose":
        raise UsageError(f"residual {residual!r}: a URDF robot is calibrated on pose residuals "
                         "(leg-space residuals are the hexapod's)")
    model: ErrorModel = UrdfPlacementModel(robot, select, estimate_gains=gains)
    I = instrument_T_base if instrument_T_base is not None else robot.instrument_T_base
    T = output_T_target if output_T_target is not None else robot.output_T_target
    names = tuple(session_names) or ("",)
    if len(names) > 1 and "instrument" not in frames:
        raise UsageError(f"the measurements come from {len(names)} sessions "
                         f"({', '.join(names[:5])}): each has its own instrument frame, so "
                         "identify it with --unknown-frames instrument")
    if frames or I is not None or T is not None:
        model = UrdfFramesModel(model, instrument="instrument" in frames,
                                target="target" in frames, instrument_T_base=I,
                                output_T_target=T, session_names=names,
                                session_index=session_index)
    return model


def _initial_frames(robot: UrdfRobot, m: Measurements, frames: Sequence[str]
                    ) -> tuple[Array, Array]:
    """Closed-form first estimates of the unknown frames (one instrument frame per session)."""
    from pincal.error_models.frames import initial_frames_by_session
    from pincal.mechanisms.urdf.kinematics import forward_poses

    return initial_frames_by_session(m, forward_poses(robot, m.readings), frames,
                                     instrument_T_base=robot.instrument_T_base,
                                     output_T_target=robot.output_T_target)


def calibrate_robot(robot: UrdfRobot, measurements: Measurements, *, model: str = "physical",
                    method: str = "linf", solver: str = "auto", rot_weight: float | None = None,
                    axis_weights: Array | None = None, unknown_frames: Sequence[str] = (),
                    gains: bool = False, residual: str = "pose", outliers: str = "detect",
                    outlier_threshold: float | None = None, max_iter: int | None = None,
                    regularization: float = 0.0, strategy: str = "auto",
                    provenance: dict[str, Any] | None = None, **extra: Any) -> Calibration:
    """Calibrate ``robot`` from ``measurements``; a :class:`~pincal.calibration.Calibration`
    whose ``calibrated`` robot carries the identified placements, offsets and frames."""
    import warnings

    from pincal.calibration import Calibration, Frames
    from pincal.identify.calibrate import calibrate
    from pincal.identify.outliers import DEFAULT_THRESHOLD, detect_outliers

    if outliers not in OUTLIER_MODES:
        raise UsageError(f"outliers {outliers!r}: valid: {', '.join(OUTLIER_MODES)}")
    frames = tuple(unknown_frames)
    names = measurements.session_names
    index = measurements.session_index if len(names) > 1 else None
    I0 = T0 = None
    if frames:
        I0, T0 = _initial_frames(robot, measurements, frames)
    em = make_model(robot, model, frames, gains=gains, residual=residual, instrument_T_base=I0,
                    output_T_target=T0, session_names=names, session_index=index)
    L = robot.characteristic_length() if rot_weight is None else float(rot_weight)
    max_iter = 20 if max_iter is None else int(max_iter)
    options = {"axis_weights": axis_weights, "regularization": regularization,
               "strategy": strategy, **{k: v for k, v in extra.items() if k == "rcond"}}
    fit_meas, em_fit, report = measurements, em, None
    if outliers != "off" and len(measurements) > 1:
        comps = np.asarray(measurements.components)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            screen = calibrate(em, measurements, method="ls", rot_weight=L,
                               max_iter=min(max_iter, 4), axis_weights=axis_weights)
        w = screen.weights
        report = detect_outliers(screen.residuals_after[:, comps] * w[comps], measurements.ids,
                                 outlier_threshold or DEFAULT_THRESHOLD)
        if report.count:
            warn(report.message() + (" -- excluded from the fit (--exclude-outliers)"
                                     if outliers == "exclude" else
                                     " -- kept in the fit; pass --exclude-outliers to drop them"))
            if outliers == "exclude":
                keep = np.ones(len(measurements), dtype=bool)
                keep[report.rows] = False
                report.excluded = True
                fit_meas, em_fit = measurements.subset(keep), em.for_rows(keep)
    result = calibrate(em_fit, fit_meas, method=method, solver=solver, rot_weight=L,
                       max_iter=max_iter, **options)
    if report is not None and report.count:
        result.warnings.append(report.message())
    calibrated = em.geometry(result.delta)
    I, T = em.frames(result.delta)
    by_session: dict[str, Array] = {}
    if index is not None and isinstance(em, WithMeasurementFrames):
        by_session = {n: np.array(p) for n, p in zip(names, em.instrument_frames(result.delta))}
    calibrated = calibrated.replace(
        instrument_T_base=None if I is None else np.asarray(I, dtype=float),
        output_T_target=None if T is None else np.asarray(T, dtype=float),
        metadata={"calibration": {"model": model, "method": method, "n_poses": len(fit_meas),
                                  "rank": result.rank, "n_parameters": len(result.parameters),
                                  "nominal": robot.name}})
    recorded = {"method": method, "model": model, "solver": solver, "rot_weight": L,
                "axis_weights": None if axis_weights is None else [float(v) for v in axis_weights],
                "unknown_frames": list(frames), "gains": bool(gains), "residual": residual,
                "outliers": outliers, "outlier_threshold": outlier_threshold,
                "max_iter": max_iter, "regularization": float(regularization),
                "strategy": strategy, **{k: v for k, v in extra.items() if k == "rcond"}}
    notes = {k: v for k, v in result.notes.items()}
    return Calibration(
        mechanism="urdf", nominal=robot, calibrated=calibrated, model=model, method=method,
        solver=result.solver, solver_status=result.solver_status, converged=result.converged,
        iterations=result.iterations, parameters=tuple(result.parameters),
        identifiability=result.identifiability,
        frames=Frames(calibrated.instrument_T_base, calibrated.output_T_target, frames,
                      "" if not frames else "unknown frames are preferred in the identifiable "
                      "set: the robot keeps its nominal base and tool where they trade off",
                      by_session),
        measurements=measurements, fit_ids=tuple(result.row_ids),
        weights=np.asarray(result.weights, dtype=float),
        residuals_before=np.asarray(result.residuals_before, dtype=float),
        residuals_after=np.asarray(result.residuals_after, dtype=float),
        residual_space="pose", linear_fit_residuals=result.linear_fit_residuals,
        history=tuple(result.history), timings=dict(result.timings), options=recorded,
        outliers=None if report is None else report.to_dict(),
        warnings=tuple(result.warnings), notes=notes, provenance=dict(provenance or {}),
    )


def check_plausibility(robot: UrdfRobot, m: Measurements) -> None:
    """Refuse measurements whose spread of positions cannot come from their readings: a
    factor 1000, 25.4 or 57.3 between the measured and the predicted motion (wrong length
    or angle units). Rigid frames do not change a spread, so unknown frames do not matter."""
    from pincal.mechanisms.urdf.kinematics import forward_poses

    if m.readings.shape[1] != len(robot.actuated_joints):
        raise InputError(f"{m.readings.shape[1]} reading columns for {len(robot.actuated_joints)} "
                         f"actuated joints ({', '.join(robot.actuated_joints)})", source=m.source)
    lim = robot.joint_limits(urdf=True)
    span = lim[:, 1] - lim[:, 0]
    out = (m.readings < lim[:, 0] - 0.1 * span) | (m.readings > lim[:, 1] + 0.1 * span)
    if np.any(out):
        row, k = (int(v) for v in np.argwhere(out)[0])
        unit = robot.joint_units[k]
        raise InputError(f"{robot.actuated_joints[k]}: reading {m.readings[row, k]:.6g} {unit} is "
                         f"far outside the joint's limits [{lim[k, 0]:.4g}, {lim[k, 1]:.4g}] {unit} "
                         f"({int(out[:, k].sum())} rows): is the column's unit right (deg read "
                         "as rad, mm as m)?", source=m.source, row=row + 1,
                         column=robot.actuated_joints[k])
    if len(m) < 3:
        return
    try:
        pred = forward_poses(robot, m.readings)
    except ConvergenceError:
        raise InputError("the nominal robot cannot assemble at some of these readings: are the "
                         f"joint columns in the right units ({', '.join(robot.actuated_joints)})?",
                         source=m.source) from None
    spread_p = float(np.sqrt(np.sum(np.var(pred[:, :3], axis=0))))
    spread_m = float(np.sqrt(np.sum(np.var(m.poses[:, :3], axis=0))))
    if spread_p <= 1e-9 or spread_m <= 1e-12:
        return
    ratio = spread_m / spread_p
    if not (0.2 < ratio < 5.0):
        likely = min((1000.0, "mm read as m"), (25.4, "inches read as mm"), (57.2958, "degrees "
                     "read as radians"), (0.001, "m read as mm"), key=lambda f: abs(np.log(ratio / f[0])))
        raise InputError(f"the measured positions spread {spread_m:.4g} m, the nominal robot "
                         f"predicts {spread_p:.4g} m for these readings (ratio {ratio:.4g}); check "
                         f"the units of the position and joint columns (a factor {likely[0]:g}: "
                         f"{likely[1]}?)", source=m.source)


def joint_design_space(robot: UrdfRobot, *, model: str = "physical",
                       components: tuple[bool, ...] = (True,) * 6,
                       margin: float = 0.05, max_condition: float = 100.0) -> DesignSpace:
    """Where measurement configurations may go, in joint space: the actuated joints' limits
    (the sidecar's workspace, else the URDF's) shrunk by ``margin`` of their range, where the
    mechanism assembles with a closure-Jacobian condition number of at most
    ``max_condition``; what a configuration tells: the identification Jacobian's rows of
    ``model`` there."""
    from pincal.design import DesignSpace
    from pincal.identify.problem import row_weights

    em = make_model(robot, model)
    lim = robot.joint_limits()
    span = lim[:, 1] - lim[:, 0]
    bounds = np.column_stack([lim[:, 0] + margin * span, lim[:, 1] - margin * span])
    w = row_weights(robot.characteristic_length())
    comp = np.asarray(components, dtype=bool)

    def feasible(readings: Array) -> NDArray[np.bool_]:
        from pincal.mechanisms.urdf.kinematics import assembles

        r = np.atleast_2d(readings)
        ok = np.all((r >= bounds[:, 0] - 1e-12) & (r <= bounds[:, 1] + 1e-12), axis=1)
        if np.any(ok):
            idx = np.nonzero(ok)[0]
            ok[idx] = assembles(robot, r[idx], max_condition=max_condition)
        return ok

    def jacobian(readings: Array) -> Array:
        r = np.atleast_2d(readings)
        poses = em.predict(em.zero(), r)
        J = em.jacobian(em.zero(), r, poses)
        return J[:, comp, :] * w[comp][None, :, None]

    return DesignSpace(bounds=bounds, feasible=feasible, jacobian=jacobian,
                       names=em.parameter_names, coordinates="joints")


def random_errors(nominal: UrdfRobot, sigma: float, rng: np.random.Generator, *,
                  n_poses: int = 60, components: Sequence[bool] = (True,) * 6,
                  uniform: tuple[float, float] | None = None,
                  uniform_angles: tuple[float, float] | None = None,
                  configurations: Array | None = None
                  ) -> tuple[UrdfRobot, dict[str, float]]:
    """``(actual robot, {parameter: error})``: random errors of the parameters a calibration
    measuring ``components`` can identify (the base set at random configurations), N(0,
    sigma) [m] for lengths and N(0, sigma / L) [rad] for angles (L the robot's length per
    radian); ``uniform=(lo, hi)`` [m] and ``uniform_angles=(lo, hi)`` [rad]: magnitudes
    uniform in those ranges with random signs instead. ``configurations``: the readings at
    which the identifiable set is found (default: random ones in the joint-space
    workspace)."""
    from pincal.design import sample_feasible
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.identify.problem import row_weights

    em = UrdfPlacementModel(nominal)
    if configurations is None:
        r = sample_feasible(joint_design_space(nominal), n_poses, np.random.default_rng(12345))
    else:
        r = np.atleast_2d(np.asarray(configurations, dtype=float))
    J = em.jacobian(em.zero(), r, em.predict(em.zero(), r))
    L = nominal.characteristic_length()
    comps = np.asarray(components, dtype=bool)
    A = (J[:, comps] * row_weights(L)[comps][None, :, None]).reshape(-1, em.n_params)
    ident = analyse_identifiability(A, em.parameter_names, [p.unit for p in em.parameters],
                                    prefer=em.identification_priority())
    delta = np.zeros(em.n_params)
    units = np.array([p.unit for p in em.parameters])
    base = ident.identifiable_index
    size = np.where(units[base] == "rad", 1.0 / L, 1.0)
    if uniform is None:
        delta[base] = rng.normal(0.0, sigma, base.size) * size
    else:
        ang = uniform_angles if uniform_angles is not None else (uniform[0] / L, uniform[1] / L)
        lo = np.where(units[base] == "rad", ang[0], uniform[0])
        hi = np.where(units[base] == "rad", ang[1], uniform[1])
        delta[base] = rng.uniform(lo, hi) * rng.choice([-1.0, 1.0], base.size)
    return em.geometry(delta), {em.parameter_names[k]: float(delta[k]) for k in base}
