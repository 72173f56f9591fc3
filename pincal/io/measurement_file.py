"""The measurement file: readings and measured poses, one row per pose.

Columns: the readings ``s1_mm … s6_mm`` and the measured pose
``x_mm, y_mm, z_mm`` plus ``roll_deg, pitch_deg, yaw_deg`` (units by suffix).
Without orientation columns the file holds position-only measurements (a laser
tracker without orientation). An ``id`` column labels the rows in messages;
other columns pass through.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pincal.io.tables import ORIENTATION, POSITION, READINGS, read_table, write_table
from pincal.measurements import FULL_POSE, POSITION_ONLY, Measurements
from pincal.units import from_si

__all__ = ["read_measurements", "write_measurements"]


def read_measurements(path: str | os.PathLike[str]) -> Measurements:
    """Read a measurement CSV (see module docstring)."""
    t = read_table(path, required=[READINGS, POSITION], optional=[ORIENTATION])
    full = "orientation" in t.values
    poses = np.zeros((t.n_rows, 6))
    poses[:, :3] = t.values["position"]
    if full:
        poses[:, 3:] = t.values["orientation"]
    ids = t.passthrough.get("id")
    return Measurements(
        readings=t.values["readings"],
        poses=poses,
        components=FULL_POSE if full else POSITION_ONLY,
        ids=tuple(ids) if ids else (),
        source=str(path),
        passthrough=t.passthrough,
        units=dict(t.units),
    )


def write_measurements(
    path: str | os.PathLike[str],
    m: Measurements,
    *,
    length_unit: str = "mm",
    angle_unit: str = "deg",
    force: bool = True,
    comments: tuple[str, ...] = (),
) -> Path:
    """Write measurements in the format :func:`read_measurements` reads."""
    cols: list[tuple[str, object]] = []
    if "id" not in m.passthrough:
        cols.append(("id", list(m.ids)))
    cols += list(m.passthrough.items())
    cols += [(f"s{k + 1}_{length_unit}", from_si(m.readings[:, k], length_unit)) for k in range(6)]
    cols += [(f"{c}_{length_unit}", from_si(m.poses[:, k], length_unit))
             for k, c in enumerate(POSITION.columns)]
    if not m.position_only:
        cols += [(f"{c}_{angle_unit}", from_si(m.poses[:, 3 + k], angle_unit))
                 for k, c in enumerate(ORIENTATION.columns)]
    return write_table(path, cols, force=force, comments=comments)  # type: ignore[arg-type]
