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
    attained: float = float("nan")  # largest bound proven at a single (commandable) pose
    proven: bool = False  # bound proven over the whole workspace box (branch and bound)
    proof_complete: bool = False  # ... and within the requested gap of the attained one

    @property
    def unbounded(self) -> bool:
        return not np.isfinite(self.bound)

    @property
    def gap(self) -> float:
        """``bound / attained``: how far the workspace bound can be above the true maximum
        of the pointwise bound (1 would be exact)."""
        a = self.attained
        return float(self.bound / a) if np.isfinite(a) and a > 0 else float("nan")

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
            "attained": conv(self.attained) if np.isfinite(self.attained) else None,
            "proven_over_workspace": bool(self.proven),
            "proof_within_tolerance": bool(self.proof_complete),
            # A gap is the proof's: without one, bound and attained are the same search value.
            "gap_bound_over_attained": None if not (self.proven and np.isfinite(self.gap))
            else float(self.gap),
        }

    @classmethod
    def from_dict(cls, group: str, d: dict[str, Any]) -> GroupBound:
        """The bound of :meth:`to_dict`'s mapping (values back in SI)."""
        unit = d["unit"]

        def si(v: float | None) -> float:
            return float("inf") if v is None else float(_to_si(v, unit))

        if d.get("unbounded"):
            return cls.infinite(group)
        att = d.get("attained")
        return cls(group, si(d["bound"]), si(d["linear_worst_case"]),
                   si(d["linearisation_remainder"]), np.array(d["worst_pose_si"], dtype=float),
                   d["worst_component"],
                   {k: si(v) for k, v in d.get("per_axis_at_worst_pose", {}).items()},
                   si(d["norm_bound"]), si(d["sample_maximum"]),
                   float(d["refinement_gain_relative"]),
                   attained=float("nan") if att is None else si(att),
                   proven=bool(d.get("proven_over_workspace", False)),
                   proof_complete=bool(d.get("proof_within_tolerance", False)))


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
    warnings: list[str] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)  # what would make a refusal certifiable
    #: (rank, n_parameters, gauge equations): calibrate's identifiable count.
    identifiable: tuple[int, int, int] | None = None
    #: What the certificate assumes (None: the hexapod's, :data:`GUARANTEED_ASSUMPTIONS`).
    assumptions: list[str] | None = None

    def bound(self, group: str) -> float:
        """The certified bound of ``group`` (``position`` [m] or ``orientation`` [rad]);
        ``inf`` when there is none."""
        return self.groups[group].bound if group in self.groups else float("inf")

    def pointwise(self, poses: Array) -> Array:
        """Proven bounds (N, 6) of each pose-error component at ``poses`` [m, rad]: the LP
        worst case plus the linearisation remainder there (rigorous when the mechanism
        provides it, else the workspace allowance); 12 LPs per pose."""
        if self.status not in ("certified", "partial"):
            return np.full((np.atleast_2d(poses).shape[0], 6), np.inf)
        _live(self, "_evaluator")
        Q = np.atleast_2d(poses)
        vals, _, _ = self._evaluator.exact(Q, chunk=16)
        rem = getattr(self, "_pointwise_remainder", None)
        if rem is not None:
            return vals + rem(Q)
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
            "identifiable": None if self.identifiable is None else {
                "rank": self.identifiable[0], "n_parameters": self.identifiable[1],
                "gauge_equations": self.identifiable[2],
                "definition": IDENTIFIABLE_DEFINITION},
            "warnings": list(self.warnings),
            "advice": list(self.advice),
            "search": self.search,
            "maps": maps_to_dict(self.maps, length_unit, angle_unit),
            "assumptions": list(self.assumptions or GUARANTEED_ASSUMPTIONS),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GuaranteedCertificate:
        """The certificate of :meth:`to_dict`'s mapping (:meth:`pointwise` needs the live one)."""
        unit = d["instrument_bound_unit"]
        mcb = d.get("smallest_consistent_instrument_bound")
        return cls(
            status=d["status"], instrument_bound=float(_to_si(d["instrument_bound"], unit)),
            instrument=dict(d.get("instrument", {})),
            groups={g: GroupBound.from_dict(g, d[g]) for g in GROUPS if d.get(g) is not None},
            conflicts=list(d.get("conflicting_measurements", [])),
            min_consistent_bound=None if mcb is None else float(_to_si(mcb, unit)),
            unbounded=list(d.get("unbounded_directions", [])),
            row_remainder_max=float(d.get("row_bound_widening_max_m", 0.0)),
            remainder_iterations=int(d.get("remainder_iterations", 0)),
            rank=int(d.get("rank", 0)), n_parameters=int(d.get("n_parameters", 0)),
            search=dict(d.get("search", {})), maps=maps_from_dict(d.get("maps", {})),
            message=d.get("message", ""), warnings=list(d.get("warnings", [])),
            advice=list(d.get("advice", [])),
            assumptions=list(d["assumptions"]) if d.get("assumptions") else None,
            identifiable=None if not d.get("identifiable") else (
                int(d["identifiable"]["rank"]), int(d["identifiable"]["n_parameters"]),
                int(d["identifiable"]["gauge_equations"])))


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
        _live(self, "_band")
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

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> StatisticalCertificate:
        """The certificate of :meth:`to_dict`'s mapping (:meth:`pointwise` needs the live one)."""
        return cls(
            status=d["status"], confidence=float(d["confidence"]),
            sigma=float(_to_si(d["sigma"], d["sigma_unit"])),
            sigma_estimated=bool(d["sigma_estimated_from_residuals"]),
            k=float(d["scheffe_factor_k"]), rank=int(d["rank"]), dof=int(d["degrees_of_freedom"]),
            groups={g: GroupBound.from_dict(g, d[g]) for g in GROUPS if d.get(g) is not None},
            unbounded=list(d.get("unbounded_directions", [])), search=dict(d.get("search", {})),
            maps=maps_from_dict(d.get("maps", {})), message=d.get("message", ""))


