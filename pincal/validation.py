"""Validation: how well a calibration predicts measurements it was not fitted to.

For each measured pose (readings + measured pose), the error of a model is
``pose_error(measured, observe(model, readings))``: where the instrument saw the
target minus where the model says the readings put it. Computed for the
nominal robot ("before") and the calibrated one ("after"); to first order it is
also the error the model makes when it commands a pose. Indicators follow the
paper's Table 7 (:mod:`pincal.metrics`).

When the calibration identified measurement frames (an instrument frame, a
target offset), both models are observed through the *calibrated* frames: the
frames describe the measuring set-up, not the robot, so "before" isolates what
calibrating the robot's geometry changed.

A :class:`ValidationResult` is a record (``validation.json``, schema
``pincal.validation/1``) that reads and writes itself.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal._chunks import map_rows
from pincal.error_models.base import ErrorModel, Parameter
from pincal.measurements import Measurements
from pincal.metrics import Indicators, indicators, pose_error_norms
from pincal.rotations import pose_error

__all__ = ["ValidationResult", "validate_calibration", "validate_robot", "register_instrument",
           "SCHEMA", "RANGE_DEFINITION"]

Array = NDArray[np.float64]
SCHEMA = "pincal.validation/1"
#: How every table that shows a "range" defines it.
RANGE_DEFINITION = ("range = largest minus smallest signed error component, over the poses "
                    "and the three axes (the paper's Table 7)")


@dataclass(frozen=True, eq=False)
class ValidationResult:
    """Prediction errors before and after calibration at held-out poses.

    Attributes
    ----------
    ids, components:
        The measurements' labels and which pose components were measured.
    errors_before, errors_after:
        (N, 6) pose errors of the nominal and the calibrated robot [m, rad].
    measurements:
        Where the measurements came from (``source``, ``sha256``).
    calibration:
        Which calibration was validated (its folder, model and method).
    """

    ids: tuple[str, ...]
    components: tuple[bool, ...]
    errors_before: Array
    errors_after: Array
    measurements: Mapping[str, Any] = field(default_factory=dict)
    calibration: Mapping[str, Any] = field(default_factory=dict)
    errors_before_registered: Array | None = None
    errors_after_registered: Array | None = None
    registration: Mapping[str, Any] = field(default_factory=dict)

    @property
    def before(self) -> Indicators:
        """Indicators of the nominal robot, through the calibration's frames [m, rad]."""
        return indicators(self.errors_before, self.components)

    @property
    def after(self) -> Indicators:
        """Indicators of the calibrated robot, through the calibration's frames [m, rad]."""
        return indicators(self.errors_after, self.components)

    @property
    def registered(self) -> bool:
        return self.errors_after_registered is not None

    @property
    def before_registered(self) -> Indicators | None:
        """With each session's instrument frame re-fitted to these measurements."""
        return None if self.errors_before_registered is None else indicators(
            self.errors_before_registered, self.components)

    @property
    def after_registered(self) -> Indicators | None:
        """With each session's instrument frame re-fitted to these measurements."""
        return None if self.errors_after_registered is None else indicators(
            self.errors_after_registered, self.components)

    def summary(self) -> str:
        """The four indicators (paper Table 7) before and after, in mm and degrees; with
        registration, also after re-fitting the instrument frame. ``range`` is the largest
        minus the smallest signed error component (the paper's Table 7)."""
        def table(b: Indicators, a: Indicators, title: str) -> list[str]:
            lines = [f"{title}   {'position [mm]':>23s}   {'orientation [deg]':>23s}",
                     f"{'':10s}{'before':>11s} {'after':>11s}   {'before':>11s} {'after':>11s}"]
            for key, label in (("max", "maximum"), ("range", "range"), ("mean", "average"),
                               ("rms", "RMS")):
                lines.append(f"{label:10s}{getattr(b, f'position_{key}') * 1e3:11.4f} "
                             f"{getattr(a, f'position_{key}') * 1e3:11.4f}   "
                             f"{np.degrees(getattr(b, f'orientation_{key}')):11.5f} "
                             f"{np.degrees(getattr(a, f'orientation_{key}')):11.5f}")
            return lines

        lines = table(self.before, self.after, f"{len(self.ids)} poses")
        footnote = RANGE_DEFINITION
        if self.registered:
            assert self.before_registered is not None and self.after_registered is not None
            lines += [""] + table(self.before_registered, self.after_registered,
                                  "registered")
            for name in self.registration.get("unknown_sessions", []):
                lines.append(f"{_session_label(name)}: not of a session the calibration "
                             "knows; their raw numbers use its first instrument frame, only the "
                             "registered ones mean something")
            for name, r in self.registration.get("sessions", {}).items():
                lines.append(f"instrument frame{f' of session {name}' if name else ''} re-fitted: the "
                             f"instrument moved {r['moved_m'] * 1e3:.4f} mm and turned "
                             f"{np.degrees(r['turned_rad']):.5f} deg from the calibration's")
        return "\n".join([*lines, footnote])

    def __str__(self) -> str:
        return self.summary()

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        pb, rb = pose_error_norms(self.errors_before)
        pa, ra = pose_error_norms(self.errors_after)
        orient = any(self.components[3:])
        per_pose = []
        for k, pid in enumerate(self.ids):
            row = {"id": pid,
                   f"position_before_{length_unit}": float(from_si(pb[k], length_unit)),
                   f"position_after_{length_unit}": float(from_si(pa[k], length_unit))}
            if orient:
                row[f"orientation_before_{angle_unit}"] = float(from_si(rb[k], angle_unit))
                row[f"orientation_after_{angle_unit}"] = float(from_si(ra[k], angle_unit))
            per_pose.append(row)
        return {
            "n_poses": len(self.ids),
            "units": {"position": length_unit, "orientation": angle_unit},
            "before": self.before.to_dict(length_unit, angle_unit),
            "after": self.after.to_dict(length_unit, angle_unit),
            "per_pose": per_pose,
            "components": list(self.components),
            "residuals_si": {"before": self.errors_before.tolist(),
                             "after": self.errors_after.tolist()},
            "measurements": dict(self.measurements),
            "calibration": dict(self.calibration),
            "registered": None if not self.registered else {
                "before": self.before_registered.to_dict(length_unit, angle_unit),
                "after": self.after_registered.to_dict(length_unit, angle_unit),
                "residuals_si": {"before": self.errors_before_registered.tolist(),
                                 "after": self.errors_after_registered.tolist()},
                **dict(self.registration)},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<validation>") -> ValidationResult:
        from pincal.exceptions import InputError

        try:
            reg = d.get("registered")

            def arr(v: Any) -> Array:
                return np.array(v, dtype=float).reshape(-1, 6)

            return cls(
                ids=tuple(p["id"] for p in d["per_pose"]),
                components=tuple(bool(c) for c in d["components"]),
                errors_before=arr(d["residuals_si"]["before"]),
                errors_after=arr(d["residuals_si"]["after"]),
                measurements=dict(d.get("measurements", {})),
                calibration=dict(d.get("calibration", {})),
                errors_before_registered=None if reg is None else arr(reg["residuals_si"]["before"]),
                errors_after_registered=None if reg is None else arr(reg["residuals_si"]["after"]),
                registration={} if reg is None else {
                    k: v for k, v in reg.items() if k not in ("before", "after", "residuals_si")},
            )
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"not a complete validation record ({type(err).__name__}: {err})",
                             source=source) from None

    def write(self, path: str | os.PathLike[str]) -> Path:
        """Write the record (``validation.json``) atomically."""
        from pincal.io.records import write_record

        return write_record(path, SCHEMA, self.to_dict())

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> ValidationResult:
        from pincal.io.records import read_record

        return cls.from_dict(read_record(path, SCHEMA), source=str(path))


