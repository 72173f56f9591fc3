"""The measurement file: readings and measured poses, one row per pose.

Columns:

* the readings ``s1_<unit> … s6_<unit>``: a length unit (``s1_mm``), or the
  unit the geometry's ``actuators:`` block declares (``s1_rev``, ``s1_count``);
* the measured position ``x_<unit>, y_<unit>, z_<unit>``;
* the measured orientation as one of
  - RPY angles ``roll_<unit>, pitch_<unit>, yaw_<unit>`` (R = Rz Ry Rx),
  - a unit quaternion ``qw, qx, qy, qz`` -- the column names say which
    component is which, so scalar-first and scalar-last files both read
    correctly and nothing is guessed; ``q`` and ``-q`` are the same rotation,
  - a rotation matrix ``r11 … r33`` (row-major; ``R`` maps target coordinates
    to instrument coordinates),
  - a rotation vector ``rx_<unit>, ry_<unit>, rz_<unit>`` (axis times angle, the
    convention of most trackers and robot controllers that write ``rx, ry, rz``),
  or no orientation columns at all (position-only data, e.g. a laser tracker
  without orientation).

An ``id`` column labels the rows in messages; a ``session`` column says which
measurement session a row belongs to (the instrument may have been moved between
sessions: each gets its own instrument frame when that frame is identified);
other columns pass through.
Quaternions must have unit norm to 1e-6 and matrices must be rotations to
1e-6 (orthonormal, determinant +1): anything else is an error naming the row.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pincal.exceptions import InputError
from pincal.io.tables import (
    ORIENTATION,
    POSITION,
    QUATERNION,
    ROTATION_MATRIX,
    ROTATION_VECTOR,
    ColumnGroup,
    read_table,
    readings_group,
    write_table,
)
from pincal.measurements import FULL_POSE, POSITION_ONLY, Measurements
from pincal.rotations import matrix_to_rpy
from pincal.units import ANGLE_UNITS, LENGTH_UNITS, from_si

__all__ = ["read_measurements", "write_measurements", "quaternion_to_matrix"]

_UNIT_TOL = 1e-6


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) given as [w, x, y, z]."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def _orientation_from_quaternions(q: np.ndarray, source: str) -> np.ndarray:
    norm = np.linalg.norm(q, axis=1)
    bad = np.nonzero(np.abs(norm - 1.0) > _UNIT_TOL)[0]
    if bad.size:
        k = int(bad[0])
        raise InputError(f"quaternion (qw, qx, qy, qz) = {q[k].tolist()} has norm {norm[k]:.9g}, "
                         f"not 1 (within {_UNIT_TOL:g}); give unit quaternions", source=source,
                         row=k + 1)
    return matrix_to_rpy(quaternion_to_matrix(q / norm[:, None]))


def _orientation_from_matrices(m: np.ndarray, source: str) -> np.ndarray:
    R = m.reshape(-1, 3, 3)
    err = np.max(np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)), axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.nonzero((err > _UNIT_TOL) | (det < 0))[0]
    if bad.size:
        k = int(bad[0])
        raise InputError(f"r11..r33 is not a rotation matrix (orthonormality error {err[k]:.3g}, "
                         f"determinant {det[k]:.6g}); give a proper rotation", source=source,
                         row=k + 1)
    return matrix_to_rpy(R)


def _in_blocks(convert: Any, values: np.ndarray, source: str) -> np.ndarray:
    """``convert`` over row blocks (bounded memory); an error names the row in the file."""
    from pincal._chunks import row_blocks

    out = np.empty((len(values), 3))
    for s in row_blocks(len(values)):
        try:
            out[s] = convert(values[s], source)
        except InputError as err:
            if err.row is None:
                raise
            raise InputError(err.detail, source=err.source, row=err.row + s.start,
                             column=err.column) from None
    return out


def joint_groups(joints: Sequence[tuple[str, str]]) -> list[ColumnGroup]:
    """One column group per actuated joint ``(name, SI unit)``: ``<name>_<unit>`` with an
    angle unit for a revolute joint (``rad``), a length unit for a prismatic one (``m``)."""
    return [ColumnGroup(f"joint:{name}", (name,), "length" if unit == "m" else "angle")
            for name, unit in joints]


def read_measurements(path: str | os.PathLike[str], *, reading_unit: str = "m",
                      geometry: Any = None,
                      joints: Sequence[tuple[str, str]] | None = None) -> Measurements:
    """Read a measurement CSV (see module docstring).

    ``reading_unit`` (or ``geometry.reading_unit``) says what the readings are:
    a length (any length-unit suffix is accepted) or an actuator unit such as
    ``rev``, which the columns must then carry. ``joints`` instead names one reading
    column per actuated joint, ``(name, "rad" | "m")``: ``shoulder_pan_joint_deg``,
    ``leg1_prismatic_mm`` (each column its own unit).
    """
    if geometry is not None:
        reading_unit = geometry.reading_unit_si
    src = str(path)
    reading_groups = [readings_group(reading_unit)] if joints is None else joint_groups(joints)
    t = read_table(path, required=[*reading_groups, POSITION],
                   optional=[ORIENTATION, QUATERNION, ROTATION_MATRIX, ROTATION_VECTOR])
    if joints is not None:
        t.values["readings"] = np.column_stack([t.values[g.name][:, 0] for g in reading_groups])
        t.units["readings"] = ",".join(t.units[g.name] for g in reading_groups)
    angled = [c for c in t.passthrough if "_" in c and c.rsplit("_", 1)[1] in ANGLE_UNITS]
    if angled:
        raise InputError(
            f"column{'s' if len(angled) > 1 else ''} {', '.join(angled)}: an angle that is no "
            "orientation pincal knows (it would be ignored, turning the calibration into a "
            "position-only one); orientation columns are roll_<unit>, pitch_<unit>, "
            "yaw_<unit> (R = Rz Ry Rx), rx_<unit>, ry_<unit>, rz_<unit> (a rotation vector), "
            "qw, qx, qy, qz (a unit quaternion) or r11 ... r33 (a rotation matrix); rename the "
            "columns, or drop the unit suffix of a column that is only a note", source=src)
    present = [g for g in ("orientation", "quaternion", "rotation_matrix", "rotation_vector")
               if g in t.values]
    if len(present) > 1:
        raise InputError(f"orientation given twice ({' and '.join(present)} columns); keep one",
                         source=src)
    poses = np.zeros((t.n_rows, 6))
    poses[:, :3] = t.values["position"]
    if present == ["orientation"]:
        poses[:, 3:] = t.values["orientation"]
    elif present == ["quaternion"]:
        poses[:, 3:] = _in_blocks(_orientation_from_quaternions, t.values["quaternion"], src)
    elif present == ["rotation_matrix"]:
        poses[:, 3:] = _in_blocks(_orientation_from_matrices, t.values["rotation_matrix"], src)
    elif present == ["rotation_vector"]:
        from pincal.rotations import so3_exp

        poses[:, 3:] = matrix_to_rpy(so3_exp(t.values["rotation_vector"]))
    units = dict(t.units)
    units["orientation_format"] = present[0] if present else "none"
    ids = t.passthrough.get("id")
    sessions = t.passthrough.get("session")
    if sessions is not None:
        blank = [k + 1 for k, v in enumerate(sessions) if not v.strip()]
        if blank:
            raise InputError("empty session label; give every row a session (or drop the "
                             "column)", source=src, row=blank[0], column="session")
    return Measurements(
        readings=t.values["readings"],
        poses=poses,
        components=FULL_POSE if present else POSITION_ONLY,
        ids=tuple(ids) if ids else (),
        source=src,
        passthrough=t.passthrough,
        units=units,
        checksum=t.checksum,
        sessions=tuple(v.strip() for v in sessions) if sessions is not None else (),
    )


def write_measurements(
    path: str | os.PathLike[str],
    m: Measurements,
    *,
    length_unit: str = "mm",
    angle_unit: str = "deg",
    reading_unit: str | None = None,
    force: bool = True,
    comments: tuple[str, ...] = (),
    joints: Sequence[tuple[str, str]] | None = None,
) -> Path:
    """Write measurements in the format :func:`read_measurements` reads.

    Readings are written in ``length_unit`` unless ``reading_unit`` names an
    actuator unit (``rev``), in which case they are written as they are; with
    ``joints`` (``(name, "rad" | "m")`` per actuated joint), one column per joint,
    angles in ``angle_unit`` and lengths in ``length_unit``.
    """
    # The ids and sessions are the measurements' own (a file's id and session columns,
    # or what combining files made of them), not the columns as they were read.
    cols: list[tuple[str, object]] = [("id", list(m.ids))]
    if m.session_names != ("",):
        cols.append(("session", list(m.sessions)))
    cols += [(k, v) for k, v in m.passthrough.items() if k not in ("id", "session")]
    if joints is not None:
        for k, (name, unit) in enumerate(joints):
            u = length_unit if unit == "m" else angle_unit
            cols.append((f"{name}_{u}", from_si(m.readings[:, k], u)))
    elif reading_unit is None or reading_unit in LENGTH_UNITS or reading_unit == "m":
        ru = length_unit if reading_unit is None or reading_unit == "m" else reading_unit
        cols += [(f"s{k + 1}_{ru}", from_si(m.readings[:, k], ru)) for k in range(6)]
    else:
        cols += [(f"s{k + 1}_{reading_unit}", np.asarray(m.readings[:, k], dtype=float))
                 for k in range(6)]
    cols += [(f"{c}_{length_unit}", from_si(m.poses[:, k], length_unit))
             for k, c in enumerate(POSITION.columns)]
    if not m.position_only:
        cols += [(f"{c}_{angle_unit}", from_si(m.poses[:, 3 + k], angle_unit))
                 for k, c in enumerate(ORIENTATION.columns)]
    return write_table(path, cols, force=force, comments=comments)  # type: ignore[arg-type]
