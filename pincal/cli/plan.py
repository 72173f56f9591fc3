"""``pincal plan``: choose measurement poses."""

from __future__ import annotations

import argparse

from pincal.choices import CRITERIA, DEFAULT_MAX_CONDITION, DESIGNS, MODELS
from pincal.cli.common import add_geometry, add_output, geometry_arg, is_urdf_robot, pose_columns


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="design measurement poses (random, factorial, coordinate exchange)",
        description=(
            "Write N measurement poses inside the workspace of GEOMETRY. Every pose respects the "
            "workspace box, the stroke and a margin from singularities (--max-condition). "
            "coordinate-exchange optimises the criterion on the identification Jacobian of "
            "--model: d = D-optimality (log det of the information matrix per parameter, "
            "larger is better), cond = condition number (smaller is better), bound = the "
            "certified bound (pincal certify) a priori: the largest predicted standard deviation "
            "of a pose-error component at the workspace's corners, face centres and centre, per "
            "unit instrument noise (smaller is better; needs no measurements)."
        ),
    )
    add_geometry(p)
    p.add_argument("--poses", type=int, required=True, metavar="N", help="number of poses")
    p.add_argument("--design", choices=DESIGNS, default="coordinate-exchange")
    p.add_argument("--criterion", choices=CRITERIA, default="d")
    p.add_argument("--model", choices=MODELS, default="physical",
                   help="error model whose Jacobian the criterion uses (default physical)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--max-condition", type=float, default=DEFAULT_MAX_CONDITION, metavar="C",
                   help=f"largest allowed scaled leg-Jacobian condition number (default "
                        f"{DEFAULT_MAX_CONDITION:g})")
    p.add_argument("--position-only", action="store_true",
                   help="design for position-only measurements (one target)")
    add_output(p, "poses CSV")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pincal.design import make_design
    from pincal.exceptions import UsageError
    from pincal.io.tables import write_table
    from pincal.mechanisms.hexapod.design import hexapod_design_space

    if args.poses < 1:
        raise UsageError(f"--poses {args.poses}: must be at least 1")
    geometry = geometry_arg(args.geometry)
    if is_urdf_robot(geometry):
        from pincal.cli.common import reading_columns
        from pincal.workflow import plan

        design = plan(geometry, args.poses, design=args.design, criterion=args.criterion,
                      model=args.model, seed=args.seed, position_only=args.position_only)
        cols = [("id", [f"P{k + 1:03d}" for k in range(len(design.poses))])]
        cols += reading_columns(design.readings, "mm", geometry, angle_unit="deg")
        cols += pose_columns(design.poses, "mm", "deg")
        write_table(args.output, cols, force=args.force, comments=(
            f"pincal plan: {args.design} in joint space, criterion {args.criterion}, seed "
            f"{args.seed}, {len(design.poses)} configurations; poses: the nominal robot's there",
            f"log det(M)/P = {design.d_value:.6g}; condition number = {design.cond_value:.6g}"))
        print(f"pincal plan: {len(design.poses)} configurations in joint space, design "
              f"{args.design}, criterion {args.criterion}: log det(M)/P {design.d_value:.5f}, "
              f"condition {design.cond_value:.1f}")
        print(f"wrote {args.output}")
        return 0
    comps = (True, True, True, False, False, False) if args.position_only else (True,) * 6
    space = hexapod_design_space(geometry, model=args.model, components=comps,
                                 max_condition=args.max_condition)
    rng = np.random.default_rng(args.seed)
    design = make_design(space, args.design, args.poses, rng, args.criterion)
    baseline = [make_design(space, "random", args.poses, np.random.default_rng([args.seed, k]),
                            args.criterion) for k in range(20)]
    units = geometry.metadata.get("units", {"length": "mm", "angle": "deg"})
    cols = [("id", [f"P{k + 1:03d}" for k in range(len(design.poses))])]
    cols += pose_columns(design.poses, units["length"], units["angle"])
    write_table(args.output, cols, force=args.force, comments=(
        f"pincal plan: {args.design}, criterion {args.criterion}, model {args.model}, "
        f"seed {args.seed}, {len(design.poses)} poses",
        f"log det(M)/P = {design.d_value:.6g}; condition number = {design.cond_value:.6g}; "
        f"predicted bound per unit noise = {design.bound_value:.6g}",
    ))
    best_d = max(b.d_value for b in baseline)
    best_c = min(b.cond_value for b in baseline)
    best_b = min(b.bound_value for b in baseline)
    print(f"pincal plan: {len(design.poses)} poses, design {args.design}, criterion "
          f"{args.criterion}, model {args.model}")
    print(f"{'':28s} {'log det(M)/P':>14s} {'condition':>12s} {'bound/noise':>12s}")
    print(f"{'this design':28s} {design.d_value:14.5f} {design.cond_value:12.1f} "
          f"{design.bound_value:12.4f}")
    print(f"{'best of 20 random designs':28s} {best_d:14.5f} {best_c:12.1f} {best_b:12.4f}")
    print(f"wrote {args.output}")
    return 0
