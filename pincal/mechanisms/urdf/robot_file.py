"""A URDF robot's files: the exact record form, the robot file, and the calibrated URDF.

* :func:`robot_to_dict` / :func:`robot_from_dict`: the robot as an exact JSON-able
  mapping (the nominal URDF text, the sidecar, the corrected placements as 3x4
  matrices): what ``calibration.json`` holds.
* The robot file (schema ``pincal.robot/1``, ``calibrated.yaml`` in a calibration
  folder): the same mapping as YAML, which :func:`pincal.load_geometry` reads.
* :func:`calibrated_urdf`: a URDF in which the corrections are written into the
  joints' ``<origin>`` (a joint offset is turned into the joint's origin:
  ``jMi . M_joint(offset)``, so that joint value = gain x reading) and every
  moved closure anchor is a new link on a fixed joint, with its sidecar.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from pincal.exceptions import InputError, UsageError
from pincal.io.atomic import atomic_write, check_writable
from pincal.io.closures_file import sidecar_path_for, write_closure_spec
from pincal.io.xml_safe import check_xml_safe
from pincal.io.yaml_safe import dump_yaml
from pincal.mechanisms.urdf.robot import UrdfRobot, se3_from_list, se3_to_list
from pincal.model.closures import Closure, closure_spec_from_dict

__all__ = ["ROBOT_SCHEMA", "robot_to_dict", "robot_from_dict", "write_robot_file",
           "calibrated_urdf", "write_calibrated_urdf", "is_robot_file_dict"]

ROBOT_SCHEMA = "pincal.robot/1"


def robot_to_dict(robot: UrdfRobot) -> dict[str, Any]:
    """The robot as an exact mapping (SI units; placements as 12 numbers each)."""

    def pose(v: Any) -> list[float] | None:
        return None if v is None else [float(x) for x in v]

    return {
        "name": robot.name,
        "units": {"length": "m", "angle": "rad"},
        "source": robot.source,
        "sidecar": robot.spec.to_dict(),
        "joint_placements": {k: se3_to_list(M) for k, M in robot.joint_placements.items()},
        "anchor_placements": {k: se3_to_list(M) for k, M in robot.anchor_placements.items()},
        "placement_layout": "rotation row by row (9), then translation (3); jMi in the parent "
                            "joint's frame, anchors in their joint's frame",
        "gains": [float(v) for v in robot.gains],
        "offsets": [float(v) for v in robot.offsets],
        "transmission": "joint value = gain x reading + offset (rad or m)",
        "instrument_T_base": pose(robot.instrument_T_base),
        "output_T_target": pose(robot.output_T_target),
        "metadata": dict(robot.metadata),
        "urdf_xml": robot.urdf_xml,
    }


def is_robot_file_dict(data: Any) -> bool:
    return isinstance(data, Mapping) and data.get("schema") == ROBOT_SCHEMA


def robot_from_dict(data: Mapping[str, Any], *, source: str) -> UrdfRobot:
    """The robot of :func:`robot_to_dict`'s mapping (or a robot file's content)."""
    try:
        xml = str(data["urdf_xml"])
        check_xml_safe(xml, source=source)
        spec = closure_spec_from_dict(dict(data["sidecar"]), source=f"{source} (sidecar)")
        return UrdfRobot(
            name=str(data.get("name", spec.robot)),
            urdf_xml=xml,
            spec=spec,
            joint_placements={str(k): se3_from_list(v, what=f"joint_placements.{k}")
                              for k, v in dict(data.get("joint_placements") or {}).items()},
            anchor_placements={str(k): se3_from_list(v, what=f"anchor_placements.{k}")
                               for k, v in dict(data.get("anchor_placements") or {}).items()},
            gains=data.get("gains"),
            offsets=data.get("offsets"),
            instrument_T_base=data.get("instrument_T_base"),
            output_T_target=data.get("output_T_target"),
            source=str(data.get("source", source)),
            metadata=dict(data.get("metadata") or {}),
        )
    except InputError:
        raise
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"not a complete robot record ({type(err).__name__}: {err})",
                         source=source) from None


def write_robot_file(path: str | os.PathLike[str], robot: UrdfRobot, *, header: str = "") -> Path:
    """The robot file (schema ``pincal.robot/1``), atomically."""
    d = {"schema": ROBOT_SCHEMA, **robot_to_dict(robot)}
    lines = [f"# {h}" for h in (header or "A pincal robot: URDF, sidecar and corrections").splitlines()]
    lines.append("# Read it with pincal.load_geometry(path); export a URDF with `pincal export "
                 "--urdf`.")
    return atomic_write(path, "\n".join(lines) + "\n" + dump_yaml(d))


def _fmt(v: np.ndarray) -> str:
    return " ".join(repr(float(x)) for x in v)


def _set_origin(el: ET.Element, M: pin.SE3) -> None:
    origin = el.find("origin")
    if origin is None:
        origin = ET.SubElement(el, "origin")
    origin.set("xyz", _fmt(M.translation))
    origin.set("rpy", _fmt(pin.rpy.matrixToRpy(M.rotation)))


def _origin(el: ET.Element) -> pin.SE3:
    origin = el.find("origin")
    if origin is None:
        return pin.SE3.Identity()
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in origin.get("rpy", "0 0 0").split()])
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


def _joint_motion(jm: Any, value: float) -> pin.SE3:
    """The motion of a 1-dof joint at ``value`` (rad or m), in its own frame."""
    S = np.zeros(6)
    name = jm.shortname()
    axis = None
    for tag, a in (("X", 0), ("Y", 1), ("Z", 2)):
        if name.endswith(tag) and ("JointModelR" in name or "JointModelP" in name):
            axis = np.eye(3)[a]
    if axis is None:
        axis = np.asarray(jm.extract().axis, dtype=float)
    if "Prismatic" in name or name.startswith("JointModelP"):
        S[:3] = axis * value
    else:
        S[3:] = axis * value
    return pin.exp6(pin.Motion(S))


def calibrated_urdf(robot: UrdfRobot, urdf_name: str) -> tuple[str, Any]:
    """``(URDF text, sidecar spec)`` of the robot with its corrections written in."""
    root = ET.fromstring(robot.urdf_xml)  # noqa: S314 - checked at load (no DTD/entities)
    nominal = robot.nominal_chain
    chain = robot.chain
    model0, model = nominal.model, chain.model
    names = list(model.names)
    joints_xml = {j.get("name"): j for j in root.iter("joint")}
    offsets = dict(zip(robot.actuated_joints, robot.offsets))
    moved = set(robot.joint_placements) | {n for n, o in offsets.items() if o != 0.0}
    for name in sorted(moved):
        j = names.index(name)
        el = joints_xml.get(name)
        if el is None:
            raise UsageError(f"export --urdf: joint {name!r} of the calibrated model has no "
                             "joint of that name in the URDF (a joint replaced by joint_types); "
                             "its correction cannot be written as a URDF <origin>")
        M_new = pin.SE3(model.jointPlacements[j])
        if offsets.get(name, 0.0) != 0.0:
            M_new = M_new * _joint_motion(model.joints[j], float(offsets[name]))
        # jMi_old = D(parent link) . origin_old, so origin_new = origin_old . jMi_old^-1 . jMi_new.
        O_new = _origin(el) * pin.SE3(model0.jointPlacements[j]).inverse() * M_new
        _set_origin(el, O_new)
    closures = list(robot.spec.closures)
    link_of_joint = {}
    for f in list(model0.frames):
        if f.type == pin.FrameType.BODY and f.placement.isIdentity(1e-15):
            link_of_joint.setdefault(f.parentJoint, f.name)
    for key in sorted(robot.anchor_placements):
        cname, _, side_s = key.rpartition(":")
        c = next(k for k, cl in enumerate(closures) if cl.name == cname)
        cm = chain.constraint_models[c]
        side = int(side_s)
        jid = cm.joint1_id if side == 1 else cm.joint2_id
        parent_link = link_of_joint.get(jid)
        if parent_link is None:
            raise UsageError(f"export --urdf: no link carries joint {names[jid]!r} at its origin; "
                             f"anchor {key} cannot be written")
        new_link = f"{cname}_anchor{side}"
        ET.SubElement(root, "link", {"name": new_link})
        fj = ET.SubElement(root, "joint", {"name": f"{new_link}_joint", "type": "fixed"})
        ET.SubElement(fj, "parent", {"link": parent_link})
        ET.SubElement(fj, "child", {"link": new_link})
        _set_origin(fj, pin.SE3(cm.joint1_placement if side == 1 else cm.joint2_placement))
        cl = closures[c]
        closures[c] = Closure(cl.name, cl.type, new_link if side == 1 else cl.frame1,
                              new_link if side == 2 else cl.frame2, cl.components)
    root.insert(0, ET.Comment(f" Calibrated by pincal from {robot.source}; the sidecar "
                              f"{Path(urdf_name).stem}.closures.yaml holds the loops, the "
                              "actuated joints' gains and the measurement frames "))
    ET.indent(root, space="  ")
    text = '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    check_xml_safe(text, source="calibrated URDF")
    extra = dict(robot.spec.extra)
    extra.pop("calibration_parameters", None)
    if np.any(robot.gains != 1.0):
        extra["transmissions"] = {n: {"gain": float(g)} for n, g in
                                  zip(robot.actuated_joints, robot.gains)}
    if robot.instrument_T_base is not None or robot.output_T_target is not None:
        extra["measurement_frames"] = {
            "units": "m, rad",
            "instrument_T_base": None if robot.instrument_T_base is None
            else [float(v) for v in robot.instrument_T_base],
            "output_T_target": None if robot.output_T_target is None
            else [float(v) for v in robot.output_T_target]}
    home = robot.spec.home_joints
    if home is not None and np.any(robot.offsets != 0.0):
        # The home's joint values are physical: in the new joint coordinates (offsets
        # written into the origins) they are the readings times the gains.
        h = robot.home_readings * robot.gains
        home = tuple(float(v) for v in h)
    spec = robot.spec.with_changes(urdf=urdf_name, closures=tuple(closures), extra=extra,
                                   home_joints=home, robot=robot.name)
    return text, spec


def write_calibrated_urdf(robot: UrdfRobot, path: str | os.PathLike[str], *,
                          force: bool) -> list[Path]:
    """Write ``path`` (URDF) and its sidecar ``<stem>.closures.yaml``; return both paths."""
    target = check_writable(path, force=force)
    side = sidecar_path_for(target)
    check_writable(side, force=force)
    text, spec = calibrated_urdf(robot, target.name)
    atomic_write(target, text)
    write_closure_spec(side, spec)
    return [target, side]
