"""``pincal check``: does pincal accept this file, and what is in it?"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pincal.exceptions import InputError, MissingFileError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="validate a geometry, URDF, closure sidecar or CSV file and summarise it",
        description=(
            "Read FILE as pincal would and report what it holds, or the first problem (naming "
            "the key, row or column). A calibration folder (or its calibration.json) is read "
            "through its record. Geometry and closure files are YAML (.yaml/.yml); URDFs "
            "are read with their .closures.yaml sidecar; CSV files are recognised by their "
            "columns (poses, readings, measurements). --geometry gives the geometry whose "
            "actuator unit readings use; with a measurement file it also names the poses "
            "`pincal calibrate` would flag as gross errors (its own screen: a least-squares "
            "fit with --unknown-frames and --gains as given)."
        ),
    )
    p.add_argument("file", metavar="FILE", help="a file, or a calibration folder")
    p.add_argument("--geometry", metavar="GEOMETRY",
                   help="geometry for reading units (CSV files); with a measurement file, also "
                        "check that its poses are what its readings give on this geometry "
                        "(units, gains, frames) as `pincal calibrate` does before fitting")
    p.add_argument("--unknown-frames", metavar="instrument,target",
                   help="the frames the calibration will identify (as for pincal calibrate: "
                        "instrument, target or both, comma-separated)")
    p.add_argument("--gains", action="store_true",
                   help="the calibration will identify the actuator gains (as for pincal "
                        "calibrate): the screen for gross errors fits them too")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pincal.cli.common import parse_frames

    frames = parse_frames(args.unknown_frames)
    path = Path(args.file)
    if path.is_dir() or path.name == "calibration.json":
        from pincal.calibration import Calibration

        cal = Calibration.read(path)
        what = (f"of {cal.calibrated.name!r}" if cal.has_geometry
                else f"(no geometry: {cal.no_geometry_reason})")
        print(f"{path}: calibration {what} ({cal.mechanism}), fitted to "
              f"{len(cal.fit_ids)} of {len(cal.measurements)} measurements from "
              f"{cal.measurements.source}")
        print(cal.summary())
        return 0
    if not path.exists():
        raise MissingFileError(source=str(path))
    if not path.is_file():
        raise InputError("is not a file or a calibration folder", source=str(path))
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        from pincal.io.yaml_safe import load_yaml_file

        data = load_yaml_file(path)
        schema = data.get("schema") if isinstance(data, dict) else None
        if str(schema).startswith(("pincal.closures/", "pincal.robot/")) or (
                isinstance(data, dict) and "closed_loop" in data and schema is None):
            from pincal.workflow import load_geometry

            robot = load_geometry(path)  # the URDF it names too, assembled at home
            spec = robot.spec
            print(f"{path}: {'robot file' if str(schema).startswith('pincal.robot/') else 'sidecar'}"
                  f" for {spec.robot!r} ({spec.source_format}): {len(spec.closures)} closures "
                  f"({', '.join(c.type for c in spec.closures) or 'a serial arm'}), "
                  f"{len(spec.actuated_joints)} actuated joints, measured frame "
                  f"{spec.output_frame!r}; assembles at home")
            return 0
        from pincal.mechanisms.hexapod.geometry_file import load_geometry

        g = load_geometry(path)
        unit = g.reading_unit_si if not g.readings_are_lengths else "length"
        print(f"{path}: geometry {g.name!r}, readings in {unit}, stroke {g.stroke}, "
              f"workspace {'set' if g.workspace is not None else 'not set'}, "
              f"frames {'set' if g.instrument_T_base is not None or g.output_T_target is not None else 'none'}")
        return 0
    if suffix == ".urdf":
        from pincal.io.closures_file import load_closed_chain

        chain = load_closed_chain(path)
        d = chain.describe()
        print(f"{path}: closed chain, nq {d['nq']}, nv {d['nv']}, {d['closures']} closures, "
              f"actuated {', '.join(d['actuated'])}, output {d['output_joint']}")
        try:
            from pincal.mechanisms.hexapod.urdf import geometry_from_urdf

            g = geometry_from_urdf(path)
            print(f"  hexapod geometry {g.name!r} recovered from the URDF")
        except InputError:
            pass
        sol = chain.home_configuration()
        print(f"  assembles at the sidecar's home pose (closure residual "
              f"{max(abs(chain.closure_residual(sol))):.2e} m)")
        return 0
    if suffix not in (".json", ".xml", ".html", ".png", ".pdf", ".zip", ".gz"):
        # A table, whatever its name ends with (calibrate takes any name): read the header
        # as calibrate's reader does, so a file it refuses is refused with its message.
        from pincal.io.tables import read_header

        geometry: Any = None
        unit = "m"
        if (frames or args.gains) and not args.geometry:
            # They shape the checks against a geometry (the poses against the readings,
            # the gross-error screen), which need it: say so rather than ignore them.
            given = " and ".join(o for o, on in (("--unknown-frames", bool(frames)),
                                                 ("--gains", args.gains)) if on)
            print(f"note: {given} only change the checks of a measurement file against a "
                  "geometry (its poses against its readings, the screen for gross errors), "
                  "which need --geometry GEOMETRY; without it they are not used",
                  file=sys.stderr)
        if args.geometry:
            from pincal.cli.common import calibration_or_geometry, is_urdf_robot

            # A calibration (folder, calibration.json, calibrated.yaml) is checked against
            # its calibrated robot, as every command that takes one.
            _, geometry = calibration_or_geometry(args.geometry, "check")
            if not is_urdf_robot(geometry):
                unit = geometry.reading_unit_si
        names = read_header(path)
        try:
            return _check_table(path, names, geometry, unit, frames, args.gains)
        except InputError as err:
            if geometry is None and "'actuators:' block" in err.detail:
                raise InputError(err.detail + "; give that geometry to pincal check with "
                                 "--geometry GEOMETRY", source=err.source, row=err.row,
                                 column=err.column) from None
            raise
    raise InputError(f"unknown file type {suffix!r}; pincal reads .yaml/.yml, .urdf and CSV "
                     "tables (.csv, .txt, ...)", source=str(path))


def _gross_errors(geometry: Any, m: Any, frames: tuple[str, ...], gains: bool) -> None:
    """The poses `pincal calibrate` would flag as gross errors: its own screen (a
    least-squares fit of the same model and frames, every pose re-scored), run through the
    front door's calibrate with outliers detected, so check and calibrate agree."""
    import warnings

    from pincal.exceptions import PincalError
    from pincal.identify.outliers import outlier_message
    from pincal.workflow import calibrate

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # calibrate's own warnings: not this file's
            cal = calibrate(geometry, m, method="ls", unknown_frames=frames, gains=gains,
                            outliers="detect")
    except PincalError as err:
        print(f"  gross errors not screened: a least-squares fit of these poses failed ({err})")
        return
    d = cal.outliers or {}
    if not d.get("count"):
        print(f"  no gross errors: no pose stands out by more than {d.get('threshold_sigma', 6):g} "
              f"robust sigmas of a least-squares fit with these options, as pincal calibrate "
              f"screens them (robust noise scale {d.get('noise_scale_mm', float('nan')):.4g} mm; "
              "if that is far above the instrument's noise, the fit does not describe the data: "
              "give --unknown-frames and --gains as you will calibrate)")
        return
    print(f"  gross errors: {outlier_message(d['ids'], d['scores_sigma'], d['noise_scale_mm'] / 1e3, d['threshold_sigma'])}; "
          "pincal calibrate warns about the same poses (--exclude-outliers leaves them out of "
          "the fit)")


