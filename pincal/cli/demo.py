"""``pincal demo``: the main job a new user runs first."""

from __future__ import annotations

import argparse

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="calibrate the paper's robot end to end in simulation (start here)",
        description=(
            "The paper's hexapod with its Table 2 errors, 32 designed poses, simulated CMM "
            "measurements, calibration by L-infinity and least squares, validation at 24 other "
            "poses, the paper's Table 7 indicators, an HTML report and exports, all in DIR. "
            "No input files, no network."
        ),
    )
    p.add_argument("-o", "--output", default="pincal-demo", metavar="DIR",
                   help="output folder (default ./pincal-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise-mm", type=float, default=0.01, help="CMM noise per coordinate [mm]")
    p.add_argument("--no-report", action="store_true", help="skip the HTML report")
    p.add_argument("--force", action="store_true", help="replace an existing demo folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pincal.demo import run_demo
    from pincal.exceptions import UsageError

    if not (args.noise_mm >= 0):
        raise UsageError(f"--noise-mm {args.noise_mm}: must be >= 0")
    run_demo(args.output, seed=args.seed, noise_mm=args.noise_mm, force=args.force,
             report=not args.no_report)
    return 0
