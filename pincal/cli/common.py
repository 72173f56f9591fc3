"""Argument helpers shared by the subcommands (light: the numerics are imported in ``run``)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from pincal.exceptions import UsageError

if TYPE_CHECKING:
    import numpy as np

    from pincal.calibration import Calibration
    from pincal.io.tables import Table

__all__ = [
    "add_geometry",
    "add_output",
    "add_units",
    "add_frame",
    "add_session",
    "kinematics_robot",
    "frames_or_error",
    "parse_units",
    "parse_frames",
    "geometry_arg",
    "calibration_arg",
    "calibration_or_geometry",
    "read_poses",
    "read_readings",
    "pose_columns",
    "reading_columns",
    "is_urdf_robot",
    "CALIBRATION_HELP",
]

#: How every command that takes a calibration describes the argument.
CALIBRATION_HELP = ("a calibration: the folder `pincal calibrate -o DIR` wrote, or its "
                    "calibrated.yaml or calibration.json")


def parse_frames(text: str | None) -> tuple[str, ...]:
    """``--unknown-frames instrument,target``: the frame names, each one of
    :data:`pincal.choices.FRAME_CHOICES` (a usage error names the valid ones)."""
    from pincal.choices import FRAME_CHOICES

    if not text:
        return ()
    frames = tuple(f.strip() for f in text.split(",") if f.strip())
    bad = [f for f in frames if f not in FRAME_CHOICES]
    if bad:
        raise UsageError(f"--unknown-frames: unknown {', '.join(map(repr, bad))}; valid: "
                         f"{', '.join(FRAME_CHOICES)}")
    return frames


#: What the running command is working on, for the out-of-memory message.
WORKLOAD: dict[str, Any] = {}


def note_rows(n: int, source: str) -> None:
    """Record that the command works on ``n`` rows of ``source`` (named if memory runs out)."""
    WORKLOAD.update(rows=int(n), source=str(source))


def note_input(path: str) -> None:
    """Record the file being read (named, with its size, if memory runs out reading it)."""
    import os

    try:
        size = os.path.getsize(path)
    except OSError:
        size = None
    WORKLOAD.clear()
    WORKLOAD.update(source=str(path), bytes=size)


def out_of_memory_message() -> str:
    """One line for a MemoryError: how many rows, and what to do."""
    rows, source, size = WORKLOAD.get("rows"), WORKLOAD.get("source"), WORKLOAD.get("bytes")
    if rows is not None:
        what = f" while working on {rows:,} rows of {source}"
    elif source is not None:
        what = f" while reading {source}" + (f" ({size / 1e6:.0f} MB)" if size else "")
    else:
        what = ""
    return (f"out of memory{what}; nothing was written. Split the input into smaller files "
            "(each command works row by row, so the parts give the same results), or run "
            "where more memory is free")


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


def add_frame(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--frame", choices=("base", "instrument"), default="base",
        help=f"{what} are platform poses in the base frame (default), or instrument readings of "
             "the target (the geometry's measurement_frames, e.g. from a calibration with "
             "--unknown-frames)",
    )


def frames_or_error(geometry: Any) -> tuple[np.ndarray, np.ndarray]:
    """The geometry's measurement frames (identity where absent), or a UsageError if none."""
    import numpy as np

    if geometry.instrument_T_base is None and geometry.output_T_target is None:
        raise UsageError(f"--frame instrument: geometry {geometry.name!r} has no measurement_frames "
                         "(calibrate with --unknown-frames to identify them)")
    I = np.zeros(6) if geometry.instrument_T_base is None else geometry.instrument_T_base
    T = np.zeros(6) if geometry.output_T_target is None else geometry.output_T_target
    return I, T


def parse_units(text: str | None) -> tuple[str | None, str | None]:
    from pincal.units import ANGLE_UNITS, LENGTH_UNITS

    if text is None:
        return None, None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or parts[0] not in LENGTH_UNITS or parts[1] not in ANGLE_UNITS:
        raise UsageError(
            f"--units {text!r}: expected LENGTH,ANGLE with LENGTH in {', '.join(LENGTH_UNITS)} "
            f"and ANGLE in {', '.join(ANGLE_UNITS)} (e.g. mm,deg)"
        )
    return parts[0], parts[1]


