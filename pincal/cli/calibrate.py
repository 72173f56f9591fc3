"""``pincal calibrate``: identify a geometry from measured poses."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

import numpy as np

from pincal.choices import METHODS, MODELS, RESIDUALS, SOLVERS, STRATEGIES
from pincal.cli.common import add_geometry, parse_frames
from pincal.exceptions import UsageError
from pincal.units import LENGTH_UNITS, to_si

__all__ = ["register", "run", "parse_rot_weight", "summary_table"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="identify the geometry from measured poses (L-infinity, least squares or L1)",
        description=(
            "Identify geometric errors of GEOMETRY from MEASUREMENTS (one row per measured pose: "
            "the readings s1..s6 and the measured pose x,y,z,roll,pitch,yaw, units by column "
            "suffix). Writes the folder DIR: calibration.json (the record every other command "
            "reads), calibrated.yaml (the calibrated geometry file), nominal.yaml; the folder "
            "appears whole or not at all. The fit is iterated: forward kinematics with the "
            "updated geometry, re-linearise, solve, until the step is below tolerance.\n\n"
            "--model seed60 is the paper's linear 60-parameter model, solved once as the paper "
            "does; it always completes. calibration.json holds its 60 parameters and the pose "
            "errors it predicts at every pose; calibrated.yaml (the geometry of its dl, da, db) "
            "is written only if that geometry assembles at every measured pose, fits them no "
            "worse than the nominal robot and lowers the error at held-out poses (--validation, "
            "else a 4-fold cross-validation); otherwise the command says why and writes none."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "methods: linf = minimise the largest weighted residual (the paper's LP); "
            "ls = least squares; l1 = least absolute deviations.\n"
            "models: physical = per leg l0, a (3), b (3): 42 parameters; seed60 = the paper's "
            "60-parameter model as published (see docs/seed60.md); placement = Pinocchio joint "
            "placements and closure anchors (generic closed chains)."
        ),
    )
    add_geometry(p)
    p.add_argument("measurements", metavar="MEASUREMENTS.csv", nargs="+",
                   help="one file, or one per measurement session (the instrument moved "
                        "between them: each session gets its own instrument frame, so give "
                        "--unknown-frames instrument); a 'session' column also labels sessions")
    p.add_argument("--method", choices=METHODS, default="linf", help="fit criterion (default linf)")
    p.add_argument("--model", choices=MODELS, default="physical", help="error model (default physical)")
    p.add_argument("--solver", choices=("auto", *SOLVERS), default="auto",
                   help="LP backend for linf / l1: auto (default) = HiGHS for l1, proxsuite for "
                        "linf; the other is tried on failure")
    p.add_argument("--strategy", choices=STRATEGIES, default="auto",
                   help="how L-infinity steps are solved: auto = row exchange on a working set "
                        "(exact, with a full feasibility check; default), full = one LP over all "
                        "rows by --solver, exchange = always the exchange")
    p.add_argument("--rot-weight", metavar="L",
                   help="length per radian weighting orientation rows: metres, or with a unit "
                        "(1400mm); default: mean distance of the platform joints from the z axis")
    p.add_argument("--axis-weights", metavar="W,W,W,W,W,W",
                   help="extra weights of the x,y,z,rx,ry,rz residual components (default 1s)")
    p.add_argument("--iterations", type=int, metavar="N",
                   help="maximum re-linearisations (default 20; 1 for seed60 as in the paper)")
    p.add_argument("--unknown-frames", metavar="instrument,target",
                   help="identify the instrument-to-base and/or platform-to-target transforms too "
                        "(a closed-form first estimate makes large offsets and rotations converge)")
    p.add_argument("--gains", action="store_true",
                   help="identify the six actuator gains k_i (leg length = l0_i + k_i * reading_i); "
                        "with --model placement, the actuated joints' transmissions")
    p.add_argument("--residual", choices=RESIDUALS, default="pose",
                   help="pose: measured pose vs forward kinematics of the readings (the paper's, "
                        "default); leg: each leg's length from the measured pose vs its reading "
                        "(inverse calibration; no forward kinematics; needs full poses)")
    p.add_argument("--exclude-outliers", action="store_true",
                   help="leave poses with gross errors out of the fit (they are always detected "
                        "and named; without this option they stay in)")
    p.add_argument("--outlier-threshold", type=float, default=None, metavar="SIGMAS",
                   help="robust sigmas above which a pose is an outlier (default 6)")
    p.add_argument("--no-outlier-check", action="store_true", help="skip the outlier screening")
    p.add_argument("--validation", metavar="FILE.csv",
                   help="measurements not used in the fit: report the four indicators on them and "
                        "write DIR/validation.json (seed60: also the held-out poses its geometry "
                        "must improve to be written)")
    p.add_argument("--regularization", type=float, default=0.0, metavar="LAMBDA",
                   help="Tikhonov weight on column-scaled parameters (default 0)")
    p.add_argument("--rcond", type=float, default=None, metavar="R",
                   help="relative singular value below which a direction is unidentifiable")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="result folder")
    p.add_argument("--force", action="store_true",
                   help="replace an existing calibration folder DIR (never a folder of other files)")
    p.set_defaults(func=run)


def parse_rot_weight(text: str | None) -> float | None:
    if text is None:
        return None
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*([a-z]*)\s*", text)
    try:
        value = float(m.group(1)) if m else float("nan")
    except ValueError:
        value = float("nan")
    unit = (m.group(2) if m else "") or "m"
    if not (value > 0 and np.isfinite(value)) or unit not in LENGTH_UNITS:
        raise UsageError(
            f"--rot-weight {text!r}: expected a positive length per radian, e.g. 1.4 (metres) "
            f"or 1400mm; units: {', '.join(LENGTH_UNITS)}"
        )
    return float(to_si(value, unit))


def _parse_axis_weights(text: str | None) -> np.ndarray | None:
    if text is None:
        return None
    try:
        w = np.array([float(v) for v in text.split(",")])
    except ValueError:
        w = np.zeros(0)
    if w.shape != (6,) or np.any(w < 0) or not np.all(np.isfinite(w)):
        raise UsageError(f"--axis-weights {text!r}: expected six non-negative numbers")
    return w


def summary_table(result: Any) -> str:
    """Fit indicators before and after (a Calibration or anything with before/after)."""
    b, a = result.before, result.after
    rows = [
        ("", "before", "after"),
        ("max position [mm]", f"{b.position_max * 1e3:.4f}", f"{a.position_max * 1e3:.4f}"),
        ("RMS position [mm]", f"{b.position_rms * 1e3:.4f}", f"{a.position_rms * 1e3:.4f}"),
    ]
    if any(result.components[3:]):
        rows += [
            ("max orientation [deg]", f"{np.degrees(b.orientation_max):.5f}",
             f"{np.degrees(a.orientation_max):.5f}"),
            ("RMS orientation [deg]", f"{np.degrees(b.orientation_rms):.5f}",
             f"{np.degrees(a.orientation_rms):.5f}"),
        ]
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{r[0]:<{w}}  {r[1]:>12}  {r[2]:>12}" for r in rows)


def session_text(cal: Any) -> str:
    """Each session's instrument frame and the fit's residuals in it."""
    from pincal.metrics import indicators

    m = cal.fit_measurements
    lines = [f"{len(m.session_names)} measurement sessions, each with its own instrument frame "
             "(instrument_T_base: x, y, z [mm], roll, pitch, yaw [deg]):"]
    for k, name in enumerate(m.session_names):
        rows = m.session_index == k
        ind = indicators(cal.residuals_after[rows], cal.components)
        pose = cal.frames.instrument_for(name)
        where = ("" if pose is None else
                 "[" + ", ".join(f"{v * 1e3:.3f}" for v in pose[:3]) + ", "
                 + ", ".join(f"{np.degrees(v):.4f}" for v in pose[3:]) + "]")
        lines.append(f"  {name}: {int(rows.sum())} poses, frame {where}; after: max position "
                     f"{ind.position_max * 1e3:.4f} mm, RMS {ind.position_rms * 1e3:.4f} mm")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from pincal.calibration import CALIBRATION_FOLDER, RECORD_FILE
    from pincal.io.folders import check_folder_target
    from pincal.provenance import provenance
    from pincal.workflow import calibrate, load_geometry, read_measurements, validate

    rot = parse_rot_weight(args.rot_weight)
    axis = _parse_axis_weights(args.axis_weights)
    frames = parse_frames(args.unknown_frames)
    if args.outlier_threshold is not None and not args.outlier_threshold > 0:
        raise UsageError(f"--outlier-threshold {args.outlier_threshold}: must be positive")
    out = check_folder_target(args.output, force=args.force, kind=CALIBRATION_FOLDER)
    geometry = load_geometry(args.geometry)
    parts = [read_measurements(path, geometry) for path in args.measurements]
    if len(parts) == 1:
        meas = parts[0]
    else:
        from pincal.measurements import combine_sessions, session_names_for

        meas = combine_sessions(parts, session_names_for(Path(p).stem
                                                         for p in args.measurements))
    val_meas = read_measurements(args.validation, geometry) if args.validation else None
    mode = "off" if args.no_outlier_check else ("exclude" if args.exclude_outliers else "detect")
    options = dict(model=args.model, method=args.method, solver=args.solver, rot_weight=rot,
                   axis_weights=axis, unknown_frames=frames, max_iter=args.iterations,
                   regularization=args.regularization, gains=args.gains, residual=args.residual,
                   outliers=mode, outlier_threshold=args.outlier_threshold,
                   strategy=args.strategy, rcond=args.rcond)
    prov = provenance(
        {"geometry": args.geometry if Path(args.geometry).exists() else None,
         **{("measurements" if k == 0 else f"measurements_{k + 1}"):
            {"path": path, "sha256": part.checksum}
            for k, (path, part) in enumerate(zip(args.measurements, parts))},
         **({"validation": {"path": args.validation, "sha256": val_meas.checksum}}
            if val_meas is not None else {})},
        command="calibrate", geometry_spec=args.geometry,
        **{k: (list(v) if isinstance(v, tuple) else v.tolist() if isinstance(v, np.ndarray) else v)
           for k, v in options.items()}, validation=args.validation)
    cal = calibrate(geometry, meas, provenance=prov, held_out=val_meas, **options)
    validation = validate(cal, val_meas) if val_meas is not None and cal.has_geometry else None
    cal.write(out, force=args.force, validation=validation,
              header=f"Calibrated by pincal calibrate --model {args.model} --method "
                     f"{args.method} from {', '.join(args.measurements)}")
    written = [out / "calibration.json"] + ([out / "calibrated.yaml"] if cal.has_geometry
                                            else []) + [out / "nominal.yaml"]
    if validation is not None:
        written.append(out / "validation.json")
    # "exchange" is pincal's own L-inf method (pincal.identify.exchange), not a backend:
    # say what it is, so that nobody looks for a solver package of that name.
    solver = ("exchange (pincal's dual simplex on a working set of rows, every row checked)"
              if cal.solver == "exchange" else cal.solver)
    print(f"pincal calibrate: {args.model} model, {args.method} fit, solver {solver} "
          f"({cal.solver_status}), {cal.iterations} iteration(s), "
          f"{'converged' if cal.converged else 'NOT converged'}, "
          f"{cal.timings.get('total', 0.0):.3f} s")
    print(f"{len(cal.fit_ids)} poses; identifiable parameters: {cal.rank} of {len(cal.parameters)} "
          f"(condition number {cal.condition_number:.3g})")
    if cal.identifiability.dropped:
        print(cal.identifiability.summary())
    if "left_out" in cal.notes and cal.has_geometry:
        print(f"left out of calibrated.yaml: {', '.join(cal.notes['left_out'])} -- "
              f"{cal.notes.get('left_out_reason', '')}")
    if len(meas.session_names) > 1:
        print(session_text(cal))
    print(f"residuals: {cal.residual_space} space"
          + ("; actuator gains identified" if args.gains else "")
          + (f"; frames identified: {', '.join(frames)}" if frames else ""))
    if cal.outliers and cal.outliers.get("count"):
        o = cal.outliers
        print(f"outliers: {o['count']} pose(s) {', '.join(o['ids'][:12])} "
              f"({'excluded' if o['excluded'] else 'kept; --exclude-outliers drops them'})")
    if cal.after_model != "geometry":
        print(f"fit of the {cal.after_model} (after = δΩ_m - J δp at the fit poses, the paper's "
              "evaluation):")
    print(summary_table(cal))
    if validation is not None:
        from pincal.cli.validate import summary_text

        print(f"validation at {len(val_meas)} poses not used in the fit ({args.validation}):")
        print(summary_text(validation))
    lf = cal.linear_fit
    if args.model == "seed60" and lf is not None and cal.after_model == "geometry":
        print(f"seed60 linear model fit (the paper's evaluation, δu included): max position "
              f"{lf.position_max * 1e3:.4f} mm, max orientation {np.degrees(lf.orientation_max):.5f} deg")
    if cal.geometry_gate is not None:
        if cal.has_geometry:
            print(f"calibrated.yaml written (geometry of the identified δl, δa, δb; δu left out): "
                  f"{cal.geometry_gate['reason']}")
        else:
            print(f"no calibrated.yaml: {cal.no_geometry_reason}")
            print(f"  {RECORD_FILE} holds the {len(cal.parameters)} identified parameters (names, "
                  "SI units) and the pose errors the linear model predicts at every pose "
                  "(residuals.linear_prediction); validate, certify and export need a geometry: "
                  "use --model physical")
            if val_meas is not None:
                print(f"  (the {len(val_meas)} poses of {args.validation} were the held-out poses "
                      "of that check; no validation.json without a geometry)")
    print("wrote " + ", ".join(str(t) for t in written))
    return 0