IDENTIFIABLE_DEFINITION = (
    "rank of the column-scaled weighted identification Jacobian over all the model's parameters "
    "(frames and gains included), singular values above 1e-7 times the largest -- the count "
    "calibrate states; the gauge equations (base / platform frame fixed by the best fit of "
    "the joints to the nominal ones when the instrument / target frame was identified) remove "
    "the directions it misses")

GUARANTEED_ASSUMPTIONS = [
    "every measured coordinate's error is within the stated instrument bound (pose instrument: "
    "each position component within EPS, each base-frame rotation-vector component within the "
    "angle bound; points instrument: each point coordinate within EPS, propagated to the pose "
    "through the linearised rigid fit)",
    "the error model (per leg l0, a, b, and the actuator gains if they were identified) "
    "describes the real robot exactly: no other error source",
    "the true parameters are those consistent with the measurements near the calibrated ones "
    "(inside the polytope widened by the remainder allowance; a consistent parameter set "
    "far from it would be another solution branch); the linearisation remainder is bounded "
    "rigorously (leg-length analysis) over that set",
    "points instrument: the rigid fit's own second-order terms (about eps^2 / target radius) "
    "are neglected",
    "with identified instrument / target frames, the pose error is that in the base / platform "
    "frame fixed by the best fit of the joints to the nominal ones (as calibrate fixes it)",
    "the bound over the workspace is proven by branch and bound over the whole box when "
    "search.guarantee says so; otherwise it is the maximum found by search, proven only at "
    "the evaluated poses",
]
STATISTICAL_ASSUMPTIONS = [
    "instrument errors are Gaussian, independent between measurements, with the stated "
    "covariance structure (sigma given, or estimated from the residuals)",
    "the error model describes the real robot exactly",
    "the simultaneous (Scheffe) band holds at every pose of the workspace at once with the stated "
    "confidence; its maximum over the workspace is found by search",
]


SCHEMA = "pincal.certificate/1"