def validate_calibration(nominal: Any, calibrated: Any, frames: tuple[Array | None, Array | None],
                         measurements: Measurements, *, observe: Any,
                         calibration: Mapping[str, Any] | None = None,
                         by_session: Mapping[str, Array] | None = None,
                         register: str | None = None,
                         rot_weight: float | None = None,
                         sessions: Sequence[str] = ()) -> ValidationResult:
    """Prediction errors of ``nominal`` and ``calibrated`` on ``measurements``.

    ``observe(robot, readings, frames)`` is the mechanism's measurement model
    (:meth:`pincal.mechanisms.Mechanism.observe`); ``frames`` the calibration's
    ``(instrument_T_base, output_T_target)``, ``by_session`` its instrument frame per
    measurement session (rows of a session it knows are seen through that session's
    frame). ``register="instrument"`` also re-fits each session's instrument frame to
    these measurements, for each robot (geometry and target frame held), and reports
    the errors after that registration and how far the instrument moved.

    ``sessions``: the calibration's measurement sessions. When it had several (each its
    own instrument frame), rows of a session it does not know have no instrument frame:
    without ``register`` that is an error (their raw errors would be those of an
    arbitrary frame); a single-session calibration sees such rows through its one frame,
    with a warning when they are labelled as another session.
    """
    from pincal.error_models.frames import instrument_frame_per_row, to_base_frame
    from pincal.exceptions import InputError, UsageError, warn

    if register not in (None, "instrument"):
        raise UsageError(f"register={register!r}: valid: 'instrument' (or none)")
    known = set(by_session or {}) | {s for s in sessions if s}
    unknown = [s for s in measurements.session_names if s not in known and (known or s)]
    if unknown:
        listed = ", ".join(_session_label(s) for s in unknown[:5])
        if len(by_session or {}) > 1 and register is None:
            raise InputError(
                f"{listed} are not of a measurement session the calibration knows "
                f"({', '.join(sorted(by_session or {}))}); each of its sessions has its own "
                "instrument frame, so the frame these rows were measured through is unknown: "
                "add a 'session' column naming one (if the instrument stayed where it was), or "
                "validate with --register instrument (re-fits the instrument's frame to these "
                "rows)", source=measurements.source)
        if register is None and known:
            warn(f"{measurements.source}: {listed} are seen through the calibration's "
                 f"instrument frame (session {', '.join(sorted(known))}); if the instrument "
                 "was moved, validate with --register instrument")
    comps = np.asarray(measurements.components)
    I_rows = instrument_frame_per_row(by_session or {}, measurements.sessions, frames[0])
    errs = []
    for robot in (nominal, calibrated):
        e = to_base_frame(map_rows(pose_error, np.asarray(measurements.poses, dtype=float),
                                   observe(robot, measurements.readings, (I_rows, frames[1]))),
                          I_rows)
        e[:, ~comps] = 0.0  # position-only data: the measured point is the target's origin
        errs.append(e)
    out = ValidationResult(measurements.ids, measurements.components, errs[0], errs[1],
                           measurements={"source": measurements.source,
                                         "sha256": measurements.checksum},
                           calibration=dict(calibration or {}))
    if register is None:
        return out
    reg_errs, sessions = [], {}
    for which, robot in (("before", nominal), ("after", calibrated)):
        e, fitted = register_instrument(robot, measurements, frames, observe=observe,
                                        by_session=by_session or {}, rot_weight=rot_weight)
        e[:, ~comps] = 0.0
        reg_errs.append(e)
        for name, (I_reg, I_raw) in fitted.items():
            moved, turned = _instrument_move(I_raw, I_reg)
            entry = sessions.setdefault(name, {})
            entry[f"instrument_T_base_{which}"] = [float(v) for v in I_reg]
            if which == "after":
                entry.update(moved_m=moved, turned_rad=turned,
                             instrument_T_base_calibrated=None if I_raw is None
                             else [float(v) for v in I_raw])
    from dataclasses import replace

    return replace(out, errors_before_registered=reg_errs[0], errors_after_registered=reg_errs[1],
                   registration={"what": "instrument", "sessions": sessions,
                                 "unknown_sessions": unknown})


