"""The description of a mechanism beside its URDF tree: the content of the sidecar (no files).

URDF describes trees only, so what makes a tree a mechanism is kept in a
*sidecar* YAML next to the URDF (``<robot>.closures.yaml``), in the spirit of
the Extended-URDF convention. Schema ``pincal.closures/2``::

    schema: pincal.closures/2
    robot: five-bar
    urdf: five-bar.urdf                 # beside the sidecar
    units: {length: m, angle: rad}      # a sidecar is always SI
    measured_frame: tool                # any frame of the tree: what the instrument sees
    actuated_joints: [motor_a, motor_b] # any 1-dof joints (revolute, continuous, prismatic)
    closures:                           # none for a serial arm
      - {name: tip, type: point, frame1: distal_a_tip, frame2: distal_b_tip}
      - {name: foot, type: weld, frame1: a, frame2: b}
    home: {joints: {motor_a: 0.3, motor_b: 2.8}}   # joint space [rad, m]

* ``point`` (3 equations): the origins of ``frame1`` and ``frame2`` coincide
  (a spherical joint closing a loop, :class:`pinocchio.PointAnchorConstraintModel`);
* ``weld`` (6 equations): the two frames coincide (a rigid or welded loop,
  :class:`pinocchio.FrameAnchorConstraintModel`).

A closure may keep only some of its equations, ``components: [x, y]`` (frame-1
axes; ``rx, ry, rz`` for a weld's rotation): a planar loop's pin joint that may
slide along its axis, for instance. ``home`` is a joint-space configuration: the
actuated joints' values (``joints``: by name, or ``actuated``: a list in
``actuated_joints`` order), from which the passive joints are assembled; the
older form ``{output_xyz, output_rpy}`` gives the pose of a floating output
joint instead. ``joint_types`` replaces URDF joints (``SPHERICAL``,
``UJOINT_XY`` ..., ``FIXED``), as Gepetto's example-parallel-robots do, and
``workspace: {joints: {name: [lo, hi]}}`` bounds the joint-space workspace
(default: the URDF's joint limits).

Schema ``pincal.closures/1`` (an ``output_joint`` that must be floating and is
also the measured frame, ``spherical`` closures) is read as it is, and so is
the closed-loop YAML of Gepetto's example-parallel-robots (``closed_loop:
[[frameA, frameB], ...]``, ``type: ['3d' | '6d', ...]``, ``name_mot``,
optional ``joint_name`` / ``joint_type``): :func:`closure_spec_from_dict`
recognises all three.

Notation follows Pinocchio: ``oMi`` is the placement of frame ``i`` in the
world (base) frame ``o``; ``q`` a configuration, ``v`` a tangent vector.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from pincal.exceptions import InputError

__all__ = ["SIDECAR_SCHEMA", "SIDECAR_SCHEMAS", "CLOSURE_TYPES", "CLOSURE_COMPONENTS",
           "JOINT_REPLACEMENTS", "Closure", "ClosureSpec", "closure_spec_from_dict",
           "is_gepetto_yaml"]

SIDECAR_SCHEMA = "pincal.closures/2"
#: Every schema the reader accepts (the first is written).
SIDECAR_SCHEMAS = (SIDECAR_SCHEMA, "pincal.closures/1")
#: Closure types and what they constrain.
CLOSURE_TYPES = {
    "point": "the origins of frame1 and frame2 coincide (3 equations)",
    "weld": "frame1 and frame2 coincide (6 equations)",
}
#: Names a file may use for them (pincal.closures/1, Gepetto's '3d' / '6d').
_CLOSURE_ALIASES = {"spherical": "point", "3d": "point", "3D": "point", "6d": "weld",
                    "6D": "weld", "point": "point", "weld": "weld"}
#: The equations of each closure type, in the order Pinocchio gives them (frame-1 axes).
CLOSURE_COMPONENTS = {"point": ("x", "y", "z"), "weld": ("x", "y", "z", "rx", "ry", "rz")}
#: Joint replacements a sidecar (or a Gepetto YAML) may ask for.
JOINT_REPLACEMENTS = ("SPHERICAL", "UJOINT_XY", "UJOINT_XZ", "UJOINT_YX", "UJOINT_YZ",
                      "UJOINT_ZX", "UJOINT_ZY", "FIXED")
_SI = {"length": "m", "angle": "rad"}


@dataclass(frozen=True)
class Closure:
    """One loop closure between two frames of the URDF tree.

    ``type`` is ``point`` or ``weld``; ``components`` the equations kept
    (frame-1 axes), all of the type's by default.
    """

    name: str
    type: str
    frame1: str
    frame2: str
    components: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        t = _CLOSURE_ALIASES.get(self.type)
        if t is None:
            raise InputError(f"closure {self.name!r}: unknown type {self.type!r}; valid: "
                             + ", ".join(f"{k} ({v})" for k, v in CLOSURE_TYPES.items()))
        object.__setattr__(self, "type", t)
        valid = CLOSURE_COMPONENTS[t]
        comps = tuple(self.components) or valid
        bad = [c for c in comps if c not in valid]
        if bad or len(set(comps)) != len(comps):
            raise InputError(f"closure {self.name!r}: components {list(comps)}: expected "
                             f"distinct names from {', '.join(valid)}")
        object.__setattr__(self, "components", tuple(c for c in valid if c in comps))

    @property
    def rows(self) -> tuple[int, ...]:
        """Which rows of Pinocchio's constraint residual the closure keeps."""
        valid = CLOSURE_COMPONENTS[self.type]
        return tuple(valid.index(c) for c in self.components)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "type": self.type, "frame1": self.frame1,
                             "frame2": self.frame2}
        if self.components != CLOSURE_COMPONENTS[self.type]:
            d["components"] = list(self.components)
        return d


