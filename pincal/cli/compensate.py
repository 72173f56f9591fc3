"""``pincal compensate``: commands for a controller that keeps its nominal model."""

from __future__ import annotations

import argparse
from typing import Any

from pincal.cli.common import CALIBRATION_HELP, add_output, add_units
from pincal.exceptions import UsageError

__all__ = ["register", "run", "parse_grid"]

HELP = "corrected commands for a controller that keeps its nominal model (poses or a grid)"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compensate",
        help=HELP,
        description=(
            "For every desired pose in POSES (x,y,z and roll,pitch,yaw with unit suffixes, in the "
            "calibrated model's base frame) write the pose to command to a controller that keeps "
            "the nominal model, so that the real robot arrives at the desired pose: "
            "q_cmd = FK_nominal(IK_calibrated(q)). Other columns pass through; two columns give "
            "each correction's size (correction_position_<unit>, correction_rotation_<unit>: the "
            "distance and the angle between command and desired pose). Poses whose readings "
            "leave the stroke, whose command leaves the controller's workspace box, or that the "
            "robot cannot reach from home are errors naming the rows; a command outside the "
            "box by at most 1% of its width, for a desired pose inside it (a planned pose on a "
            "face of the box), is a warning naming the rows and how far. With --grid instead of "
            "POSES: the correction sampled on a regular grid over the workspace, for controllers "
            "that take a correction table, with a bound on the error of multilinear "
            "interpolation between the nodes and the error measured at random poses."
        ),
    )
    p.add_argument("calibration", metavar="CALIBRATION", help=CALIBRATION_HELP)
    p.add_argument("poses", metavar="POSES.csv", nargs="?",
                   help="desired poses (omit with --grid)")
    add_output(p, "commands CSV (or correction grid CSV)")
    add_units(p)
    p.add_argument("--controller", metavar="GEOMETRY",
                   help="the geometry the controller uses (default: the calibration's nominal)")
    p.add_argument("--allow-outside-workspace", action="store_true",
                   help="warn, instead of refusing, when a command is outside the controller's "
                        "workspace box")
    p.add_argument("--grid", metavar="NODES|STEPS",
                   help="write the correction on a grid over the workspace: nodes per coordinate "
                        "(5, or 9,9,9,5,5,5 for x,y,z,roll,pitch,yaw) or the largest spacing "
                        "(50mm,2deg, or six values with units)")
    p.add_argument("--test-poses", type=int, default=10_000, metavar="N",
                   help="random poses at which the grid's interpolation error is measured "
                        "(default 10000)")
    p.add_argument("--seed", type=int, default=0, help="seed of those poses (default 0)")
    p.set_defaults(func=run)


def parse_grid(text: str) -> dict[str, Any]:
    """``{"nodes": ...}`` or ``{"step": [6 SI spacings]}`` of a ``--grid`` value."""
    from pincal.units import ANGLE_UNITS, LENGTH_UNITS, to_si

    parts = [t.strip() for t in text.split(",")]
    if all(t.isdigit() for t in parts) and len(parts) in (1, 6):
        return {"nodes": int(parts[0]) if len(parts) == 1 else [int(t) for t in parts]}
    if len(parts) not in (2, 6):
        raise UsageError(f"--grid {text!r}: give nodes per coordinate (5, or six numbers) or "
                         "spacings with units (50mm,2deg, or six)")
    kinds = ("length", "angle") if len(parts) == 2 else ("length",) * 3 + ("angle",) * 3
    steps = []
    for t, kind in zip(parts, kinds, strict=True):
        units = LENGTH_UNITS if kind == "length" else ANGLE_UNITS
        unit = next((u for u in sorted(units, key=len, reverse=True) if t.endswith(u)), None)
        try:
            value = float(t[: len(t) - len(unit)]) if unit else None
        except ValueError:
            value = None
        if value is None or not value > 0:
            raise UsageError(f"--grid {text!r}: {t!r} is not a positive {kind} with a unit "
                             f"({', '.join(units)})")
        steps.append(to_si(value, unit))
    if len(steps) == 2:
        steps = [steps[0]] * 3 + [steps[1]] * 3
    return {"step": steps}


