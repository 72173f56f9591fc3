"""``pincal validate``: the four indicators on poses not used in the fit."""

from __future__ import annotations

import argparse
import json
from typing import Any

from pincal.cli.common import CALIBRATION_HELP

__all__ = ["register", "run", "summary_text", "per_pose_text"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check a calibration on measured poses not used in the fit",
        description=(
            "For each row of MEASUREMENTS (readings and measured pose), the error of the nominal "
            "geometry (before) and of the calibrated one (after) in predicting the measured pose "
            "from the readings; the paper's four indicators (maximum, range, average, RMS; range "
            "= largest minus smallest signed error component) of position and orientation "
            "error, per pose and in summary. CALIBRATION is a calibration folder (or its "
            "calibrated.yaml); a plain geometry file also works with --nominal."
        ),
    )
    p.add_argument("calibrated", metavar="CALIBRATION", help=CALIBRATION_HELP)
    p.add_argument("measurements", metavar="MEASUREMENTS.csv",
                   help="measurements not used in the fit, in the format calibrate reads: "
                        "an optional id column, readings s1..s6 with their unit in the header (s1_mm, s1_rev; "
                        "a URDF robot: one column per actuated joint, e.g. elbow_joint_deg) and "
                        "the measured pose (x_mm, y_mm, z_mm and roll_deg, pitch_deg, yaw_deg, "
                        "or a quaternion qw qx qy qz, or rx ry rz); any length and angle unit "
                        "named in the header")
    p.add_argument("--nominal", metavar="GEOMETRY",
                   help="nominal geometry (file or preset; default: the calibration's)")
    p.add_argument("--register", choices=("instrument",),
                   help="instrument: the instrument was moved since the calibration (a new "
                        "measurement session): re-fit its frame to MEASUREMENTS (6 parameters, "
                        "the geometry held) and report the indicators raw and registered, with "
                        "how far it moved")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("-o", "--output", metavar="FILE.json", help="also write the JSON result here")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=run)


def summary_text(res: Any) -> str:
    """The four indicators before and after (a ValidationResult)."""
    import numpy as np

    b, a = res.before, res.after
    lines = [f"{'indicator':<24s} {'before pos [mm]':>15s} {'after pos [mm]':>15s} "
             f"{'before ori [deg]':>16s} {'after ori [deg]':>16s}"]
    for key, label in (("max", "maximum"), ("range", "range"), ("mean", "average"), ("rms", "RMS")):
        lines.append(f"{label:<24s} {getattr(b, f'position_{key}') * 1e3:15.4f} "
                     f"{getattr(a, f'position_{key}') * 1e3:15.4f} "
                     f"{np.degrees(getattr(b, f'orientation_{key}')):16.5f} "
                     f"{np.degrees(getattr(a, f'orientation_{key}')):16.5f}")
    from pincal.validation import RANGE_DEFINITION

    return "\n".join([*lines, RANGE_DEFINITION])


def per_pose_text(res: Any) -> str:
    """Per-pose position and orientation errors before and after (a ValidationResult)."""
    import numpy as np

    pb = np.linalg.norm(res.errors_before[:, :3], axis=1) * 1e3
    pa = np.linalg.norm(res.errors_after[:, :3], axis=1) * 1e3
    rb = np.degrees(np.linalg.norm(res.errors_before[:, 3:], axis=1))
    ra = np.degrees(np.linalg.norm(res.errors_after[:, 3:], axis=1))
    w = max([len(i) for i in res.ids] + [4])
    lines = [f"{'pose':<{w}s} {'pos before':>11s} {'pos after':>11s} {'ori before':>11s} {'ori after':>11s}"]
    for k, pid in enumerate(res.ids):
        lines.append(f"{pid:<{w}s} {pb[k]:11.4f} {pa[k]:11.4f} {rb[k]:11.5f} {ra[k]:11.5f}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from pincal.cli.common import calibration_or_geometry, geometry_arg, note_input, note_rows
    from pincal.exceptions import InputError
    from pincal.io.atomic import check_writable
    from pincal.validation import validate_robot
    from pincal.workflow import read_measurements, validate

    if args.output:
        check_writable(args.output, force=args.force)
    cal, calibrated = calibration_or_geometry(args.calibrated, "pincal validate")
    note_input(args.measurements)
    meas = read_measurements(args.measurements, calibrated)
    note_rows(len(meas), args.measurements)
    if cal is not None:
        if args.nominal is not None:  # the calibration's frames and sessions, another nominal
            from dataclasses import replace as _replace

            cal = _replace(cal, nominal=geometry_arg(args.nominal))
        res = validate(cal, meas, register=args.register)
        nominal_name = cal.nominal.name
    else:
        if args.nominal is None:
            raise InputError("a plain geometry file has no nominal geometry to compare with: pass "
                             "--nominal GEOMETRY, or give the calibration folder",
                             source=args.calibrated)
        nominal = geometry_arg(args.nominal)
        res = validate_robot(calibrated, nominal, meas, register=args.register)
        nominal_name = nominal.name
    from dataclasses import replace

    from pincal.validation import SCHEMA

    res = replace(res, calibration={**res.calibration, "path": args.calibrated,
                                    "nominal": nominal_name})
    d = {"schema": SCHEMA, **res.to_dict()}
    if args.output:
        res.write(args.output)
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"pincal validate: {len(meas)} poses from {args.measurements}")
    print("per pose (absolute errors; position mm, orientation deg):")
    print(per_pose_text(res))
    print()
    print(res.summary())
    if args.output:
        print(f"wrote {args.output}")
    return 0
