"""The closure sidecar file (``robot.closures.yaml``) and a URDF with its sidecar.

The sidecar's content is a :class:`~pincal.model.closures.ClosureSpec`; this
module reads and writes it (safe YAML, atomic writes) and finds the files of a
description, whichever way it is given:

* ``robot.urdf`` -- the sidecar ``robot.closures.yaml`` beside it (or, for a
  Gepetto model, ``robot.yaml``);
* ``robot.closures.yaml`` -- the URDF its ``urdf:`` key names, beside it, or
  ``example-robot-data:<path>`` for a URDF of the PyPI package
  example-robot-data (its files under ``share/example-robot-data``);
* a Gepetto example-parallel-robots model: its folder, or its ``robot.yaml``
  (``closed_loop``, ``type``, ``name_mot``) with ``robot.urdf`` beside it.

Every URDF is checked (no DTD, no entities) before Pinocchio reads it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pincal.exceptions import InputError, MissingFileError
from pincal.io.atomic import atomic_write
from pincal.io.xml_safe import read_xml_text
from pincal.io.yaml_safe import dump_yaml, load_yaml_file
from pincal.model.closures import ClosureSpec, closure_spec_from_dict, is_gepetto_yaml

if TYPE_CHECKING:
    from pincal.model.closed_chain import ClosedChainModel

__all__ = ["sidecar_path_for", "read_closure_spec", "write_closure_spec", "load_closed_chain",
           "Description", "read_description", "example_robot_data_path", "ERD_PREFIX"]

#: A sidecar's ``urdf:`` starting with this names a file of the example-robot-data package.
ERD_PREFIX = "example-robot-data:"


@dataclass(frozen=True)
class Description:
    """A mechanism's files, read: the URDF text and the sidecar's content."""

    urdf_xml: str
    spec: ClosureSpec
    urdf_path: str
    sidecar_path: str


def sidecar_path_for(urdf_path: str | os.PathLike[str]) -> Path:
    """``robot.urdf`` -> ``robot.closures.yaml`` in the same folder."""
    p = Path(urdf_path)
    return p.with_name(p.stem + ".closures.yaml")


def read_closure_spec(path: str | os.PathLike[str], *, measured_frame: str = "") -> ClosureSpec:
    """Read a closure sidecar file (``pincal.closures/2`` or ``/1``, or a Gepetto
    ``robot.yaml``; ``measured_frame`` for a Gepetto file, which names none)."""
    p = Path(path)
    return closure_spec_from_dict(load_yaml_file(p), source=str(p), urdf="robot.urdf",
                                  measured_frame=measured_frame)


def write_closure_spec(path: str | os.PathLike[str], spec: ClosureSpec) -> Path:
    """Write a closure sidecar file atomically (schema ``pincal.closures/2``)."""
    return atomic_write(path, dump_yaml(spec.to_dict()))


def example_robot_data_path(relative: str, *, source: str = "<sidecar>") -> Path:
    """A file of the example-robot-data package (``robots/ur_description/urdf/ur5_robot.urdf``)."""
    from importlib import metadata

    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise InputError(f"{ERD_PREFIX}{relative}: the robot's URDF comes from the Python package "
                         "example-robot-data, which is not installed; pip install "
                         "'pincal[robots]' (or example-robot-data)", source=source) from None
    for f in dist.files or ():
        s = str(f).replace("\\", "/")
        if s.endswith("share/example-robot-data/" + relative):
            return Path(str(dist.locate_file(f)))
    raise InputError(f"{ERD_PREFIX}{relative}: example-robot-data {dist.version} has no such file",
                     source=source)


def _is_yaml(p: Path) -> bool:
    return p.suffix.lower() in (".yaml", ".yml")


def read_description(path: str | os.PathLike[str], *, measured_frame: str = "") -> Description:
    """The URDF and sidecar of a mechanism given by its URDF, its sidecar, a Gepetto
    model's folder or ``robot.yaml`` (module docstring). ``measured_frame`` overrides the
    sidecar's (and names the frame for a Gepetto model, whose files name none: the last
    frame of the tree is used by default)."""
    p = Path(path)
    if p.is_dir():
        if (p / "robot.urdf").is_file() and (p / "robot.yaml").is_file():
            p = p / "robot.yaml"
        else:
            raise InputError("a folder: expected a Gepetto model folder (robot.urdf and "
                             "robot.yaml), or give the URDF or its .closures.yaml",
                             source=str(p))
    if not p.is_file():
        raise MissingFileError(source=str(p))
    if _is_yaml(p):
        side = p
        data = load_yaml_file(side)
        if is_gepetto_yaml(data):
            urdf = side.with_name("robot.urdf") if side.name == "robot.yaml" else \
                side.with_suffix(".urdf")
        else:
            spec0 = closure_spec_from_dict(data, source=str(side))
            if not spec0.urdf:
                raise InputError("urdf: the sidecar does not name its URDF", source=str(side))
            urdf = (example_robot_data_path(spec0.urdf[len(ERD_PREFIX):], source=str(side))
                    if spec0.urdf.startswith(ERD_PREFIX) else side.parent / spec0.urdf)
    else:
        urdf = p
        side = sidecar_path_for(p)
        if not side.is_file() and p.with_name("robot.yaml").is_file() and p.name == "robot.urdf":
            side = p.with_name("robot.yaml")
        if not side.is_file():
            raise InputError(f"closure sidecar not found (expected {side.name} next to the URDF; "
                             "a serial arm's sidecar names its measured_frame and actuated_joints "
                             "with closures: [])", source=str(p))
        data = load_yaml_file(side)
    if not urdf.is_file():
        raise InputError(f"the URDF {urdf.name} named by the sidecar is not there",
                         source=str(side))
    xml = read_xml_text(urdf)
    spec = closure_spec_from_dict(data, source=str(side), urdf=urdf.name,
                                  measured_frame=measured_frame)
    if measured_frame:
        spec = spec.with_changes(measured_frame=measured_frame)
    if not spec.output_frame:
        spec = spec.with_changes(measured_frame=_last_frame(xml, str(urdf)))
    if not spec.robot:
        spec = spec.with_changes(robot=urdf.parent.name if urdf.name == "robot.urdf"
                                 else urdf.stem)
    return Description(xml, spec, str(urdf), str(side))


def _last_frame(xml: str, source: str) -> str:
    """The deepest link of the tree (a Gepetto model's default measured frame)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)  # noqa: S314 - text passed check_xml_safe (no DTD/entities)
    parent_of = {j.find("child").get("link"): j.find("parent").get("link")  # type: ignore[union-attr]
                 for j in root.iter("joint")}

    def depth(link: str) -> int:
        d = 0
        while link in parent_of:
            link, d = parent_of[link], d + 1
        return d

    links = [link.get("name") for link in root.iter("link")]
    if not links:
        raise InputError("the URDF has no links", source=source)
    return max(links, key=lambda n: (depth(n or ""), -links.index(n)))  # type: ignore[return-value]


def load_closed_chain(urdf_path: str | os.PathLike[str],
                      sidecar_path: str | os.PathLike[str] | None = None,
                      **kw: Any) -> ClosedChainModel:
    """Load ``robot.urdf`` and its sidecar (default ``robot.closures.yaml`` beside it), or
    any description :func:`read_description` accepts."""
    from pincal.model.closed_chain import ClosedChainModel

    if sidecar_path is not None:
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise MissingFileError("URDF file not found", source=str(urdf_path))
        spec = read_closure_spec(sidecar_path, **kw)
        return ClosedChainModel.from_xml(read_xml_text(urdf_path), spec, source=str(urdf_path))
    d = read_description(urdf_path, **kw)
    return ClosedChainModel.from_xml(d.urdf_xml, d.spec, source=d.urdf_path)
