"""Calibrating a hexapod: choose the error model, run the generic identification,
and turn the result into a calibrated geometry with its provenance."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from pincal.choices import FRAME_CHOICES, MODELS, OUTLIER_MODES, RESIDUALS
from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import WithMeasurementFrames
from pincal.exceptions import UsageError, warn
from pincal.identify.calibrate import CalibrationResult, calibrate
from pincal.identify.problem import row_weights
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.geometry import HexapodGeometry

if TYPE_CHECKING:
    from pincal.calibration import Calibration

__all__ = ["MODELS", "RESIDUALS", "OUTLIER_MODES", "make_model", "calibrate_hexapod",
           "FRAME_CHOICES", "calibration_record"]



def make_model(
    nominal: HexapodGeometry,
    name: str,
    unknown_frames: Sequence[str] = (),
    *,
    gains: bool = False,
    residual: str = "pose",
    instrument_T_base: np.ndarray | None = None,
    output_T_target: np.ndarray | None = None,
    session_names: Sequence[str] = ("",),
    session_index: np.ndarray | None = None,
) -> ErrorModel:
    """The error model ``name`` of ``nominal``.

    ``unknown_frames`` adds the instrument and/or target frames as parameters;
    frames not declared unknown stay at the given (or the geometry's) values.
    ``gains`` adds the six actuator gains; ``residual`` chooses pose-space or
    leg-space residuals (leg space: physical model only). ``session_names`` and each
    measurement row's ``session_index``: measurement sessions, each with its own
    instrument frame (``instrument_T_base`` then one pose per session).
    """
    frames = set(unknown_frames)
    bad = frames - set(FRAME_CHOICES)
    if bad:
        raise UsageError(f"unknown frame(s) {sorted(bad)}; valid: {', '.join(FRAME_CHOICES)}")
    if residual not in RESIDUALS:
        raise UsageError(f"residual {residual!r}: valid: {', '.join(RESIDUALS)}")
    I = instrument_T_base if instrument_T_base is not None else nominal.instrument_T_base
    T = output_T_target if output_T_target is not None else nominal.output_T_target
    has_frames = bool(frames) or I is not None or T is not None
    sessions = {"session_names": tuple(session_names) or ("",), "session_index": session_index}
    if len(sessions["session_names"]) > 1 and "instrument" not in frames:
        raise UsageError(f"the measurements come from {len(sessions['session_names'])} sessions "
                         f"({', '.join(sessions['session_names'][:5])}): each has its own "
                         "instrument frame, so identify it with --unknown-frames instrument "
                         "(or give the sessions one label if the instrument did not move)")
    if residual == "leg":
        if name != "physical":
            raise UsageError(f"--residual leg works with --model physical, not {name!r}")
        from pincal.mechanisms.hexapod.leg_space import LegSpaceModel

        return LegSpaceModel(nominal, gains=gains, instrument="instrument" in frames,
                             target="target" in frames, instrument_T_base=I, output_T_target=T,
                             **sessions)
    if name == "physical":
        model: ErrorModel = PhysicalModel(nominal)
    elif name == "seed60":
        model = Seed60Model(nominal)
    elif name == "placement":
        from pincal.mechanisms.hexapod.placement import HexapodPlacementModel

        model = HexapodPlacementModel(nominal, estimate_gains=gains)
    else:
        raise UsageError(f"model {name!r}: valid models are {', '.join(MODELS)}")
    if gains and name == "seed60":
        raise UsageError("--gains works with --model physical or placement; seed60 is the "
                         "paper's model as published, which has no actuator gains")
    if gains and name != "placement":
        from pincal.mechanisms.hexapod.actuators import WithGains

        model = WithGains(model)
    if has_frames:
        model = WithMeasurementFrames(model, instrument="instrument" in frames,
                                      target="target" in frames, instrument_T_base=I,
                                      output_T_target=T, **sessions)
    return model


def fix_gauge(geometry: HexapodGeometry, nominal: HexapodGeometry, I: np.ndarray | None,
              T: np.ndarray | None, *, base: bool, platform: bool
              ) -> tuple[HexapodGeometry, np.ndarray | None, np.ndarray | None]:
    """Re-express a calibration whose frames were unknown in canonical frames.

    When the instrument frame is identified, a rigid motion of the base frame is
    unobservable: moving every base joint and the instrument frame together
    changes no measurement. pincal fixes it by choosing the base frame in which
    the calibrated base joints best match the nominal ones (least squares, an
    SVD fit); likewise the platform frame against the nominal platform joints
    when the target frame is identified. Leg lengths, readings and every
    predicted measurement are unchanged: ``instrument_T_base . FK .
    output_T_target`` is invariant.
    """
    from pincal.error_models.frames import compose_poses
    from pincal.error_models.frames import invert_pose as inverse
    from pincal.instruments import fit_pose_to_points
    from pincal.mechanisms.hexapod.error_models import base_alignment_pose
    from pincal.rotations import pose_to_transform

    a, b = geometry.a_platform.copy(), geometry.b_base.copy()
    if base and I is not None:
        G = base_alignment_pose(geometry, nominal)  # b_nominal ~ G b
        R, t = pose_to_transform(G)
        b = b @ R.T + t
        I = compose_poses(I, inverse(G))
    if platform and T is not None:
        H = fit_pose_to_points(a, nominal.a_platform[None])[0]
        R, t = pose_to_transform(H)
        a = a @ R.T + t
        T = compose_poses(H, T)
    return geometry.replace(a_platform=a, b_base=b), I, T


def _pose_residuals(geometry: HexapodGeometry, measurements: Measurements, I: np.ndarray | None,
                    T: np.ndarray | None, session_index: np.ndarray | None = None) -> np.ndarray:
    """Measured minus predicted instrument pose, through the frames, in the base frame
    (``I``: one pose, one per session (S, 6), or ``None``; ``session_index``: each row's
    session in the model's numbering, default the measurements' own)."""
    from pincal.error_models.frames import observed_poses, to_base_frame
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics
    from pincal.rotations import pose_error

    if I is not None and np.ndim(I) == 2:
        I = np.asarray(I)[measurements.session_index if session_index is None
                          else session_index]
    P = observed_poses(forward_kinematics(geometry, measurements.readings).poses, I, T)
    e = to_base_frame(pose_error(measurements.poses, P), I)
    e[:, ~np.asarray(measurements.components)] = 0.0
    return e


def _screen_outliers(em: ErrorModel, measurements: Measurements, L: float, max_iter: int,
                     threshold: float, options: dict[str, Any], rounds: int = 3):  # noqa: ANN202
    """Least-squares fits on the poses believed clean, every pose re-scored each round."""
    import warnings

    from pincal.identify.outliers import detect_outliers

    comps = np.asarray(measurements.components)
    keep = np.ones(len(measurements), dtype=bool)
    report = None
    fit_opts = {k: v for k, v in options.items() if k in ("axis_weights", "rcond")}
    for _ in range(rounds):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = calibrate(em.for_rows(keep), measurements.subset(keep), method="ls",
                            rot_weight=L, max_iter=min(max_iter, 4), **fit_opts)
        if keep.all():  # the fit's own residuals are those of every pose
            r = fit.residuals_after
        else:
            r, _ = em.residuals(fit.delta, measurements.readings, measurements.poses)
        w = fit.weights if em.residual_space == "pose" else np.ones(6)
        report = detect_outliers(r[:, comps] * w[comps], measurements.ids, threshold, clean=keep)
        new_keep = np.ones(len(measurements), dtype=bool)
        new_keep[report.rows] = False
        if np.array_equal(new_keep, keep) or new_keep.sum() < 2:
            break
        keep = new_keep
    return report


def _initial_frames(nominal: HexapodGeometry, measurements: Measurements,
                    frames: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form first estimates of the unknown frames, one instrument frame per session
    (:func:`~pincal.error_models.frames.initial_frames_by_session`)."""
    from pincal.error_models.frames import initial_frames_by_session
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics

    base = forward_kinematics(nominal, measurements.readings).poses
    return initial_frames_by_session(measurements, base, frames,
                                     instrument_T_base=nominal.instrument_T_base,
                                     output_T_target=nominal.output_T_target)


# Geometric errors of a built hexapod are millimetres; a calibration that moves a joint by
# more than this share of the robot's size (or 10 mm) has probably absorbed something
# else: frames, units, the wrong nominal geometry.
LARGE_CORRECTION_SHARE = 0.01
LARGE_CORRECTION_MIN_M = 0.010


def _large_corrections(geometry: HexapodGeometry, nominal: HexapodGeometry) -> str:
    """A warning when the calibrated joints or leg offsets moved implausibly far from the
    nominal ones (empty when they did not)."""
    L = float(max(np.mean(np.hypot(p[:, 0], p[:, 1]))
                  for p in (nominal.a_platform, nominal.b_base)))  # the larger joint circle
    limit = max(LARGE_CORRECTION_SHARE * L, LARGE_CORRECTION_MIN_M)
    moves = []
    for what, cal, nom in (("platform joint a", geometry.a_platform, nominal.a_platform),
                           ("base joint b", geometry.b_base, nominal.b_base)):
        d = np.linalg.norm(np.asarray(cal) - np.asarray(nom), axis=1)
        moves += [(float(v), f"{what}{i + 1}") for i, v in enumerate(d)]
    d0 = np.abs(np.asarray(geometry.leg_offsets) - np.asarray(nominal.leg_offsets))
    moves += [(float(v), f"leg offset l0_{i + 1}") for i, v in enumerate(d0)]
    big = sorted((m for m in moves if m[0] > limit), reverse=True)
    if not big:
        return ""
    names = ", ".join(f"{n} by {v * 1e3:.4g} mm" for v, n in big[:4])
    return (f"the calibration moved {len(big)} joint position(s) or leg offset(s) more than "
            f"{limit * 1e3:.3g} mm ({LARGE_CORRECTION_SHARE:.0%} of the radius of its larger "
            f"joint circle, {L * 1e3:.4g} mm, or 10 mm) from the nominal geometry: {names}. "
            "Geometric errors of a built robot are rarely this large: check the nominal geometry, the units of the "
            "readings and poses, and the frames (--unknown-frames instrument,target when the "
            "instrument or the measured point is not where the geometry says)")


def calibrate_hexapod(
    nominal: HexapodGeometry,
    measurements: Measurements,
    *,
    model: str = "physical",
    method: str = "linf",
    solver: str = "auto",
    rot_weight: float | None = None,
    unknown_frames: Sequence[str] = (),
    gains: bool = False,
    residual: str = "pose",
    outliers: str = "detect",
    outlier_threshold: float | None = None,
    max_iter: int | None = None,
    nominal_spec: str | None = None,
    held_out: Measurements | None = None,
    geometry_check: bool = True,
    **options: Any,
) -> CalibrationResult:
    """Calibrate ``nominal`` from ``measurements``; ``result.calibrated`` is the new geometry
    (``None`` for a ``seed60`` estimate whose geometry is not written, see below).

    ``rot_weight`` defaults to the mean distance of the platform joints from
    the platform's z axis [m/rad]. ``max_iter`` defaults to 20 (1 for
    ``seed60``, whose Jacobian is not the derivative of the forward
    kinematics: the paper solves it once). Unknown frames start from a
    closed-form estimate (:func:`pincal.error_models.frames.initial_frames`).
    ``outliers``: ``detect`` flags poses with gross errors after a robust L1
    fit and warns, naming them; ``exclude`` also leaves them out of the fit
    (reporting the fit with them too); ``off`` skips the check.

    ``seed60`` is the paper's linear model: its residuals after are the paper's
    ``δΩ_m - J δp``, and ``result.linear_prediction`` holds ``J δp`` at every fit pose.
    The geometry of its ``δl, δa, δb`` becomes ``result.calibrated`` only when it passes
    :func:`~pincal.mechanisms.hexapod.seed60_geometry.geometry_gate` (assembles at every
    measured pose, fits them no worse than nominal, lowers the error at the
    ``held_out`` measurements or, without them, in a cross-validation); then
    ``residuals_after`` are that geometry's. ``result.notes["geometry"]`` says what was
    decided and why. ``geometry_check=False`` skips the gate (no geometry is written).
    """
    import warnings

    from pincal.identify.outliers import DEFAULT_THRESHOLD

    if outliers not in OUTLIER_MODES:
        raise UsageError(f"outliers {outliers!r}: valid: {', '.join(OUTLIER_MODES)}")
    frames = tuple(unknown_frames)
    names = measurements.session_names
    index = measurements.session_index if len(names) > 1 else None
    I0 = T0 = None
    if frames:
        I0, T0 = _initial_frames(nominal, measurements, frames)
    em = make_model(nominal, model, frames, gains=gains, residual=residual,
                    instrument_T_base=I0, output_T_target=T0, session_names=names,
                    session_index=index)
    L = nominal.characteristic_length() if rot_weight is None else float(rot_weight)
    if max_iter is None:
        max_iter = 1 if model == "seed60" else 20

    fit_meas, em_fit = measurements, em
    report = None
    if outliers != "off" and len(measurements) > 1:
        report = _screen_outliers(em, measurements, L, max_iter, outlier_threshold or DEFAULT_THRESHOLD,
                                  options)
        if report.count:
            if outliers == "exclude":
                msg = report.message() + " -- excluded from the fit (--exclude-outliers)"
            else:
                msg = report.message() + " -- kept in the fit; pass --exclude-outliers to drop them"
            warn(msg)
        if outliers == "exclude" and report.count:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                with_all = calibrate(em, measurements, method=method, solver=solver, rot_weight=L,
                                     max_iter=max_iter, **options)
            report.excluded = True
            report.fit_with_outliers = with_all.to_dict()["fit"]["after"]
            keep = np.ones(len(measurements), dtype=bool)
            keep[report.rows] = False
            fit_meas = measurements.subset(keep)
            em_fit = em.for_rows(keep)

    result = calibrate(em_fit, fit_meas, method=method, solver=solver, rot_weight=L,
                       max_iter=max_iter, **options)
    if report is not None:
        result.notes["outliers"] = report.to_dict()
        if report.count:
            result.warnings.append(report.message())
    if model == "seed60":
        # The linear model's prediction of the pose errors at every fit pose (eq. 22).
        result.linear_prediction = result.residuals_before - result.residuals_after
        result.after_model = "linear model"
        if not geometry_check:
            result.notes["geometry"] = {"written": False, "reason": "not checked "
                                        "(geometry_check=False): no geometry written"}
            result.calibrated = None
            return result
        from pincal.mechanisms.hexapod.seed60_geometry import geometry_gate

        def refit(rows: np.ndarray) -> np.ndarray:
            return calibrate(em_fit.for_rows(rows), fit_meas.subset(rows), method=method,
                             solver=solver, rot_weight=L, max_iter=max_iter, **options).delta

        written, gate, r_geometry = geometry_gate(em, result.delta, nominal, fit_meas,
                                                  measurements, held_out, result.weights, refit)
        result.notes["geometry"] = gate
        if not written:
            result.calibrated = None
            return result
        result.residuals_after = r_geometry
        result.after_model = "geometry"
    geometry = em.geometry(result.delta)
    I, T = em.frames(result.delta)
    if index is not None:
        I = em.instrument_frames(result.delta)  # (S, 6): one per session
    if frames:
        geometry, I, T = fix_gauge(geometry, nominal, I, T, base="instrument" in frames,
                                   platform="target" in frames)
        result.notes["gauge"] = (
            "unknown frames: the base frame (and/or platform frame) is the one in which the "
            "calibrated joints best match the nominal ones; measurements are unaffected")
    moved = _large_corrections(geometry, nominal)
    if moved:
        warn(moved)
        result.warnings.append(moved)
    I_all = None if I is None else np.atleast_2d(I)
    if I is not None or T is not None:
        # The geometry file holds one instrument frame: the first session's.
        geometry = geometry.replace(instrument_T_base=None if I_all is None else I_all[0],
                                    output_T_target=T)
    mf = result.notes.get("measurement_frames")
    if mf:
        # The identified frames as they go with the calibrated (gauge-fixed) geometry.
        result.notes["measurement_frames"] = {
            "instrument_T_base": None if mf.get("instrument_T_base") is None
            else list(map(float, I_all[0])),
            "output_T_target": None if mf.get("output_T_target") is None else list(map(float, T)),
        }
        if index is not None and mf.get("instrument_T_base") is not None:
            result.notes["measurement_frames"]["instrument_T_base_by_session"] = {
                name: list(map(float, pose)) for name, pose in zip(names, I_all)}
    result.notes["residual"] = residual
    if residual == "leg":
        # Report pose accuracy too: leg residuals are not pose errors.
        leg = {"before_max_mm": float(np.max(np.abs(result.residuals_before)) * 1e3),
               "after_max_mm": float(np.max(np.abs(result.residuals_after)) * 1e3),
               "after_rms_mm": float(np.sqrt(np.mean(result.residuals_after ** 2)) * 1e3)}
        result.notes["leg_residuals"] = leg
        I_nom, T_nom = em.frames(em.zero())
        if index is not None:
            I_nom = em.instrument_frames(em.zero())
        # The model's session numbering: a session dropped whole as outliers keeps its place.
        rows = getattr(em_fit, "session_index", None)
        result.residuals_before = _pose_residuals(nominal, fit_meas, I_nom, T_nom, rows)
        result.residuals_after = _pose_residuals(geometry, fit_meas, I, T, rows)
        result.weights = row_weights(L, options.get("axis_weights"))
    meta = dict(nominal.metadata)
    meta.pop("calibration", None)
    block: dict[str, Any] = {
        "model": model,
        "method": method,
        "residual": residual,
        "gains": bool(gains),
        "unknown_frames": list(frames),
        "solver": result.solver,
        "solver_status": result.solver_status,
        "iterations": result.iterations,
        "converged": result.converged,
        "n_poses": len(fit_meas),
        "rank": result.rank,
        "n_parameters": len(result.parameters),
        "dropped_parameters": result.identifiability.dropped,
        "rot_weight_m_per_rad": L,
        "nominal": nominal.name,
        "nominal_spec": nominal_spec or nominal.name,
        "fit_max_position_mm": result.after.position_max * 1e3,
        "fit_max_orientation_deg": float(np.degrees(result.after.orientation_max)),
    }
    if report is not None and report.count:
        block["outliers"] = {"ids": report.ids, "excluded": report.excluded}
    if "left_out" in result.notes:
        block["left_out"] = result.notes["left_out"]
        block["left_out_reason"] = result.notes.get("left_out_reason", "")
    meta["calibration"] = block
    result.calibrated = geometry.replace(metadata=meta)
    return result


def calibration_record(result: CalibrationResult, nominal: HexapodGeometry,
                       measurements: Measurements, *, options: dict[str, Any],
                       provenance: dict[str, Any] | None = None) -> Calibration:
    """The :class:`~pincal.calibration.Calibration` record of a hexapod calibration
    (``measurements``: every measurement given, outliers included)."""
    from pincal.calibration import Calibration, Frames

    g = result.calibrated
    identified = tuple(options.get("unknown_frames", ()))
    outliers = result.notes.get("outliers")
    by_session = {k: np.array(v, dtype=float) for k, v in
                  (result.notes.get("measurement_frames") or {}).get(
                      "instrument_T_base_by_session", {}).items()}
    if g is not None:
        frames = Frames(g.instrument_T_base, g.output_T_target, identified,
                        str(result.notes.get("gauge", "")), by_session)
    else:  # no geometry written: the frames the (linear) model was fitted with
        mf = result.notes.get("measurement_frames") or {}

        def pose(key: str) -> np.ndarray | None:
            v = mf.get(key, getattr(nominal, key, None))
            return None if v is None else np.asarray(v, dtype=float)

        frames = Frames(pose("instrument_T_base"), pose("output_T_target"), identified, "",
                        by_session)
    return Calibration(
        mechanism="hexapod", nominal=nominal, calibrated=g, model=result.model,
        method=result.method, solver=result.solver, solver_status=result.solver_status,
        converged=result.converged, iterations=result.iterations,
        parameters=tuple(result.parameters), identifiability=result.identifiability,
        frames=frames,
        measurements=measurements, fit_ids=tuple(result.row_ids),
        weights=np.asarray(result.weights, dtype=float),
        residuals_before=np.asarray(result.residuals_before, dtype=float),
        residuals_after=np.asarray(result.residuals_after, dtype=float),
        residual_space=str(result.notes.get("residual", "pose")),
        linear_fit_residuals=result.linear_fit_residuals,
        linear_prediction=result.linear_prediction, after_model=result.after_model,
        geometry_gate=result.notes.get("geometry"),
        history=tuple(result.history), timings=dict(result.timings), options=dict(options),
        outliers=None if outliers is None else dict(outliers),
        warnings=tuple(result.warnings),
        notes={k: v for k, v in result.notes.items() if k not in ("outliers", "geometry")},
        provenance=dict(provenance or {}),
    )
