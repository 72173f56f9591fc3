"""Gross-error (outlier) detection on per-pose residuals.

Residuals come from a fit on the poses believed clean (pincal refits least
squares without the flagged poses and re-scores every pose against that fit,
two or three rounds, so that one gross error cannot hide itself by pulling
the fit). Each residual component (x, y, z, rotations; or each leg) is
divided by its own robust noise scale -- ``1.4826 * median |r|`` over the
poses, the median absolute deviation that equals the standard deviation for
Gaussian noise, never below ``floor`` (1 nm: below that, "noise" is rounding)
-- and a pose is flagged when its largest scaled residual exceeds
``threshold``. Flagged
poses are reported by their row labels; whether they are excluded is the
caller's (the user's) decision, never silent.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["OutlierReport", "detect_outliers", "outlier_message", "DEFAULT_THRESHOLD"]

Array = NDArray[np.float64]
#: Scaled residual above which a pose is an outlier (Gaussian noise exceeds 6 sigma
#: about once in 500 million residuals).
DEFAULT_THRESHOLD = 6.0


@dataclass
class OutlierReport:
    rows: NDArray[np.int64]  # 0-based indices of the outlying poses
    ids: list[str]
    scores: Array  # per pose: largest |residual| / scale
    scale: float  # robust noise scale of the weighted residuals [m]
    threshold: float
    excluded: bool = False
    fit_with_outliers: dict = field(default_factory=dict)

    @property
    def count(self) -> int:
        return int(len(self.rows))

    def message(self) -> str:
        return outlier_message(self.ids, [self.scores[r] for r in self.rows], self.scale,
                               self.threshold)

    def to_dict(self) -> dict:
        return {"count": self.count, "rows": [int(r) + 1 for r in self.rows], "ids": self.ids,
                "scores_sigma": [float(self.scores[r]) for r in self.rows],
                "noise_scale_mm": self.scale * 1e3, "threshold_sigma": self.threshold,
                "excluded": self.excluded, "fit_with_outliers": self.fit_with_outliers}


def outlier_message(ids: list[str] | tuple[str, ...], scores: list[float], scale: float,
                    threshold: float) -> str:
    """The one line that names the outlying poses ``ids`` with their ``scores`` [sigma]:
    :meth:`OutlierReport.message`, or the same from a record's ``outliers`` (its
    :meth:`~OutlierReport.to_dict`: ``ids``, ``scores_sigma``, ``noise_scale_mm`` / 1000,
    ``threshold_sigma``)."""
    if not len(ids):
        return "no outliers detected"
    parts = [f"{i} ({s:.1f} sigma)" for i, s in zip(ids, scores)]
    return (f"{len(ids)} outlying pose(s): {', '.join(parts[:12])}"
            f"{' ...' if len(ids) > 12 else ''} (robust noise scale {scale * 1e3:.4g} mm, "
            f"threshold {threshold:g} sigma)")


def detect_outliers(weighted_residuals: Array, ids: list[str] | tuple[str, ...],
                    threshold: float = DEFAULT_THRESHOLD, floor: float = 1e-9,
                    clean: NDArray[np.bool_] | None = None) -> OutlierReport:
    """Flag poses whose largest weighted residual (N, k) exceeds ``threshold`` robust sigmas.

    ``clean`` marks the poses whose residuals set the noise scales (default: all).
    """
    r = np.abs(np.atleast_2d(np.asarray(weighted_residuals, dtype=float)))
    ref = r if clean is None else r[np.asarray(clean, dtype=bool)]
    scales = np.empty(r.shape[1])
    for c in range(r.shape[1]):
        col = ref[:, c]
        nz = col[col > 1e-6 * floor]
        scales[c] = max(1.4826 * float(np.median(nz)) if nz.size else 0.0, floor)
    scores = np.max(r / scales, axis=1)
    rows = np.nonzero(scores > threshold)[0]
    return OutlierReport(rows, [ids[k] for k in rows], scores, float(np.median(scales)), threshold)