@dataclass(frozen=True)
class ClosureSpec:
    """What makes a URDF tree a mechanism (the sidecar's content, SI units).

    Attributes
    ----------
    robot, urdf:
        The robot's name and its URDF file (relative to the sidecar).
    measured_frame:
        The frame whose pose the instrument measures (``""``: the output joint's).
    actuated_joints:
        The joints the controller drives, one reading each (1-dof joints).
    closures:
        The loop closures (none for a serial arm).
    output_joint:
        A floating joint carrying the output body (schema /1, the hexapod); ``""``
        when there is none.
    home_joints:
        The actuated joints' values at home [rad, m], or ``None``.
    home_output_xyz, home_output_rpy:
        Home as the pose of the floating output joint [m, rad] (schema /1).
    joint_types:
        URDF joints to replace (name -> ``SPHERICAL``, ``UJOINT_XY``, ..., ``FIXED``).
    workspace_joints:
        Joint-space workspace: name -> (lo, hi) [rad, m] (default: URDF limits).
    extra:
        Other keys of the file, kept as they are (``calibration_parameters``, ...).
    """

    robot: str
    urdf: str
    output_joint: str
    actuated_joints: tuple[str, ...]
    closures: tuple[Closure, ...]
    home_output_xyz: tuple[float, float, float] | None = None
    home_output_rpy: tuple[float, float, float] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)
    measured_frame: str = ""
    home_joints: tuple[float, ...] | None = None
    joint_types: Mapping[str, str] = field(default_factory=dict)
    workspace_joints: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    source_format: str = SIDECAR_SCHEMA

    @property
    def output_frame(self) -> str:
        """The measured frame's name (the output joint's frame when none is named)."""
        return self.measured_frame or self.output_joint

    def with_changes(self, **changes: Any) -> ClosureSpec:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "schema": SIDECAR_SCHEMA,
            "robot": self.robot,
            "urdf": self.urdf,
            "units": dict(_SI),
            "measured_frame": self.output_frame,
            "actuated_joints": list(self.actuated_joints),
            "closures": [c.to_dict() for c in self.closures],
        }
        if self.output_joint:
            out["output_joint"] = self.output_joint
        if self.home_joints is not None:
            out["home"] = {"joints": {n: float(v) for n, v in
                                      zip(self.actuated_joints, self.home_joints)}}
        elif self.home_output_xyz is not None:
            out["home"] = {
                "output_xyz": [float(v) for v in self.home_output_xyz],
                "output_rpy": [float(v) for v in (self.home_output_rpy or (0.0, 0.0, 0.0))],
            }
        if self.joint_types:
            out["joint_types"] = dict(self.joint_types)
        if self.workspace_joints:
            out["workspace"] = {"joints": {k: [float(a), float(b)]
                                           for k, (a, b) in self.workspace_joints.items()}}
        out.update(self.extra)
        return out


def _require(data: Mapping[str, Any], key: str, source: str) -> Any:
    if key not in data:
        raise InputError(f"missing key {key!r}", source=source)
    return data[key]