def geometry_arg(spec: str) -> Any:
    """The robot of a GEOMETRY argument (a file path or a preset name). The missing
    calibrated.yaml of a calibration that wrote no geometry is refused with its reason."""
    from pathlib import Path

    from pincal.workflow import load_geometry

    p = Path(spec)
    if p.suffix == ".yaml" and not p.exists():
        # Only here: the calibration record imports the identification code (scipy), which
        # commands given a preset or an existing geometry file do not need (~0.3 s).
        from pincal.calibration import CALIBRATED_FILE, RECORD_FILE, Calibration

        if p.name == CALIBRATED_FILE and p.with_name(RECORD_FILE).is_file():
            return Calibration.read(p).require_geometry(f"a GEOMETRY argument ({p})")
    return load_geometry(spec)


def calibration_arg(spec: str) -> Calibration:
    """The calibration of a CALIBRATION argument (folder, calibration.json or calibrated.yaml)."""
    from pincal.calibration import Calibration

    return Calibration.read(spec)


def calibration_or_geometry(spec: str, action: str = "this command") -> tuple[Calibration | None, Any]:
    """``(calibration, calibrated robot)`` for a calibration folder or its files, or
    ``(None, robot)`` for a plain geometry file or preset (no calibration record beside it).
    A calibration without a geometry (a seed60 one whose geometry was not written) is
    refused with the reason, naming ``action``."""
    from pathlib import Path

    # The file names, not the record's module: importing it costs a preset ~0.3 s.
    RECORD_FILE, CALIBRATED_FILE = "calibration.json", "calibrated.yaml"
    p = Path(spec)
    beside = p.with_name(RECORD_FILE).is_file()
    if p.is_dir() or p.name == RECORD_FILE or (p.is_file() and beside) \
            or (p.name == CALIBRATED_FILE and beside):
        from pincal.calibration import Calibration

        cal = Calibration.read(p)
        return cal, cal.require_geometry(action)
    return None, geometry_arg(spec)


def add_session(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--session", metavar="NAME",
        help=f"GEOMETRY is a calibration of several measurement sessions, and {what} are "
             "instrument readings of the target in session NAME's instrument frame (implies "
             "--frame instrument; default: platform poses in the base frame)")


def kinematics_robot(spec: str, frame: str, session: str | None,
                     action: str) -> tuple[Any, str, str]:
    """``(robot, frame, where)`` for fk/ik: the robot of a GEOMETRY argument (a geometry
    file, a preset, or a calibration folder or its files), the frame the poses are in
    (``"base"`` or ``"instrument"``) and a phrase saying which, for the output line.

    ``--session NAME`` picks one session's instrument frame of a multi-session calibration
    (its record's ``frames.by_session``); an unknown name, a GEOMETRY without sessions, or
    ``--frame instrument`` on a multi-session calibration without ``--session`` (which of
    its instrument frames?) is a :class:`UsageError` naming the valid sessions."""
    cal, robot = calibration_or_geometry(spec, action)
    by_session = dict(cal.frames.by_session) if cal is not None else {}
    names = ", ".join(map(repr, by_session))
    if session is not None:
        if not by_session:
            raise UsageError(
                f"--session {session!r}: {spec} is not a calibration of several measurement "
                "sessions (only those have one instrument frame per session); give "
                "--frame instrument for its one instrument frame")
        if session not in by_session:
            raise UsageError(f"--session {session!r}: {spec} has no such measurement session; "
                             f"valid: {names}")
        import numpy as np

        robot = robot.replace(instrument_T_base=np.asarray(by_session[session], dtype=float))
        return robot, "instrument", f"in session {session!r}'s instrument frame"
    if frame == "instrument":
        if len(by_session) > 1:
            raise UsageError(
                f"--frame instrument: {spec} is a calibration of {len(by_session)} measurement "
                f"sessions, each with its own instrument frame; say which with --session NAME "
                f"(valid: {names})")
        return robot, frame, "in the instrument frame"
    where = "in the base frame"
    if by_session:
        where += (f" (for one measurement session's instrument frame give --session NAME, "
                  f"one of {names})")
    return robot, frame, where


