"""The loop closures of a URDF tree: the content of the closure sidecar (no file access).

URDF describes trees only, so the loops are kept in a *sidecar* YAML next to
the URDF (``<robot>.closures.yaml``, schema ``pincal.closures/1``), in the
spirit of the Extended-URDF convention::

    schema: pincal.closures/1
    robot: seed-hexapod
    urdf: seed-hexapod.urdf
    output_joint: platform_joint          # floating joint: the output pose
    actuated_joints: [leg1_prismatic, ...]
    closures:
      - {name: leg1_spherical, type: spherical, frame1: leg1_tip, frame2: platform_anchor1}
    home: {output_xyz: [0, 0, 3.0912], output_rpy: [0, 0, 0]}   # SI: m, rad

A ``spherical`` closure makes the origins of two frames coincide (a 3-D point
constraint, :class:`pinocchio.PointAnchorConstraintModel`). Each closure frame
is converted to its parent joint and placement, so geometric errors can be
injected either in the joint placements (``model.jointPlacements``) or in the
closure anchors (the constraint models' ``joint1_placement`` /
``joint2_placement``).

Notation follows Pinocchio: ``oMi`` is the placement of frame ``i`` in the
world (base) frame ``o``; ``q`` a configuration, ``v`` a tangent vector.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pincal.exceptions import InputError

__all__ = ["SIDECAR_SCHEMA", "CLOSURE_TYPES", "Closure", "ClosureSpec", "closure_spec_from_dict"]

SIDECAR_SCHEMA = "pincal.closures/1"
#: Closure types and what they constrain.
CLOSURE_TYPES = {"spherical": "origins of frame1 and frame2 coincide (3 equations)"}


@dataclass(frozen=True)
class Closure:
    """One loop closure between two frames of the URDF tree."""

    name: str
    type: str
    frame1: str
    frame2: str


@dataclass(frozen=True)
class ClosureSpec:
    """The content of a closure sidecar file."""

    robot: str
    urdf: str
    output_joint: str
    actuated_joints: tuple[str, ...]
    closures: tuple[Closure, ...]
    home_output_xyz: tuple[float, float, float] | None = None
    home_output_rpy: tuple[float, float, float] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "schema": SIDECAR_SCHEMA,
            "robot": self.robot,
            "urdf": self.urdf,
            "units": {"length": "m", "angle": "rad"},
            "output_joint": self.output_joint,
            "actuated_joints": list(self.actuated_joints),
            "closures": [
                {"name": c.name, "type": c.type, "frame1": c.frame1, "frame2": c.frame2}
                for c in self.closures
            ],
        }
        if self.home_output_xyz is not None:
            out["home"] = {
                "output_xyz": [float(v) for v in self.home_output_xyz],
                "output_rpy": [float(v) for v in (self.home_output_rpy or (0.0, 0.0, 0.0))],
            }
        out.update(self.extra)
        return out


def _require(data: Mapping[str, Any], key: str, source: str) -> Any:
    if key not in data:
        raise InputError(f"missing key {key!r}", source=source)
    return data[key]


def closure_spec_from_dict(data: Any, *, source: str = "<sidecar>") -> ClosureSpec:
    """Validate a parsed sidecar."""
    if not isinstance(data, Mapping):
        raise InputError("expected a YAML mapping", source=source)
    if data.get("schema") != SIDECAR_SCHEMA:
        raise InputError(f"schema: expected {SIDECAR_SCHEMA!r}, got {data.get('schema')!r}",
                         source=source)
    units = data.get("units", {"length": "m", "angle": "rad"})
    if units != {"length": "m", "angle": "rad"}:
        raise InputError(f"units: a sidecar is always in SI (m, rad), got {units!r}", source=source)
    closures = []
    raw = _require(data, "closures", source)
    if not isinstance(raw, list) or not raw:
        raise InputError("closures: expected a non-empty list", source=source)
    for i, c in enumerate(raw):
        if not isinstance(c, Mapping):
            raise InputError(f"closures[{i}]: expected a mapping", source=source)
        for k in ("name", "type", "frame1", "frame2"):
            if not isinstance(c.get(k), str):
                raise InputError(f"closures[{i}].{k}: expected a string", source=source)
        if c["type"] not in CLOSURE_TYPES:
            raise InputError(
                f"closures[{i}].type: unknown closure type {c['type']!r}; valid: "
                + ", ".join(f"{k} ({v})" for k, v in CLOSURE_TYPES.items()),
                source=source,
            )
        closures.append(Closure(c["name"], c["type"], c["frame1"], c["frame2"]))
    act = _require(data, "actuated_joints", source)
    if not isinstance(act, list) or not all(isinstance(a, str) for a in act):
        raise InputError("actuated_joints: expected a list of joint names", source=source)
    home = data.get("home")
    xyz = rpy = None
    if home is not None:
        try:
            xyz = tuple(float(v) for v in home["output_xyz"])
            rpy = tuple(float(v) for v in home.get("output_rpy", (0.0, 0.0, 0.0)))
            assert len(xyz) == 3 and len(rpy) == 3
        except (KeyError, TypeError, ValueError, AssertionError):
            raise InputError("home: expected {output_xyz: [x, y, z], output_rpy: [r, p, y]}",
                             source=source) from None
    known = {"schema", "robot", "urdf", "units", "output_joint", "actuated_joints", "closures", "home"}
    extra = {k: v for k, v in data.items() if k not in known}
    return ClosureSpec(
        robot=str(data.get("robot", "")),
        urdf=str(data.get("urdf", "")),
        output_joint=str(_require(data, "output_joint", source)),
        actuated_joints=tuple(act),
        closures=tuple(closures),
        home_output_xyz=xyz,  # type: ignore[arg-type]
        home_output_rpy=rpy,  # type: ignore[arg-type]
        extra=extra,
    )