def _names(value: Any, key: str, source: str, *, allow_empty: bool = False) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(a, str) for a in value) or (
            not value and not allow_empty):
        raise InputError(f"{key}: expected a {'' if allow_empty else 'non-empty '}list of names",
                         source=source)
    if len(set(value)) != len(value):
        dup = sorted({a for a in value if value.count(a) > 1})
        raise InputError(f"{key}: {', '.join(dup)} listed twice", source=source)
    return tuple(value)


def is_gepetto_yaml(data: Any) -> bool:
    """Whether a parsed YAML is the closed-loop file of Gepetto's example-parallel-robots."""
    return isinstance(data, Mapping) and "closed_loop" in data and "schema" not in data


def _gepetto_spec(data: Mapping[str, Any], source: str, *, urdf: str,
                  measured_frame: str) -> ClosureSpec:
    """Gepetto's ``robot.yaml``: ``closed_loop``, ``type``, ``name_mot``, ``joint_name`` /
    ``joint_type``, read as they are."""
    loops = data.get("closed_loop") or []
    if not isinstance(loops, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(isinstance(f, str) for f in p)
            for p in loops):
        raise InputError("closed_loop: expected a list of [frameA, frameB] pairs", source=source)
    types = data.get("type") or ["6d"] * len(loops)
    if not isinstance(types, list) or len(types) != len(loops):
        raise InputError(f"type: expected one of '3d' / '6d' per closed loop ({len(loops)})",
                         source=source)
    closures = []
    for k, ((a, b), t) in enumerate(zip(loops, types)):
        if str(t) not in _CLOSURE_ALIASES:
            raise InputError(f"type[{k}]: {t!r}: expected '3d' or '6d'", source=source)
        closures.append(Closure(f"loop{k + 1}", str(t), a, b))
    mot = _names(_require(data, "name_mot", source), "name_mot", source)
    jn = data.get("joint_name") or []
    jt = data.get("joint_type") or []
    if not isinstance(jn, list) or not isinstance(jt, list) or len(jn) != len(jt):
        raise InputError("joint_name / joint_type: expected two lists of the same length",
                         source=source)
    repl = {}
    for n, t in zip(jn, jt):
        if str(t) not in JOINT_REPLACEMENTS:
            raise InputError(f"joint_type of {n!r}: {t!r}; valid: {', '.join(JOINT_REPLACEMENTS)}",
                             source=source)
        repl[str(n)] = str(t)
    extra = {k: v for k, v in data.items()
             if k not in ("closed_loop", "type", "name_mot", "joint_name", "joint_type")}
    return ClosureSpec(robot="", urdf=urdf, output_joint="", actuated_joints=mot,
                       closures=tuple(closures), extra=extra, measured_frame=measured_frame,
                       joint_types=repl, source_format="gepetto")


