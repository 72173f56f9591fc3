"""The URDF robots pincal ships (``urdf/``, installed as ``pincal.urdf``), by name.

``6-rus``, ``6-pus``, ``delta`` and ``five-bar`` are closed chains generated from
their parameters (:mod:`pincal.mechanisms.urdf.builders`, ``tools/regen_urdf.py``);
``ur5`` and ``panda`` are sidecars for the serial arms of the PyPI package
example-robot-data (``pip install 'pincal[robots]'``); ``seed-hexapod.urdf`` is the
hexapod's generated URDF, read through the generic path.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["preset_path", "urdf_preset_names", "URDF_DIR_PACKAGE"]

URDF_DIR_PACKAGE = "pincal.urdf"


def _folder() -> Path:
    # pincal.urdf is a namespace package (a folder of data): join a name, then convert.
    return Path(str(resources.files(URDF_DIR_PACKAGE) / "hexapod.urdf.xacro")).parent


def urdf_preset_names() -> list[str]:
    """Names of the shipped sidecars (``<name>.closures.yaml``)."""
    return sorted(p.name[: -len(".closures.yaml")] for p in _folder().glob("*.closures.yaml"))


def preset_path(spec: str) -> Path | None:
    """The shipped sidecar of a preset name (``delta``, ``ur5``; ``seed-hexapod.urdf`` for a
    shipped URDF), or ``None`` when ``spec`` names no preset or is an existing file."""
    if Path(spec).exists() or "/" in spec or "\\" in spec:
        return None
    folder = _folder()
    name = spec[: -len(".urdf")] if spec.endswith(".urdf") else spec
    side = folder / f"{name}.closures.yaml"
    if side.is_file() and (spec.endswith(".urdf") or not _is_hexapod_preset(name)):
        return side
    return None


def _is_hexapod_preset(name: str) -> bool:
    """A name the hexapod mechanism owns (its presets' URDF sidecars are shipped too)."""
    from pincal.io.yaml_safe import load_yaml_file

    data = load_yaml_file(_folder() / f"{name}.closures.yaml")
    return isinstance(data, dict) and (data.get("mechanism") or {}).get("type") == "hexapod"
