"""Validation: how well a calibrated geometry predicts poses it was not fitted to.

For each measured pose (readings + measured pose), the error of a model is
``pose_error(measured, FK_model(readings))``: where the robot really was
minus where the model says the readings put it. Computed for the nominal
geometry ("before") and the calibrated one ("after"); to first order it is
also the error the model makes when it commands a pose. Indicators follow
the paper's Table 7 (:mod:`pincal.metrics`).

When the calibrated geometry carries measurement frames (an instrument frame,
a target offset), the predicted *measurement* is ``instrument_T_base . FK .
platform_T_target`` for both models: the frames describe the measuring
set-up, not the robot, so "before" isolates what calibrating the robot's
geometry changed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics
from pincal.metrics import Indicators, indicators, pose_error_norms
from pincal.rotations import pose_error

__all__ = ["ValidationResult", "validate"]

Array = NDArray[np.float64]


@dataclass
class ValidationResult:
    ids: tuple[str, ...]
    components: tuple[bool, ...]
    errors_before: Array  # (N, 6) [m, rad]
    errors_after: Array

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
            "residuals_si": {"before": self.errors_before.tolist(), "after": self.errors_after.tolist()},
        }


def validate(calibrated: HexapodGeometry, nominal: HexapodGeometry,
             measurements: Measurements) -> ValidationResult:
    """Prediction errors of ``nominal`` and ``calibrated`` on ``measurements``."""
    from pincal.error_models.frames import observed_poses

    comps = np.asarray(measurements.components)
    I, T = calibrated.instrument_T_base, calibrated.platform_T_target
    errs = []
    for g in (nominal, calibrated):
        fk = observed_poses(forward_kinematics(g, measurements.readings, initial_poses=None).poses,
                            I, T)
        e = pose_error(measurements.poses, fk)
        if not np.all(comps):
            # Position-only data: the measured point is the platform origin.
            e[:, ~comps] = 0.0
        errs.append(e)
    return ValidationResult(measurements.ids, measurements.components, errs[0], errs[1])