@dataclass
class Certificate:
    """Both certificates of one calibration.

    ``inputs`` says what was certified (the calibration, its measurements) and
    ``options`` how (instrument, bounds, search size); both are set by the front
    door (:func:`pincal.certify`) and kept in the record (``certificate.json``).
    """

    guaranteed: GuaranteedCertificate | None
    statistical: StatisticalCertificate | None
    timings: dict[str, float] = field(default_factory=dict)
    inputs: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)
    #: The PNG maps written beside the record (file names).
    maps_png: list[str] = field(default_factory=list)
    #: With measurement frames identified, the frames the pose error is bounded in:
    #: ``"instrument"`` (the robot as the instrument sees it, at the calibrated
    #: ``instrument_T_base`` / ``output_T_target``) or ``"base"`` (calibrate's frames,
    #: the joints' best fits to the nominal ones); None when no frame was identified.
    error_frame: str | None = None
    #: The same in words, from the mechanism (which frames are held, which session's).
    frame_note: str | None = None

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "guaranteed": None if self.guaranteed is None
            else self.guaranteed.to_dict(length_unit, angle_unit),
            "statistical": None if self.statistical is None
            else self.statistical.to_dict(length_unit, angle_unit),
            "timings_s": self.timings,
            "units": {"length": length_unit, "angle": angle_unit},
            "inputs": self.inputs,
            "options": self.options,
            "maps_png": list(self.maps_png),
            "error_frame": self.error_frame,
            "error_frame_note": self.frame_note,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Certificate:
        """The certificates of :meth:`to_dict`'s mapping."""
        g, s = d.get("guaranteed"), d.get("statistical")
        return cls(None if g is None else GuaranteedCertificate.from_dict(g),
                   None if s is None else StatisticalCertificate.from_dict(s),
                   dict(d.get("timings_s", {})), dict(d.get("inputs", {})),
                   dict(d.get("options", {})), list(d.get("maps_png", [])),
                   d.get("error_frame"), d.get("error_frame_note"))

    def __str__(self) -> str:
        lines = []
        for kind, c in (("guaranteed", self.guaranteed), ("statistical", self.statistical)):
            if c is None:
                continue
            parts = []
            for group, scale, unit in (("position", 1e3, "mm"), ("orientation", 57.29577951308232, "deg")):
                b = c.bound(group)
                parts.append(f"{group} <= {b * scale:.6g} {unit}" if np.isfinite(b)
                             else f"{group} UNBOUNDED")
            how = ""
            if kind == "guaranteed" and c.status in ("certified", "partial"):
                bounded = [g for g in c.groups.values() if not g.unbounded]
                how = ("; proven over the whole workspace box" if bounded
                       and all(g.proven for g in bounded) else
                       "; proven at the searched poses only, not between them")
            lines.append(f"{kind}: {c.status}; " + ", ".join(parts) + how
                         + (f" ({c.message})" if c.message else ""))
        if lines and self.frame_note:
            lines.append(f"frame ({self.error_frame}): {self.frame_note}")
        return "\n".join(lines) or "no certificate"

    @property
    def summary(self) -> dict[str, Any]:
        """The record without its maps (what a report shows)."""
        out = self.to_dict()
        for kind in ("guaranteed", "statistical"):
            if out.get(kind):
                out[kind] = {k: v for k, v in out[kind].items() if k != "maps"}
        return out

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
        si_units = m.get("axis_units_si") or ["m" if ax in ("x", "y", "z") else "rad"
                                              for ax in m["axes"]]
        index = m.get("axis_index") or [POSE_LABELS.index(ax) for ax in m["axes"]]
        units = [length_unit if u == "m" else angle_unit for u in si_units]
        out[name] = {
            "axes": m["axes"],
            "axis_index": [int(i) for i in index],
            "axis_units_si": list(si_units),
            "axis_units": units,
            "axis_values": [[float(from_si(v, u)) for v in vals]
                            for vals, u in zip(m["axis_values_si"], units, strict=True)],
            "through_pose_si": m["through_pose_si"],
            "through_pose_display": [float(from_si(m["through_pose_si"][i], u))
                                     for i, u in zip(index, units, strict=True)],
            "position_bound": conv(m["position_bound_m"], length_unit),
            "position_unit": length_unit,
            "orientation_bound": conv(m["orientation_bound_rad"], angle_unit),
            "orientation_unit": angle_unit,
            "rows_are": "second axis, columns the first",
        }
    return out


def maps_from_dict(maps: dict[str, Any]) -> dict[str, Any]:
    """The SI maps of :func:`maps_to_dict`'s mapping."""
    out = {}
    for name, m in maps.items():
        def si(rows: Any, unit: str) -> list[list[float]]:
            return [[float("nan") if x is None else float(_to_si(x, unit)) for x in row]
                    for row in rows]

        out[name] = {
            "axes": m["axes"],
            **{k: m[k] for k in ("axis_index", "axis_units_si") if k in m},
            "axis_values_si": [[float(_to_si(v, u)) for v in vals]
                               for vals, u in zip(m["axis_values"], m["axis_units"], strict=True)],
            "through_pose_si": m["through_pose_si"],
            "position_bound_m": si(m["position_bound"], m["position_unit"]),
            "orientation_bound_rad": si(m["orientation_bound"], m["orientation_unit"]),
        }
    return out


def _to_si(value: Any, unit: str) -> Any:
    from pincal.units import to_si

    return to_si(value, unit)


def _live(cert: Any, attribute: str) -> None:
    """Refuse pointwise bounds on a certificate read from a file (they need its LP state)."""
    if not hasattr(cert, attribute):
        from pincal.exceptions import UsageError

        raise UsageError("pointwise bounds need the certificate as computed (its polytope), not "
                         "one read from certificate.json: recompute it with pincal.certify")
