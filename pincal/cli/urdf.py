"""``pincal urdf``: write the URDF of a geometry and its closure sidecar."""

from __future__ import annotations

import argparse

from pincal.cli.common import add_geometry, add_output, geometry_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "urdf",
        help="write the URDF (and its closure sidecar) of a geometry",
        description=(
            "Expand urdf/hexapod.urdf.xacro with GEOMETRY and write FILE.urdf; the loop "
            "closures (spherical joints at the platform), the actuated joints and the home "
            "pose go into FILE.closures.yaml beside it, since URDF cannot hold loops."
        ),
    )
    add_geometry(p)
    add_output(p, "URDF file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pincal.mechanisms.hexapod.urdf import write_urdf

    geometry = geometry_arg(args.geometry)
    urdf, side = write_urdf(geometry, args.output, force=args.force)
    print(f"wrote {urdf} and {side}")
    return 0