def run(args: argparse.Namespace) -> int:
    from pincal.cli.common import calibration_arg, parse_units

    length_unit, angle_unit = parse_units(args.units)
    if (args.poses is None) == (args.grid is None):
        raise UsageError("give POSES.csv (desired poses) or --grid (a correction table), "
                         "not both")
    cal = calibration_arg(args.calibration)
    controller = None
    if args.controller:
        from pincal.mechanisms import mechanism

        controller = mechanism(cal.mechanism).load(args.controller)
    if args.grid is not None:
        return _run_grid(args, cal, controller, length_unit or "mm", angle_unit or "deg")
    return _run_poses(args, cal, controller, length_unit, angle_unit)


def _run_poses(args: argparse.Namespace, cal: Any, controller: Any, length_unit: str | None,
               angle_unit: str | None) -> int:
    import numpy as np

    from pincal.cli.common import pose_columns, read_poses
    from pincal.compensation import compensate
    from pincal.io.tables import write_table
    from pincal.units import from_si

    table = read_poses(args.poses)
    poses = np.concatenate([table.values["position"], table.values["orientation"]], axis=1)
    pose_names = [f"{c}_{table.units['position']}" for c in ("x", "y", "z")] + \
        [f"{c}_{table.units['orientation']}" for c in ("roll", "pitch", "yaw")]
    result = compensate(cal, poses, controller=controller, source=args.poses,
                        outside_workspace="warn" if args.allow_outside_workspace else "error",
                        columns=pose_names)
    lu = length_unit or table.units["position"]
    au = angle_unit or table.units["orientation"]
    cols = table.passthrough_columns() + pose_columns(result.commands, lu, au) + [
        (f"correction_position_{lu}", from_si(result.position_correction, lu)),
        (f"correction_rotation_{au}", from_si(result.rotation_correction, au)),
    ]
    write_table(args.output, cols, force=args.force)
    print(result.summary())
    print(f"wrote {len(result)} commands to {args.output}")
    return 0


def _run_grid(args: argparse.Namespace, cal: Any, controller: Any, lu: str, au: str) -> int:
    import numpy as np

    from pincal import __version__
    from pincal.compensation import POSE_COORDINATES, correction_grid
    from pincal.io.atomic import atomic_open, check_writable
    from pincal.io.tables import format_number
    from pincal.units import from_si

    if args.test_poses < 0:
        raise UsageError(f"--test-poses {args.test_poses}: expected a number of poses >= 0")
    target = check_writable(args.output, force=args.force)
    grid = correction_grid(cal, controller=controller, n_test=args.test_poses, seed=args.seed,
                           **parse_grid(args.grid))
    units = [lu] * 3 + [au] * 3
    b = [from_si(v, u) for v, u in zip(grid.error_bound, units, strict=True)]
    m = [from_si(v, u) for v, u in zip(grid.error_measured, units, strict=True)]
    axes_text = "; ".join(
        f"{c} {len(a)} from {from_si(a[0], u):.9g} to {from_si(a[-1], u):.9g} {u}"
        for c, a, u in zip(POSE_COORDINATES, grid.axes, units, strict=True))
    comments = [
        f"pincal {__version__} correction grid for controller {grid.controller!r} (calibrated "
        f"robot {grid.calibrated!r}, calibration {args.calibration})",
        "desired poses in the calibrated model's base frame; command = desired + correction, "
        "each correction column interpolated multilinearly between the 2^6 nodes of the cell "
        "holding the desired pose",
        f"nodes: {axes_text}; rows in C order (yaw varies fastest, x slowest)",
        "interpolation error bound (x, y, z, roll, pitch, yaw): "
        + ", ".join(f"{v:.3g} {u}" for v, u in zip(b, units, strict=True)),
        f"interpolation error measured at {grid.n_test} random poses (seed {grid.seed}): "
        + ", ".join(f"{v:.3g} {u}" for v, u in zip(m, units, strict=True)),
    ]
    header = [f"{c}_{u}" for c, u in zip(POSE_COORDINATES, units, strict=True)] + \
        [f"d{c}_{u}" for c, u in zip(POSE_COORDINATES, units, strict=True)]
    scale = np.array([from_si(1.0, u) for u in units])
    nodes = grid.nodes
    corr = grid.corrections.reshape(-1, 6)
    with atomic_open(target, "w", encoding="utf-8", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(header) + "\n")
        for start in range(0, len(nodes), 50_000):
            block = np.concatenate([nodes[start:start + 50_000] * scale,
                                    corr[start:start + 50_000] * scale], axis=1)
            fh.write("".join(",".join(map(format_number, row)) + "\n" for row in block.tolist()))
    print(grid.summary())
    print(f"wrote {grid.n_nodes} grid nodes to {args.output}")
    return 0
