"""``pincal perturb``: an "actual" geometry from a nominal one plus errors."""

from __future__ import annotations

import argparse

from pincal.choices import PAPER_ERROR_TABLES
from pincal.cli.common import geometry_arg
from pincal.exceptions import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "perturb",
        help="make an 'actual' geometry: nominal plus a paper error table or random errors",
        description=(
            "Add geometric errors to NOMINAL: one of the paper's tables (--errors table2..table5, "
            "or an error CSV with columns leg,da_x_mm,...,dl_z_mm) or random errors drawn from "
            "N(0, sigma^2) per component (--sigma-mm, --seed). The leg vector error's component "
            "along the home leg direction becomes the leg offset error."
        ),
    )
    p.add_argument("nominal", metavar="NOMINAL")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--errors", metavar="TABLE", help=f"{', '.join(PAPER_ERROR_TABLES)} or a CSV path")
    g.add_argument("--sigma-mm", type=float, metavar="SIGMA", help="random errors of this std [mm]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, metavar="ACTUAL.yaml")
    p.add_argument("--errors-out", metavar="ERRORS.csv", help="also write the error set used")
    p.add_argument("--force", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pincal.io.atomic import check_writable
    from pincal.mechanisms.hexapod.error_tables import (
        load_error_set,
        random_error_set,
        write_error_set,
    )
    from pincal.mechanisms.hexapod.geometry_file import write_geometry
    from pincal.units import to_si

    nominal = geometry_arg(args.nominal)
    check_writable(args.output, force=args.force)
    if getattr(nominal, "mechanism", "") == "urdf":
        from pincal.mechanisms import mechanism

        if args.errors or args.errors_out:
            raise UsageError("--errors / --errors-out: the paper's error tables are the "
                             "hexapod's; give a URDF robot --sigma-mm")
        if not (args.sigma_mm > 0 and np.isfinite(args.sigma_mm)):
            raise UsageError(f"--sigma-mm {args.sigma_mm}: must be positive")
        mech = mechanism("urdf")
        actual, errs = mech.perturb(nominal, sigma=to_si(args.sigma_mm, "mm"),
                                    rng=np.random.default_rng(args.seed))
        mech.write_robot(args.output, actual, header=(
            f"pincal perturb: {nominal.name} + random errors ({args.sigma_mm} mm, seed "
            f"{args.seed}) in its {len(errs)} identifiable placement parameters"))
        print(f"wrote {args.output} ({len(errs)} parameters perturbed)")
        return 0
    if args.errors_out:
        check_writable(args.errors_out, force=args.force)
    if args.errors:
        errors = load_error_set(args.errors)
    else:
        if not (args.sigma_mm > 0 and np.isfinite(args.sigma_mm)):
            raise UsageError(f"--sigma-mm {args.sigma_mm}: must be positive")
        errors = random_error_set(to_si(args.sigma_mm, "mm"), np.random.default_rng(args.seed))
    actual = errors.actual(nominal)
    write_geometry(args.output, actual, force=args.force,
                   header=f"pincal perturb: {nominal.name} + error set {errors.name} "
                          f"(RMS {errors.rms() * 1e3:.4f} mm)")
    if args.errors_out:
        write_error_set(args.errors_out, errors, force=args.force)
    print(f"wrote {args.output} ({errors.name}, RMS error {errors.rms() * 1e3:.4f} mm)")
    return 0