def _session_label(name: str) -> str:
    return f"the rows of session {name!r}" if name else "the rows without a session"


def _instrument_move(I_raw: Array | None, I_reg: Array) -> tuple[float, float]:
    """How far the instrument is from where the calibration had it: the distance between
    its origins and the angle between its axes (both seen from the robot's base)."""
    from pincal.rotations import pose_to_transform, so3_log

    R_raw, t_raw = pose_to_transform(np.zeros(6) if I_raw is None else I_raw)
    R_reg, t_reg = pose_to_transform(I_reg)
    origin_raw, origin_reg = -R_raw.T @ t_raw, -R_reg.T @ t_reg
    return (float(np.linalg.norm(origin_reg - origin_raw)),
            float(np.linalg.norm(so3_log(R_reg @ R_raw.T))))


class _FixedRobot(ErrorModel):
    """A robot whose geometry is held: no parameters (for registering frames alone)."""

    name = "fixed"

    def __init__(self, robot: Any, observe: Any) -> None:
        self.robot, self._observe = robot, observe

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return ()

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        return self._observe(self.robot, readings, (None, None))

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        return np.zeros((np.atleast_2d(readings).shape[0], 6, 0))

    def geometry(self, delta: Array) -> Any:
        return self.robot


def register_instrument(robot: Any, measurements: Measurements,
                        frames: tuple[Array | None, Array | None], *, observe: Any,
                        by_session: Mapping[str, Array] | None = None,
                        rot_weight: float | None = None) -> tuple[Array, dict[str, Any]]:
    """Re-fit each session's instrument frame to ``measurements`` with the robot's geometry
    and the target frame held (least squares, from a closed-form first estimate).

    Returns the pose errors (N, 6) [m, rad] after registration, in the base frame, and
    per session ``(registered instrument_T_base, the frame it replaced or None)``.
    """
    import warnings as _warnings

    from pincal.error_models.frames import WithMeasurementFrames, initial_frames
    from pincal.exceptions import InputError, warn
    from pincal.identify.calibrate import calibrate

    I_cal, T = frames
    by_session = dict(by_session or {})
    base = observe(robot, measurements.readings, (None, None))
    errors = np.zeros((len(measurements), 6))
    fitted: dict[str, Any] = {}
    L = 1.0 if rot_weight is None else float(rot_weight)
    if rot_weight is None and hasattr(robot, "characteristic_length"):
        L = robot.characteristic_length()
    for k, name in enumerate(measurements.session_names):
        rows = measurements.session_index == k
        part = measurements.subset(rows)
        I_raw = by_session.get(name, I_cal)
        try:
            I0, _ = initial_frames(part.poses, base[rows], instrument=True, target=False,
                                   position_only=part.position_only, output_T_target=T)
        except InputError as err:
            raise InputError(
                f"cannot register the instrument's frame to {_session_label(name) if name else 'the rows'}"
                f" ({len(part)} poses): {getattr(err, 'message', err)}; the "
                "registration needs at least three measured points off one line (or one full "
                "pose)", source=measurements.source) from None
        model = WithMeasurementFrames(_FixedRobot(robot, observe), instrument=True, target=False,
                                      instrument_T_base=I0, output_T_target=T)
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            fit = calibrate(model, part, method="ls", rot_weight=L)
        label = _session_label(name) if name else "the rows"
        if fit.rank < model.n_params:
            warn(f"registering the instrument's frame to {label} of {measurements.source}: "
                 f"these {len(part)} poses determine only {fit.rank} of its {model.n_params} "
                 "parameters (the rest stay at the first estimate); the registered numbers are "
                 "optimistic -- measure poses that turn about two axes and move along three")
        if not fit.converged:
            warn(f"registering the instrument's frame to {label} of {measurements.source}: "
                 "the fit did not converge; the registered numbers are those of its last "
                 "iterate")
        I_reg, _ = model.frames(fit.delta)
        errors[rows] = fit.residuals_after
        fitted[name] = (I_reg, I_raw)
    return errors, fitted


def validate_robot(calibrated: Any, nominal: Any, measurements: Measurements, *,
                   register: str | None = None) -> ValidationResult:
    """:func:`validate_calibration` for two robots without a calibration record: both
    observed through the calibrated robot's own measurement frames (if it has any)."""
    from pincal.mechanisms import mechanism_of

    frames = (getattr(calibrated, "instrument_T_base", None),
              getattr(calibrated, "output_T_target", None))
    mech = mechanism_of(calibrated)
    return validate_calibration(nominal, calibrated, frames, measurements,
                                observe=mech.observe, register=register,
                                rot_weight=mech.rot_weight(calibrated))
