"""The certificates as results: per-group bounds, the guaranteed and statistical
certificates with what they assume, and the pair."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from pincal.certificate.polytope import Consistency

Array = NDArray[np.float64]

COMPONENT_LABELS = ("x", "y", "z", "rx", "ry", "rz")
POSE_LABELS = ("x", "y", "z", "roll", "pitch", "yaw")

GROUPS = {"position": (0, 1, 2), "orientation": (3, 4, 5)}

@dataclass
class GroupBound:
    """The certified bound of one group (position [m] or orientation [rad])."""

    group: str
    bound: float  # certified: search maximum + linearisation remainder
    linear_max: float  # maximum of the linear worst case found by the search
    remainder: float  # added for the linearisation
    worst_pose: Array
    worst_component: str
    per_axis: dict[str, float]
    norm_bound: float  # bound of the error vector's length anywhere: sqrt(3) x bound
    sample_max: float  # maximum over the sampled poses (before local refinement)
    refinement_gain: float  # relative increase due to local refinement

    @property
    def unbounded(self) -> bool:
        return not np.isfinite(self.bound)

    @classmethod
    def infinite(cls, group: str) -> GroupBound:
        """A group the measurements leave unbounded."""
        inf = float("inf")
        return cls(group, inf, inf, 0.0, np.full(6, np.nan), "", {}, inf, inf, 0.0)

    def to_dict(self, unit: str) -> dict[str, Any]:
        from pincal.units import from_si

        def conv(v: float) -> float | None:
            return None if not np.isfinite(v) else float(from_si(v, unit))

        return {
            "bound": conv(self.bound),
            "unbounded": self.unbounded,
            "unit": unit,
            "linear_worst_case": conv(self.linear_max),
            "linearisation_remainder": conv(self.remainder),
            "norm_bound": conv(self.norm_bound),
            "worst_component": self.worst_component,
            "worst_pose_si": None if self.unbounded else [float(v) for v in self.worst_pose],
            "per_axis_at_worst_pose": {k: conv(v) for k, v in self.per_axis.items()},
            "sample_maximum": conv(self.sample_max),
            "refinement_gain_relative": float(self.refinement_gain),
        }


@dataclass
class GuaranteedCertificate:
    """Result of the set-membership certificate."""

    status: str  # "certified", "partial" (one group unbounded), "inconsistent", "unbounded",
    #               "nonlinear" (the linearisation remainder cannot be bounded)
    instrument_bound: float  # ε [m]
    instrument: dict[str, Any]
    groups: dict[str, GroupBound] = field(default_factory=dict)
    consistency: Consistency | None = None
    conflicts: list[dict[str, Any]] = field(default_factory=list)
    min_consistent_bound: float | None = None  # [m] (y* ε)
    unbounded: list[dict[str, Any]] = field(default_factory=list)
    row_remainder_max: float = 0.0  # largest widening of a row's bound [m, weighted]
    remainder_iterations: int = 0
    rank: int = 0
    n_parameters: int = 0
    search: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def bound(self, group: str) -> float:
        """The certified bound of ``group`` (``position`` [m] or ``orientation`` [rad]);
        ``inf`` when there is none."""
        return self.groups[group].bound if group in self.groups else float("inf")

    def pointwise(self, poses: Array) -> Array:
        """Proven bounds (N, 6) of each pose-error component at ``poses`` [m, rad]: the LP
        worst case plus the workspace remainder allowance (12 LPs per pose)."""
        if self.status not in ("certified", "partial"):
            return np.full((np.atleast_2d(poses).shape[0], 6), np.inf)
        vals, _, _ = self._evaluator.exact(np.atleast_2d(poses), chunk=16)
        allow = np.array([self.groups["position"].remainder] * 3
                         + [self.groups["orientation"].remainder] * 3)
        return vals + allow

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        return {
            "status": self.status,
            "message": self.message,
            "instrument_bound": float(from_si(self.instrument_bound, length_unit)),
            "instrument_bound_unit": length_unit,
            "instrument": self.instrument,
            "position": self.groups["position"].to_dict(length_unit) if "position" in self.groups else None,
            "orientation": self.groups["orientation"].to_dict(angle_unit) if "orientation" in self.groups else None,
            "smallest_consistent_instrument_bound": None if self.min_consistent_bound is None
            else float(from_si(self.min_consistent_bound, length_unit)),
            "conflicting_measurements": self.conflicts,
            "unbounded_directions": self.unbounded,
            "row_bound_widening_max_m": self.row_remainder_max,
            "remainder_iterations": self.remainder_iterations,
            "rank": self.rank,
            "n_parameters": self.n_parameters,
            "search": self.search,
            "maps": maps_to_dict(self.maps, length_unit, angle_unit),
            "assumptions": GUARANTEED_ASSUMPTIONS,
        }


@dataclass
class StatisticalCertificate:
    """Result of the simultaneous Gaussian (Scheffé) certificate."""

    status: str  # "certified", "partial" (one group unbounded), "unbounded"
    confidence: float
    sigma: float  # [m] (for the instrument's length coordinates)
    sigma_estimated: bool
    k: float
    rank: int
    dof: int
    groups: dict[str, GroupBound] = field(default_factory=dict)
    unbounded: list[dict[str, Any]] = field(default_factory=list)
    search: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def bound(self, group: str) -> float:
        """The certified bound of ``group`` (``position`` [m] or ``orientation`` [rad])."""
        return self.groups[group].bound if group in self.groups else float("inf")

    def pointwise(self, poses: Array, k: float | None = None) -> Array:
        """The band (N, 6) at ``poses`` [m, rad], remainder allowance included; ``k``
        replaces the Scheffé factor (e.g. 1.96 for a pointwise band, for comparison)."""
        if self.status not in ("certified", "partial"):
            return np.full((np.atleast_2d(poses).shape[0], 6), np.inf)
        band = self._band
        k0 = band.k
        try:
            if k is not None:
                band.k = k
            vals = band(self._directions(np.atleast_2d(poses)))
        finally:
            band.k = k0
        allow = np.array([self.groups["position"].remainder] * 3
                         + [self.groups["orientation"].remainder] * 3)
        return vals + allow

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        return {
            "status": self.status,
            "message": self.message,
            "confidence": self.confidence,
            "sigma": float(from_si(self.sigma, length_unit)),
            "sigma_unit": length_unit,
            "sigma_estimated_from_residuals": self.sigma_estimated,
            "scheffe_factor_k": self.k,
            "rank": self.rank,
            "degrees_of_freedom": self.dof,
            "position": self.groups["position"].to_dict(length_unit) if "position" in self.groups else None,
            "orientation": self.groups["orientation"].to_dict(angle_unit) if "orientation" in self.groups else None,
            "unbounded_directions": self.unbounded,
            "search": self.search,
            "maps": maps_to_dict(self.maps, length_unit, angle_unit),
            "assumptions": STATISTICAL_ASSUMPTIONS,
        }


GUARANTEED_ASSUMPTIONS = [
    "every measured coordinate's error is within the stated instrument bound (pose instrument: "
    "each position component within EPS, each base-frame rotation-vector component within the "
    "angle bound; points instrument: each point coordinate within EPS, propagated to the pose "
    "through the linearised rigid fit)",
    "the error model (per leg l0, a, b) describes the real robot exactly: no other error source",
    "the true parameters lie in the region where the second-order Taylor bound holds (the "
    "calibration converged; the remainder is bounded with finite-difference Hessians and added)",
    "the workspace maximum is found by search (corners, faces, random samples, local ascent); "
    "the bound is proven at every evaluated pose, not between them",
]
STATISTICAL_ASSUMPTIONS = [
    "instrument errors are Gaussian, independent between measurements, with the stated "
    "covariance structure (sigma given, or estimated from the residuals)",
    "the error model describes the real robot exactly",
    "the simultaneous (Scheffe) band holds at every pose of the workspace at once with the stated "
    "confidence; its maximum over the workspace is found by search",
]


@dataclass
class Certificate:
    """Both certificates of one calibration."""

    guaranteed: GuaranteedCertificate | None
    statistical: StatisticalCertificate | None
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        return {
            "schema": "pincal.certificate/1",
            "guaranteed": None if self.guaranteed is None
            else self.guaranteed.to_dict(length_unit, angle_unit),
            "statistical": None if self.statistical is None
            else self.statistical.to_dict(length_unit, angle_unit),
            "timings_s": self.timings,
            "units": {"length": length_unit, "angle": angle_unit},
        }

def group_of(i: int) -> str:
    return "position" if i < 3 else "orientation"


def maps_to_dict(maps: dict[str, Any], length_unit: str, angle_unit: str) -> dict[str, Any]:
    from pincal.units import from_si

    def conv(a: Any, unit: str) -> Any:
        arr = np.asarray(a, dtype=float)
        v = from_si(arr, unit)
        return [[None if not np.isfinite(x) else float(x) for x in row] for row in np.atleast_2d(v)]

    out = {}
    for name, m in maps.items():
        units = [length_unit if ax in ("x", "y", "z") else angle_unit for ax in m["axes"]]
        out[name] = {
            "axes": m["axes"],
            "axis_units": units,
            "axis_values": [[float(from_si(v, u)) for v in vals]
                            for vals, u in zip(m["axis_values_si"], units, strict=True)],
            "through_pose_si": m["through_pose_si"],
            "through_pose_display": [float(from_si(m["through_pose_si"][POSE_LABELS.index(ax)], u))
                                     for ax, u in zip(m["axes"], units, strict=True)],
            "position_bound": conv(m["position_bound_m"], length_unit),
            "position_unit": length_unit,
            "orientation_bound": conv(m["orientation_bound_rad"], angle_unit),
            "orientation_unit": angle_unit,
            "rows_are": "second axis, columns the first",
        }
    return out
