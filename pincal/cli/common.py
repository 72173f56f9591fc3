"""Argument helpers shared by the subcommands."""

from __future__ import annotations

import argparse

import numpy as np

from pincal.exceptions import UsageError
from pincal.io.geometry_file import load_geometry
from pincal.io.tables import ORIENTATION, POSITION, READINGS, Table, read_table
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.units import ANGLE_UNITS, LENGTH_UNITS, from_si

__all__ = [
    "add_geometry",
    "add_output",
    "add_units",
    "parse_units",
    "geometry_arg",
    "read_poses",
    "read_readings",
    "pose_columns",
    "reading_columns",
]


def add_geometry(p: argparse.ArgumentParser, name: str = "geometry") -> None:
    p.add_argument(
        name,
        metavar=name.upper(),
        help="geometry file (pincal.hexapod/1 YAML) or preset name, e.g. seed-hexapod",
    )


def add_output(p: argparse.ArgumentParser, what: str, required: bool = True) -> None:
    p.add_argument("-o", "--output", required=required, metavar="FILE", help=f"{what} to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")


def add_units(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--units",
        metavar="LEN,ANG",
        help="output units, e.g. mm,deg or m,rad (default: the input's units)",
    )


def parse_units(text: str | None) -> tuple[str | None, str | None]:
    if text is None:
        return None, None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or parts[0] not in LENGTH_UNITS or parts[1] not in ANGLE_UNITS:
        raise UsageError(
            f"--units {text!r}: expected LENGTH,ANGLE with LENGTH in {', '.join(LENGTH_UNITS)} "
            f"and ANGLE in {', '.join(ANGLE_UNITS)} (e.g. mm,deg)"
        )
    return parts[0], parts[1]


def geometry_arg(spec: str) -> HexapodGeometry:
    return load_geometry(spec)


def read_poses(path: str) -> Table:
    return read_table(path, required=[POSITION, ORIENTATION])


def read_readings(path: str) -> Table:
    return read_table(path, required=[READINGS])


def pose_columns(poses: np.ndarray, length_unit: str, angle_unit: str) -> list[tuple[str, np.ndarray]]:
    cols = []
    for k, c in enumerate(POSITION.columns):
        cols.append((f"{c}_{length_unit}", from_si(poses[:, k], length_unit)))
    for k, c in enumerate(ORIENTATION.columns):
        cols.append((f"{c}_{angle_unit}", from_si(poses[:, 3 + k], angle_unit)))
    return cols


def reading_columns(readings: np.ndarray, length_unit: str) -> list[tuple[str, np.ndarray]]:
    return [
        (f"{c}_{length_unit}", from_si(readings[:, k], length_unit))
        for k, c in enumerate(READINGS.columns)
    ]
