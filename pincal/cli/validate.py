"""``pincal validate``: the four indicators on poses not used in the fit."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pincal.cli.common import geometry_arg
from pincal.exceptions import InputError
from pincal.io.atomic import atomic_write, check_writable
from pincal.io.measurement_file import read_measurements
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.validation import ValidationResult, validate


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check a calibration on measured poses not used in the fit",
        description=(
            "For each row of MEASUREMENTS (readings and measured pose), the error of the nominal "
            "geometry (before) and of CALIBRATED (after) in predicting the measured pose from the "
            "readings; the paper's four indicators (maximum, range, average, RMS) of position and "
            "orientation error, per pose and in summary. The nominal geometry is nominal.yaml "
            "beside CALIBRATED (written by pincal calibrate), or --nominal."
        ),
    )
    p.add_argument("calibrated", metavar="CALIBRATED.yaml")
    p.add_argument("measurements", metavar="MEASUREMENTS.csv")
    p.add_argument("--nominal", metavar="GEOMETRY", help="nominal geometry (file or preset)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("-o", "--output", metavar="FILE.json", help="also write the JSON result here")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=run)


def nominal_for(calibrated_path: str, override: str | None):  # noqa: ANN201
    if override:
        return geometry_arg(override)
    beside = Path(calibrated_path).with_name("nominal.yaml")
    if beside.is_file():
        return load_geometry(beside)
    cal = load_geometry(calibrated_path)
    spec = (cal.metadata.get("calibration") or {}).get("nominal_spec")
    if spec:
        return geometry_arg(spec)
    raise InputError("no nominal.yaml beside it and no calibration.nominal_spec; pass --nominal",
                     source=calibrated_path)


def summary_text(res: ValidationResult) -> str:
    b, a = res.before, res.after
    lines = [f"{'indicator':<24s} {'before pos [mm]':>15s} {'after pos [mm]':>15s} "
             f"{'before ori [deg]':>16s} {'after ori [deg]':>16s}"]
    for key, label in (("max", "maximum"), ("range", "range"), ("mean", "average"), ("rms", "RMS")):
        lines.append(f"{label:<24s} {getattr(b, f'position_{key}') * 1e3:15.4f} "
                     f"{getattr(a, f'position_{key}') * 1e3:15.4f} "
                     f"{np.degrees(getattr(b, f'orientation_{key}')):16.5f} "
                     f"{np.degrees(getattr(a, f'orientation_{key}')):16.5f}")
    return "\n".join(lines)


def per_pose_text(res: ValidationResult) -> str:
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
    if args.output:
        check_writable(args.output, force=args.force)
    calibrated = load_geometry(args.calibrated)
    nominal = nominal_for(args.calibrated, args.nominal)
    meas = read_measurements(args.measurements, geometry=calibrated)
    res = validate(calibrated, nominal, meas)
    d = res.to_dict()
    d["calibrated"] = args.calibrated
    d["measurements"] = args.measurements
    d["nominal"] = nominal.name
    if args.output:
        atomic_write(args.output, json.dumps(d, indent=2) + "\n")
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    print(f"pincal validate: {len(meas)} poses from {args.measurements}")
    print("per pose (absolute errors; position mm, orientation deg):")
    print(per_pose_text(res))
    print()
    print(summary_text(res))
    if args.output:
        print(f"wrote {args.output}")
    return 0
