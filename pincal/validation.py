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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal._chunks import map_rows
from pincal.measurements import Measurements
from pincal.metrics import Indicators, indicators, pose_error_norms
from pincal.rotations import pose_error

__all__ = ["ValidationResult", "validate_calibration", "validate_robot", "SCHEMA"]

Array = NDArray[np.float64]
SCHEMA = "pincal.validation/1"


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

    @property
    def before(self) -> Indicators:
        return indicators(self.errors_before, self.components)

    @property
    def after(self) -> Indicators:
        return indicators(self.errors_after, self.components)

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
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<validation>") -> ValidationResult:
        from pincal.exceptions import InputError

        try:
            return cls(
                ids=tuple(p["id"] for p in d["per_pose"]),
                components=tuple(bool(c) for c in d["components"]),
                errors_before=np.array(d["residuals_si"]["before"], dtype=float).reshape(-1, 6),
                errors_after=np.array(d["residuals_si"]["after"], dtype=float).reshape(-1, 6),
                measurements=dict(d.get("measurements", {})),
                calibration=dict(d.get("calibration", {})),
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
                         calibration: Mapping[str, Any] | None = None) -> ValidationResult:
    """Prediction errors of ``nominal`` and ``calibrated`` on ``measurements``.

    ``observe(robot, readings, frames)`` is the mechanism's measurement model
    (:meth:`pincal.mechanisms.Mechanism.observe`).
    """
    comps = np.asarray(measurements.components)
    errs = []
    for robot in (nominal, calibrated):
        predicted = observe(robot, measurements.readings, frames)
        e = map_rows(pose_error, np.asarray(measurements.poses, dtype=float), predicted)
        if not np.all(comps):
            # Position-only data: the measured point is the target's origin.
            e[:, ~comps] = 0.0
        errs.append(e)
    return ValidationResult(measurements.ids, measurements.components, errs[0], errs[1],
                            measurements={"source": measurements.source,
                                          "sha256": measurements.checksum},
                            calibration=dict(calibration or {}))


def validate_robot(calibrated: Any, nominal: Any, measurements: Measurements) -> ValidationResult:
    """:func:`validate_calibration` for two robots without a calibration record: both
    observed through the calibrated robot's own measurement frames (if it has any)."""
    from pincal.mechanisms import mechanism_of

    frames = (getattr(calibrated, "instrument_T_base", None),
              getattr(calibrated, "output_T_target", None))
    return validate_calibration(nominal, calibrated, frames, measurements,
                                observe=mechanism_of(calibrated).observe)
