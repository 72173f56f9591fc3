"""Pose-error indicators: the paper's Table 7 and per-axis statistics.

For each pose the *absolute* position error is the length of the position
error vector ``|δt|`` and the absolute orientation error the angle of the
rotation error ``|δω|``. Over a set of poses, the four indicators of the
paper's Table 7 are:

* **maximum**: the largest absolute error;
* **range**: ``max - min`` of the *signed* error components (x, y, z pooled;
  likewise the three rotation components). The paper does not define it; its
  Table 7 reports a range about twice the maximum (14.27 mm vs 6.96 mm), which
  only a range over signed components can give, since absolute errors of
  6.1 ± 0.6 mm span about 2 mm;
* **average** and **RMS** of the absolute errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["FitIndicators", "Indicators", "indicators", "pose_error_norms"]

Array = NDArray[np.float64]


def pose_error_norms(errors: Array) -> tuple[Array, Array]:
    """``(|δt|, |δω|)`` per pose for pose errors (N, 6) [m, rad]."""
    e = np.atleast_2d(np.asarray(errors, dtype=float))
    return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)


@dataclass(frozen=True)
class Indicators:
    """Table 7 indicators of position [m] and orientation [rad] errors."""

    n: int
    position_max: float
    position_range: float
    position_mean: float
    position_rms: float
    orientation_max: float
    orientation_range: float
    orientation_mean: float
    orientation_rms: float
    axis_max: tuple[float, ...]  # max |component| per axis x, y, z, rx, ry, rz
    axis_rms: tuple[float, ...]

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict:
        from pincal.units import from_si

        L = lambda v: float(from_si(v, length_unit))  # noqa: E731
        A = lambda v: float(from_si(v, angle_unit))  # noqa: E731
        return {
            "n_poses": self.n,
            "units": {"position": length_unit, "orientation": angle_unit},
            "position": {"maximum": L(self.position_max), "range": L(self.position_range),
                         "average": L(self.position_mean), "rms": L(self.position_rms)},
            "orientation": {"maximum": A(self.orientation_max), "range": A(self.orientation_range),
                            "average": A(self.orientation_mean), "rms": A(self.orientation_rms)},
            "axis_max": {k: (L(v) if i < 3 else A(v)) for i, (k, v) in
                         enumerate(zip(("x", "y", "z", "rx", "ry", "rz"), self.axis_max))},
            "axis_rms": {k: (L(v) if i < 3 else A(v)) for i, (k, v) in
                         enumerate(zip(("x", "y", "z", "rx", "ry", "rz"), self.axis_rms))},
        }


def indicators(errors: Array, components: tuple[bool, ...] = (True,) * 6) -> Indicators:
    """Indicators of pose errors (N, 6) [m, rad]; unmeasured components count as zero."""
    e = np.atleast_2d(np.asarray(errors, dtype=float)).copy()
    e[:, ~np.asarray(components, dtype=bool)] = 0.0
    pos, rot = pose_error_norms(e)
    n = e.shape[0]

    def rng(v: Array) -> float:
        return float(v.max() - v.min()) if v.size else 0.0

    return Indicators(
        n=n,
        position_max=float(pos.max()) if n else 0.0,
        position_range=rng(e[:, :3].ravel()),
        position_mean=float(pos.mean()) if n else 0.0,
        position_rms=float(np.sqrt(np.mean(pos**2))) if n else 0.0,
        orientation_max=float(rot.max()) if n else 0.0,
        orientation_range=rng(e[:, 3:].ravel()),
        orientation_mean=float(rot.mean()) if n else 0.0,
        orientation_rms=float(np.sqrt(np.mean(rot**2))) if n else 0.0,
        axis_max=tuple(float(v) for v in np.max(np.abs(e), axis=0)) if n else (0.0,) * 6,
        axis_rms=tuple(float(v) for v in np.sqrt(np.mean(e**2, axis=0))) if n else (0.0,) * 6,
    )


class FitIndicators:
    """Indicators of a fit's residuals, for results that hold ``residuals_before``,
    ``residuals_after`` and ``linear_fit_residuals`` ((N, 6) [m, rad], the last may be
    ``None``) with the measured ``components``."""

    residuals_before: Array
    residuals_after: Array
    linear_fit_residuals: Array | None
    components: tuple[bool, ...]

    @property
    def before(self) -> Indicators:
        """Indicators of the nominal model on the fit's measurements [m, rad]."""
        return indicators(self.residuals_before, self.components)

    @property
    def after(self) -> Indicators:
        """Indicators of the calibrated model on the fit's measurements [m, rad]."""
        return indicators(self.residuals_after, self.components)

    @property
    def linear_fit(self) -> Indicators | None:
        """Residuals of the last linearised model (``r - J step``): what a purely linear
        error model such as the paper's predicts after calibration."""
        if self.linear_fit_residuals is None:
            return None
        return indicators(self.linear_fit_residuals, self.components)