def _check_table(path: Path, names: list[str], geometry: Any, unit: str,
                 frames: tuple[str, ...], gains: bool = False) -> int:
    """What a table holds, read with the reader the command it is for uses."""
    from pincal.io.tables import ORIENTATION, POSITION, read_table, readings_group

    has = lambda base: any(n.startswith(base + "_") or n == base for n in names)  # noqa: E731
    joints = list(getattr(geometry, "actuated_joints", ()) or ())
    has_readings = has("s1") or any(has(j) for j in joints)
    if has_readings and has("x"):
        if geometry is not None:
            from pincal.workflow import read_measurements

            m = read_measurements(path, geometry)  # exactly calibrate's reader
        else:
            from pincal.io.measurement_file import read_measurements

            m = read_measurements(path, reading_unit=unit)
        kind = "position-only" if m.position_only else f"full-pose ({m.units['orientation_format']})"
        sessions = "" if m.session_names == ("",) else \
            f", {len(m.session_names)} session{'s' if len(m.session_names) > 1 else ''} ({', '.join(m.session_names[:6])})"
        print(f"{path}: {len(m)} {kind} measurements, readings in {m.units['readings']}"
              + sessions)
        if geometry is not None:
            from pincal.mechanisms import mechanism_of

            if not joints:
                from pincal.mechanisms.hexapod.input_checks import check_readings_in_stroke

                check_readings_in_stroke(geometry, m.readings, source=str(path))
            mechanism_of(geometry).check_plausible(geometry, m, unknown_frames=frames)
            print(f"  plausible on {geometry.name!r}: the measured poses are what the "
                  "readings give (units, gains"
                  + (", frames" if "instrument" not in frames else "") + ")")
            _gross_errors(geometry, m, frames, gains)
    elif has_readings:
        if joints:
            from pincal.cli.common import read_readings

            t = read_readings(str(path), geometry)
            print(f"{path}: {t.n_rows} joint readings ({', '.join(joints)})")
        else:
            t = read_table(path, required=[readings_group(unit)])
            print(f"{path}: {t.n_rows} readings in {t.units['readings']}")
    elif has("x"):
        t = read_table(path, required=[POSITION, ORIENTATION])
        print(f"{path}: {t.n_rows} poses in {t.units['position']}, {t.units['orientation']}")
    elif has("da_x"):
        from pincal.mechanisms.hexapod.error_tables import read_error_set

        e = read_error_set(path)
        print(f"{path}: error set {e.name!r}, RMS {e.rms() * 1e3:.4f} mm")
    else:
        raise InputError("not a pincal table: expected readings (s1_<unit> ...), poses "
                         f"(x_<unit> ...) or both; header has {', '.join(names)}",
                         source=str(path))
    return 0
