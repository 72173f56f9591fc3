#!/usr/bin/env python3
"""Regenerate the committed URDF of every shipped preset under urdf/.

Run after changing urdf/hexapod.urdf.xacro or a preset geometry; the test
tests/test_urdf.py::test_committed_preset_urdf_is_fresh fails until you do.
"""

from __future__ import annotations

from pathlib import Path

from pincal.mechanisms.hexapod.geometry_file import load_geometry, preset_names
from pincal.mechanisms.hexapod.urdf import write_urdf

URDF_DIR = Path(__file__).resolve().parent.parent / "urdf"


def main() -> None:
    for name in preset_names():
        urdf, side = write_urdf(load_geometry(name), URDF_DIR / f"{name}.urdf", force=True)
        print(f"wrote {urdf.relative_to(URDF_DIR.parent)} and {side.relative_to(URDF_DIR.parent)}")


if __name__ == "__main__":
    main()