def read_poses(path: str) -> Table:
    from pincal.io.tables import ORIENTATION, POSITION, read_table

    note_input(path)
    t = read_table(path, required=[POSITION, ORIENTATION])
    note_rows(t.n_rows, path)
    return t


def is_urdf_robot(robot: Any) -> bool:
    """A robot read from a URDF and its sidecar (one reading column per actuated joint)."""
    return getattr(robot, "mechanism", "") == "urdf"


def read_readings(path: str, geometry: Any = None) -> Table:
    """Readings in a length unit, or in the geometry's actuator unit (``s1_rev``); for a URDF
    robot, one column per actuated joint with its unit (``elbow_joint_deg``). The table's
    ``values["readings"]`` is (N, k) in SI."""
    import numpy as np

    from pincal.exceptions import InputError
    from pincal.io.tables import POSITION, read_table, readings_group

    if geometry is not None and is_urdf_robot(geometry):
        from pincal.io.measurement_file import joint_groups
        from pincal.io.tables import ORIENTATION, POSITION

        groups = joint_groups(list(zip(geometry.actuated_joints, geometry.joint_units)))
        # A plan's file also carries the nominal poses: allowed, not used.
        t = read_table(path, required=groups, optional=[POSITION, ORIENTATION])
        t.values["readings"] = np.column_stack([t.values[g.name][:, 0] for g in groups])
        return t
    unit = "m" if geometry is None else geometry.reading_unit_si
    note_input(path)
    try:
        t = read_table(path, required=[readings_group(unit)])
        note_rows(t.n_rows, path)
        return t
    except InputError as err:
        # A measurement file (readings and measured poses) given where readings go.
        try:
            read_table(path, required=[readings_group(unit), POSITION],
                       optional=_orientations())
        except InputError:
            raise err from None
        raise InputError("holds measured poses as well as readings: this command writes the "
                         "poses the readings give, so give a file with the readings (and any "
                         "other columns) only; to compare measured and predicted poses use "
                         "`pincal validate`", source=str(path)) from None


def _orientations() -> list[Any]:
    from pincal.io.tables import ORIENTATION, QUATERNION, ROTATION_MATRIX, ROTATION_VECTOR

    return [ORIENTATION, QUATERNION, ROTATION_MATRIX, ROTATION_VECTOR]


def pose_columns(poses: np.ndarray, length_unit: str, angle_unit: str) -> list[tuple[str, np.ndarray]]:
    from pincal.io.tables import ORIENTATION, POSITION
    from pincal.units import from_si

    cols = []
    for k, c in enumerate(POSITION.columns):
        cols.append((f"{c}_{length_unit}", from_si(poses[:, k], length_unit)))
    for k, c in enumerate(ORIENTATION.columns):
        cols.append((f"{c}_{angle_unit}", from_si(poses[:, 3 + k], angle_unit)))
    return cols


def reading_columns(readings: np.ndarray, length_unit: str,
                    geometry: Any = None, angle_unit: str = "deg") -> list[tuple[str, np.ndarray]]:
    """Reading columns: in ``length_unit`` for length readings, else in the actuator unit;
    a URDF robot's one per actuated joint (angles in ``angle_unit``)."""
    import numpy as np

    from pincal.io.tables import READINGS
    from pincal.units import from_si

    if geometry is not None and is_urdf_robot(geometry):
        return [(f"{n}_{length_unit if u == 'm' else angle_unit}",
                 from_si(readings[:, k], length_unit if u == "m" else angle_unit))
                for k, (n, u) in enumerate(zip(geometry.actuated_joints, geometry.joint_units))]
    if geometry is not None and not geometry.readings_are_lengths:
        u = geometry.reading_unit
        return [(f"{c}_{u}", np.asarray(readings[:, k], dtype=float))
                for k, c in enumerate(READINGS.columns)]
    return [
        (f"{c}_{length_unit}", from_si(readings[:, k], length_unit))
        for k, c in enumerate(READINGS.columns)
    ]
