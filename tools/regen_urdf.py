#!/usr/bin/env python3
"""Regenerate the committed URDF of every shipped preset under urdf/.

Run after changing urdf/hexapod.urdf.xacro, a preset geometry or a builder in
pincal/mechanisms/urdf/builders.py; the tests test_urdf.py::test_committed_preset_urdf_is_fresh
and test_mechanisms.py::test_committed_builder_urdf_is_fresh fail until you do.
"""

from __future__ import annotations

from pathlib import Path

from pincal.io.atomic import atomic_write
from pincal.io.closures_file import write_closure_spec
from pincal.mechanisms.hexapod.geometry_file import load_geometry, preset_names
from pincal.mechanisms.hexapod.urdf import write_urdf
from pincal.mechanisms.urdf.builders import BUILDERS

URDF_DIR = Path(__file__).resolve().parent.parent / "urdf"


def main() -> None:
    for name in preset_names():
        urdf, side = write_urdf(load_geometry(name), URDF_DIR / f"{name}.urdf", force=True)
        print(f"wrote {urdf.relative_to(URDF_DIR.parent)} and {side.relative_to(URDF_DIR.parent)}")
    for name, build in BUILDERS.items():
        xml, spec = build()
        atomic_write(URDF_DIR / f"{name}.urdf", xml)
        write_closure_spec(URDF_DIR / f"{name}.closures.yaml", spec)
        print(f"wrote urdf/{name}.urdf and urdf/{name}.closures.yaml")


if __name__ == "__main__":
    main()
