"""Closed-chain mechanisms generated from their parameters: URDF text and sidecar.

Each builder returns ``(urdf_xml, spec)`` for a mechanism at its home, with every
passive joint at zero there (the joint frames are oriented along the home
configuration), so that the assembly starts from the neutral configuration:

* :func:`six_rus` -- 6-RUS: six actuated base cranks (revolute), a universal joint
  at each crank's end, a rod to a spherical joint on the platform (a point closure);
  the platform on a floating joint, measured there;
* :func:`six_pus` -- 6-PUS: six actuated prismatic carriages on rails, the same
  U-rod-S legs;
* :func:`delta` -- a Delta: three actuated cranks, each with two rods (a
  parallelogram) from a universal joint at the crank's end to a spherical joint on
  the platform (six point closures), the platform on a floating joint;
* :func:`five_bar` -- a planar five-bar: two actuated base joints, two proximal and
  two distal links, the distal links pinned together at the tip (a point closure
  keeping its x, y equations: the pin may slide along its axis), measured at the tip.

``tools/regen_urdf.py`` writes them to ``urdf/`` (the shipped presets); a test checks
the committed files are these. All lengths in m, angles in rad.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from pincal.model.closures import Closure, ClosureSpec

__all__ = ["SixRUS", "SixPUS", "Delta", "FiveBar", "six_rus", "six_pus", "delta", "five_bar",
           "BUILDERS"]

Array = np.ndarray


class _Urdf:
    """A small URDF writer: links, joints with an origin given as an SE3."""

    def __init__(self, name: str) -> None:
        self.root = ET.Element("robot", {"name": name})
        self.links: set[str] = set()

    def link(self, name: str, *, mass: float = 0.1) -> str:
        el = ET.SubElement(self.root, "link", {"name": name})
        inertial = ET.SubElement(el, "inertial")
        ET.SubElement(inertial, "mass", {"value": repr(mass)})
        ET.SubElement(inertial, "inertia", {k: repr(v) for k, v in (
            ("ixx", 1e-4), ("ixy", 0.0), ("ixz", 0.0), ("iyy", 1e-4), ("iyz", 0.0),
            ("izz", 1e-4))})
        self.links.add(name)
        return name

    def joint(self, name: str, kind: str, parent: str, child: str, M: pin.SE3, *,
              axis: tuple[float, float, float] | None = None,
              limits: tuple[float, float] | None = None) -> None:
        el = ET.SubElement(self.root, "joint", {"name": name, "type": kind})
        ET.SubElement(el, "parent", {"link": parent})
        ET.SubElement(el, "child", {"link": child})
        ET.SubElement(el, "origin", {"xyz": _fmt(M.translation),
                                     "rpy": _fmt(pin.rpy.matrixToRpy(M.rotation))})
        if axis is not None:
            ET.SubElement(el, "axis", {"xyz": " ".join(repr(float(a)) for a in axis)})
        if limits is not None:
            ET.SubElement(el, "limit", {"lower": repr(float(limits[0])),
                                        "upper": repr(float(limits[1])),
                                        "effort": "100.0", "velocity": "1.0"})

    def text(self, banner: str) -> str:
        self.root.insert(0, ET.Comment(f" {banner} "))
        ET.indent(self.root, space="  ")
        return '<?xml version="1.0" ?>\n' + ET.tostring(self.root, encoding="unicode") + "\n"


def _fmt(v: Array) -> str:
    return " ".join(repr(float(round(x, 15)) + 0.0) for x in v)


def _frame_z_along(direction: Array, x_hint: Array) -> Array:
    """A rotation whose z axis is ``direction`` and whose x axis is as close to ``x_hint``."""
    z = direction / np.linalg.norm(direction)
    x = x_hint - (x_hint @ z) * z
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _rz(a: float) -> Array:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _spec(name: str, actuated: list[str], closures: list[Closure], *, measured: str,
          output: str = "", home: list[float], extra: dict[str, Any] | None = None,
          workspace: dict[str, tuple[float, float]] | None = None) -> ClosureSpec:
    return ClosureSpec(robot=name, urdf=f"{name}.urdf", output_joint=output,
                       actuated_joints=tuple(actuated), closures=tuple(closures),
                       measured_frame=measured, home_joints=tuple(home),
                       workspace_joints=dict(workspace or {}), extra=dict(extra or {}))


def _ball_leg(u: _Urdf, leg: str, parent: str, elbow_in_parent: pin.SE3, rod: Array,
              rod_length: float) -> str:
    """A universal joint at ``elbow`` (in ``parent``'s frame), the rod along ``rod`` (the home
    direction, parent axes), the rod's tip frame; returns the tip link's name."""
    R = _frame_z_along(rod, np.array([1.0, 0.0, 0.0]))
    u.link(f"{leg}_cross")
    u.joint(f"{leg}_u1", "revolute", parent, f"{leg}_cross",
            pin.SE3(elbow_in_parent.rotation @ R, elbow_in_parent.translation),
            axis=(1.0, 0.0, 0.0), limits=(-1.5, 1.5))
    u.link(f"{leg}_rod")
    u.joint(f"{leg}_u2", "revolute", f"{leg}_cross", f"{leg}_rod", pin.SE3.Identity(),
            axis=(0.0, 1.0, 0.0), limits=(-1.5, 1.5))
    u.link(f"{leg}_tip")
    u.joint(f"{leg}_tip_joint", "fixed", f"{leg}_rod", f"{leg}_tip",
            pin.SE3(np.eye(3), np.array([0.0, 0.0, rod_length])))
    return f"{leg}_tip"


def _platform(u: _Urdf, z0: float, anchors: Array) -> None:
    u.link("platform")
    u.joint("platform_joint", "floating", "base", "platform",
            pin.SE3(np.eye(3), np.array([0.0, 0.0, z0])))
    for i, a in enumerate(anchors, start=1):
        u.link(f"platform_anchor{i}")
        u.joint(f"platform_anchor{i}_joint", "fixed", "platform", f"platform_anchor{i}",
                pin.SE3(np.eye(3), np.asarray(a, dtype=float)))


def _pairs(radius: float, half_angle: float, offset: float = 0.0) -> Array:
    ang = [offset + k * 2 * math.pi / 3 + s * half_angle for k in range(3) for s in (-1, 1)]
    return np.array([[radius * math.cos(a), radius * math.sin(a), 0.0] for a in ang])


@dataclass(frozen=True)
class SixRUS:
    """6-RUS parameters [m, rad]."""

    name: str = "6-rus"
    base_radius: float = 0.20
    base_half_angle: float = math.radians(12)
    platform_radius: float = 0.12
    platform_half_angle: float = math.radians(48)
    crank: float = 0.10
    height: float = 0.32  # platform above the crank axes at home
    crank_limit: float = 0.9


def six_rus(p: SixRUS = SixRUS()) -> tuple[str, ClosureSpec]:
    u = _Urdf(p.name)
    u.link("base")
    b = _pairs(p.base_radius, p.base_half_angle)
    a = _pairs(p.platform_radius, p.platform_half_angle, offset=math.pi / 3)
    closures = []
    for i in range(6):
        leg = f"leg{i + 1}"
        ang = math.atan2(b[i, 1], b[i, 0])
        # Crank frame: x radial outwards (the crank at zero), z tangent (the axis).
        radial = np.array([math.cos(ang), math.sin(ang), 0.0])
        tangent = np.array([-math.sin(ang), math.cos(ang), 0.0])
        R_crank = np.column_stack([radial, np.cross(tangent, radial), tangent])
        u.link(f"{leg}_crank")
        u.joint(f"{leg}_motor", "revolute", "base", f"{leg}_crank", pin.SE3(R_crank, b[i]),
                axis=(0.0, 0.0, 1.0), limits=(-p.crank_limit, p.crank_limit))
        elbow_world = b[i] + p.crank * radial
        anchor_world = a[i] + np.array([0.0, 0.0, p.height])
        rod = anchor_world - elbow_world
        tip = _ball_leg(u, leg, f"{leg}_crank", pin.SE3(np.eye(3), np.array([p.crank, 0, 0])),
                        R_crank.T @ rod, float(np.linalg.norm(rod)))
        closures.append(Closure(f"{leg}_spherical", "point", tip, f"platform_anchor{i + 1}"))
    _platform(u, p.height, a)
    spec = _spec(p.name, [f"leg{i}_motor" for i in range(1, 7)], closures,
                 measured="platform", output="platform_joint", home=[0.0] * 6,
                 workspace={f"leg{i}_motor": (-0.5, 0.5) for i in range(1, 7)})
    return u.text(f"6-RUS generated by pincal.mechanisms.urdf.builders ({p}); regenerate with "
                  "tools/regen_urdf.py"), spec


@dataclass(frozen=True)
class SixPUS:
    """6-PUS parameters [m, rad]: vertical rails on a base circle."""

    name: str = "6-pus"
    base_radius: float = 0.25
    base_half_angle: float = math.radians(15)
    platform_radius: float = 0.12
    platform_half_angle: float = math.radians(40)
    height: float = 0.35  # platform above the carriages at home
    stroke: float = 0.15


def six_pus(p: SixPUS = SixPUS()) -> tuple[str, ClosureSpec]:
    u = _Urdf(p.name)
    u.link("base")
    b = _pairs(p.base_radius, p.base_half_angle)
    a = _pairs(p.platform_radius, p.platform_half_angle, offset=math.pi / 3)
    closures = []
    for i in range(6):
        leg = f"leg{i + 1}"
        u.link(f"{leg}_carriage")
        u.joint(f"{leg}_slider", "prismatic", "base", f"{leg}_carriage", pin.SE3(np.eye(3), b[i]),
                axis=(0.0, 0.0, 1.0), limits=(-p.stroke, p.stroke))
        rod = a[i] + np.array([0.0, 0.0, p.height]) - b[i]
        tip = _ball_leg(u, leg, f"{leg}_carriage", pin.SE3.Identity(), rod,
                        float(np.linalg.norm(rod)))
        closures.append(Closure(f"{leg}_spherical", "point", tip, f"platform_anchor{i + 1}"))
    _platform(u, p.height, a)
    spec = _spec(p.name, [f"leg{i}_slider" for i in range(1, 7)], closures,
                 measured="platform", output="platform_joint", home=[0.0] * 6,
                 workspace={f"leg{i}_slider": (-0.08, 0.08) for i in range(1, 7)})
    return u.text(f"6-PUS generated by pincal.mechanisms.urdf.builders ({p}); regenerate with "
                  "tools/regen_urdf.py"), spec


@dataclass(frozen=True)
class Delta:
    """Delta parameters [m, rad]: three cranks, each with a parallelogram of two rods."""

    name: str = "delta"
    base_radius: float = 0.20
    platform_radius: float = 0.05
    crank: float = 0.20
    width: float = 0.06  # distance between the two rods of an arm
    crank_home: float = 0.5  # crank angle below horizontal at home
    depth: float = 0.45  # platform below the base at home


def delta(p: Delta = Delta()) -> tuple[str, ClosureSpec]:
    u = _Urdf(p.name)
    u.link("base")
    anchors = []
    closures = []
    for k in range(3):
        ang = k * 2 * math.pi / 3
        radial = np.array([math.cos(ang), math.sin(ang), 0.0])
        tangent = np.array([-math.sin(ang), math.cos(ang), 0.0])
        # Crank frame: x along the crank at zero (radial, tilted down by crank_home so that
        # the home is at zero), z the axis (tangent).
        c, s = math.cos(p.crank_home), math.sin(p.crank_home)
        x = c * radial - s * np.array([0.0, 0.0, 1.0])
        R_crank = np.column_stack([x, np.cross(tangent, x), tangent])
        arm = f"arm{k + 1}"
        u.link(f"{arm}_crank")
        u.joint(f"{arm}_motor", "revolute", "base", f"{arm}_crank",
                pin.SE3(R_crank, p.base_radius * radial), axis=(0.0, 0.0, 1.0),
                limits=(-0.8, 1.0))
        elbow = p.base_radius * radial + p.crank * x
        for side, sgn in (("a", -1.0), ("b", 1.0)):
            rod_name = f"{arm}{side}"
            e_w = elbow + sgn * 0.5 * p.width * tangent
            a_p = p.platform_radius * radial + sgn * 0.5 * p.width * tangent
            target = a_p + np.array([0.0, 0.0, -p.depth])
            rod = target - e_w
            elbow_in_crank = pin.SE3(np.eye(3), np.array([p.crank, 0.0, sgn * 0.5 * p.width]))
            tip = _ball_leg(u, rod_name, f"{arm}_crank", elbow_in_crank, R_crank.T @ rod,
                            float(np.linalg.norm(rod)))
            anchors.append(a_p)
            closures.append(Closure(f"{rod_name}_spherical", "point", tip,
                                    f"platform_anchor{len(anchors)}"))
    _platform(u, -p.depth, np.array(anchors))
    u.link("tool")
    u.joint("tool_joint", "fixed", "platform", "tool",
            pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.05])))
    spec = _spec(p.name, [f"arm{k}_motor" for k in (1, 2, 3)], closures, measured="tool",
                 output="platform_joint", home=[0.0] * 3,
                 workspace={f"arm{k}_motor": (-0.5, 0.6) for k in (1, 2, 3)},
                 extra={"rot_weight": 0.1})
    return u.text(f"Delta generated by pincal.mechanisms.urdf.builders ({p}); regenerate with "
                  "tools/regen_urdf.py"), spec


@dataclass(frozen=True)
class FiveBar:
    """Planar five-bar parameters [m, rad] (the mechanism moves in the base's x-y plane)."""

    name: str = "five-bar"
    base_half: float = 0.08  # motors at (-base_half, 0) and (+base_half, 0)
    proximal: float = 0.18
    distal: float = 0.24
    home_a: float = 2.0  # motor angles at home (from the x axis)
    home_b: float = 1.14


def _circle_intersection(p1: Array, r1: float, p2: Array, r2: float) -> Array:
    d = np.linalg.norm(p2 - p1)
    a = (r1 * r1 - r2 * r2 + d * d) / (2 * d)
    h = math.sqrt(max(r1 * r1 - a * a, 0.0))
    m = p1 + a * (p2 - p1) / d
    perp = np.array([-(p2 - p1)[1], (p2 - p1)[0]]) / d
    return m + h * perp  # the "elbows out, tip up" assembly


def five_bar(p: FiveBar = FiveBar()) -> tuple[str, ClosureSpec]:
    u = _Urdf(p.name)
    u.link("base")
    A, B = np.array([-p.base_half, 0.0]), np.array([p.base_half, 0.0])
    eA = A + p.proximal * np.array([math.cos(p.home_a), math.sin(p.home_a)])
    eB = B + p.proximal * np.array([math.cos(p.home_b), math.sin(p.home_b)])
    tip = _circle_intersection(eA, p.distal, eB, p.distal)
    for side, base, elbow, home in (("a", A, eA, p.home_a), ("b", B, eB, p.home_b)):
        u.link(f"proximal_{side}")
        u.joint(f"motor_{side}", "revolute", "base", f"proximal_{side}",
                pin.SE3(_rz(home), np.array([base[0], base[1], 0.0])), axis=(0.0, 0.0, 1.0),
                limits=(-0.6, 0.6))
        d = tip - elbow
        rel = math.atan2(d[1], d[0]) - home
        u.link(f"distal_{side}")
        u.joint(f"elbow_{side}", "revolute", f"proximal_{side}", f"distal_{side}",
                pin.SE3(_rz(rel), np.array([p.proximal, 0.0, 0.0])), axis=(0.0, 0.0, 1.0),
                limits=(-2.5, 2.5))
        u.link(f"tip_{side}")
        u.joint(f"tip_{side}_joint", "fixed", f"distal_{side}", f"tip_{side}",
                pin.SE3(np.eye(3), np.array([p.distal, 0.0, 0.0])))
    closures = [Closure("tip_pin", "point", "tip_a", "tip_b", ("x", "y"))]
    planar = [{"joint": j, "components": ["tx", "ty", "rz"]}
              for j in ("motor_a", "elbow_a", "motor_b", "elbow_b")]
    planar += [{"anchor": "tip_pin", "side": s, "components": ["x", "y"]} for s in (1, 2)]
    planar += [{"offset": "motor_a"}, {"offset": "motor_b"}]
    spec = _spec(p.name, ["motor_a", "motor_b"], closures, measured="tip_a", home=[0.0, 0.0],
                 workspace={"motor_a": (-0.45, 0.45), "motor_b": (-0.45, 0.45)},
                 extra={"rot_weight": 0.2, "planar": "the mechanism moves in the x-y plane: "
                        "its calibration parameters are the in-plane ones",
                        "calibration_parameters": planar})
    return u.text(f"Planar five-bar generated by pincal.mechanisms.urdf.builders ({p}); "
                  "regenerate with tools/regen_urdf.py"), spec


#: Preset name -> builder (default parameters).
BUILDERS = {"6-rus": six_rus, "6-pus": six_pus, "delta": delta, "five-bar": five_bar}