def closure_spec_from_dict(data: Any, *, source: str = "<sidecar>", urdf: str = "robot.urdf",
                           measured_frame: str = "") -> ClosureSpec:
    """Validate a parsed sidecar: ``pincal.closures/2``, ``/1`` or a Gepetto ``robot.yaml``
    (``urdf`` and ``measured_frame`` fill in what a Gepetto file does not say)."""
    if is_gepetto_yaml(data):
        return _gepetto_spec(data, source, urdf=urdf, measured_frame=measured_frame)
    if not isinstance(data, Mapping):
        raise InputError("expected a YAML mapping", source=source)
    schema = data.get("schema")
    if schema not in SIDECAR_SCHEMAS:
        raise InputError(f"schema: expected {' or '.join(map(repr, SIDECAR_SCHEMAS))} (or "
                         f"Gepetto's closed_loop file), got {schema!r}", source=source)
    v1 = schema == "pincal.closures/1"
    units = data.get("units", dict(_SI))
    if units != _SI:
        raise InputError(f"units: a sidecar is always in SI (m, rad), got {units!r}", source=source)
    closures = []
    raw = _require(data, "closures", source)
    if not isinstance(raw, list) or (v1 and not raw):
        raise InputError(f"closures: expected a {'non-empty ' if v1 else ''}list "
                         f"({'schema /1 describes closed chains' if v1 else '[] for a serial arm'})",
                         source=source)
    names = set()
    for i, c in enumerate(raw):
        if not isinstance(c, Mapping):
            raise InputError(f"closures[{i}]: expected a mapping", source=source)
        for k in ("name", "type", "frame1", "frame2"):
            if not isinstance(c.get(k), str):
                raise InputError(f"closures[{i}].{k}: expected a string", source=source)
        if c["name"] in names:
            raise InputError(f"closures[{i}].name: {c['name']!r} used twice", source=source)
        names.add(c["name"])
        comps = c.get("components", ())
        if not isinstance(comps, (list, tuple)):
            raise InputError(f"closures[{i}].components: expected a list", source=source)
        try:
            closures.append(Closure(c["name"], c["type"], c["frame1"], c["frame2"],
                                    tuple(str(x) for x in comps)))
        except InputError as err:
            raise InputError(f"closures[{i}]: {err.detail}", source=source) from None
    act = _names(_require(data, "actuated_joints", source), "actuated_joints", source,
                 allow_empty=True)
    output = data.get("output_joint", "")
    if v1:
        output = _require(data, "output_joint", source)
    if not isinstance(output, str):
        raise InputError("output_joint: expected a joint name", source=source)
    measured = data.get("measured_frame", "")
    if not isinstance(measured, str) or (not v1 and not measured and not output):
        raise InputError("measured_frame: expected the name of the frame the instrument "
                         "measures (any frame of the URDF tree)", source=source)
    home = data.get("home")
    xyz = rpy = joints = None
    if home is not None:
        if not isinstance(home, Mapping):
            raise InputError("home: expected a mapping", source=source)
        if "joints" in home or "actuated" in home:
            joints = _home_joints(home, act, source)
        else:
            try:
                xyz = tuple(float(v) for v in home["output_xyz"])
                rpy = tuple(float(v) for v in home.get("output_rpy", (0.0, 0.0, 0.0)))
                assert len(xyz) == 3 and len(rpy) == 3
            except (KeyError, TypeError, ValueError, AssertionError):
                raise InputError("home: expected {joints: {name: value, ...}} (joint space, "
                                 "rad / m) or {output_xyz: [x, y, z], output_rpy: [r, p, y]}",
                                 source=source) from None
            if not output:
                raise InputError("home: output_xyz needs a floating output_joint; give the "
                                 "home in joint space, {joints: {name: value}}", source=source)
    repl = data.get("joint_types") or {}
    if not isinstance(repl, Mapping) or any(str(v) not in JOINT_REPLACEMENTS
                                            for v in repl.values()):
        raise InputError(f"joint_types: expected {{joint: type}} with types from "
                         f"{', '.join(JOINT_REPLACEMENTS)}", source=source)
    ws = data.get("workspace") or {}
    wj: dict[str, tuple[float, float]] = {}
    if ws:
        try:
            for k, (lo, hi) in dict(ws["joints"]).items():
                if not float(lo) < float(hi):
                    raise ValueError
                wj[str(k)] = (float(lo), float(hi))
        except (KeyError, TypeError, ValueError):
            raise InputError("workspace: expected {joints: {name: [lo, hi], ...}} with lo < hi "
                             "(rad, m)", source=source) from None
    known = {"schema", "robot", "urdf", "units", "output_joint", "actuated_joints", "closures",
             "home", "measured_frame", "joint_types", "workspace"}
    extra = {k: v for k, v in data.items() if k not in known}
    return ClosureSpec(
        robot=str(data.get("robot", "")),
        urdf=str(data.get("urdf", "")),
        output_joint=output,
        actuated_joints=act,
        closures=tuple(closures),
        home_output_xyz=xyz,  # type: ignore[arg-type]
        home_output_rpy=rpy,  # type: ignore[arg-type]
        extra=extra,
        measured_frame=measured,
        home_joints=joints,
        joint_types={str(k): str(v) for k, v in repl.items()},
        workspace_joints=wj,
        source_format=str(schema),
    )


def _home_joints(home: Mapping[str, Any], act: Sequence[str], source: str) -> tuple[float, ...]:
    try:
        if "joints" in home:
            given = {str(k): float(v) for k, v in dict(home["joints"]).items()}
            missing = [a for a in act if a not in given]
            unknown = [k for k in given if k not in act]
            if missing or unknown:
                raise InputError(
                    "home.joints: give one value per actuated joint"
                    + (f"; missing {', '.join(missing)}" if missing else "")
                    + (f"; not actuated: {', '.join(unknown)}" if unknown else ""), source=source)
            return tuple(given[a] for a in act)
        values = tuple(float(v) for v in home["actuated"])
    except (TypeError, ValueError):
        raise InputError("home: expected numbers (rad for revolute joints, m for prismatic)",
                         source=source) from None
    if len(values) != len(act):
        raise InputError(f"home.actuated: {len(values)} values for {len(act)} actuated joints",
                         source=source)
    return values
