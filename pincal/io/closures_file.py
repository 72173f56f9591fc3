"""The closure sidecar file (``robot.closures.yaml``) and a URDF with its sidecar.

The sidecar's content is a :class:`~pincal.model.closures.ClosureSpec`; this
module reads and writes it (safe YAML, atomic writes) and loads a URDF file
with its sidecar into a :class:`~pincal.model.closed_chain.ClosedChainModel`
after checking the XML (no DTD, no entities).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from pincal.exceptions import InputError
from pincal.io.atomic import atomic_write
from pincal.io.xml_safe import read_xml_text
from pincal.io.yaml_safe import dump_yaml, load_yaml_file
from pincal.model.closures import ClosureSpec, closure_spec_from_dict

if TYPE_CHECKING:
    from pincal.model.closed_chain import ClosedChainModel

__all__ = ["sidecar_path_for", "read_closure_spec", "write_closure_spec", "load_closed_chain"]


def sidecar_path_for(urdf_path: str | os.PathLike[str]) -> Path:
    """``robot.urdf`` -> ``robot.closures.yaml`` in the same folder."""
    p = Path(urdf_path)
    return p.with_name(p.stem + ".closures.yaml")


def read_closure_spec(path: str | os.PathLike[str]) -> ClosureSpec:
    """Read a closure sidecar file."""
    return closure_spec_from_dict(load_yaml_file(path), source=str(path))


def write_closure_spec(path: str | os.PathLike[str], spec: ClosureSpec) -> Path:
    """Write a closure sidecar file atomically."""
    return atomic_write(path, dump_yaml(spec.to_dict()))


def load_closed_chain(urdf_path: str | os.PathLike[str],
                      sidecar_path: str | os.PathLike[str] | None = None) -> ClosedChainModel:
    """Load ``robot.urdf`` and its sidecar (default ``robot.closures.yaml`` beside it)."""
    from pincal.model.closed_chain import ClosedChainModel

    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        raise InputError("URDF file not found", source=str(urdf_path))
    side = Path(sidecar_path) if sidecar_path else sidecar_path_for(urdf_path)
    if not side.is_file():
        raise InputError(
            f"closure sidecar not found (expected {side.name} next to the URDF)",
            source=str(urdf_path),
        )
    spec = read_closure_spec(side)
    return ClosedChainModel.from_xml(read_xml_text(urdf_path), spec, source=str(urdf_path))
