"""``pincal export``: the calibrated model for URDF tools and control stacks."""

from __future__ import annotations

import argparse

from pincal.exceptions import UsageError

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a calibrated geometry: URDF, control JSON, ROS 2 parameters, Python, C",
        description=(
            "Write the compensated model of CALIBRATION (the folder `pincal calibrate` wrote or "
            "its calibrated.yaml; any geometry file or preset works too) for other tools: --urdf "
            "(regenerated from the xacro, with its closure sidecar), --control (JSON, SI, with "
            "conventions), --ros2 (ROS 2 parameter YAML), --python (a dependency-free module "
            "with the compensated inverse kinematics), --c-header (the same in C99). For a "
            "calibration, the Python module and the C header also hold the command correction "
            "for a controller that keeps the nominal model (or the --controller geometry): "
            "compensate() / pincal_compensate(), as `pincal compensate` computes it."
        ),
    )
    p.add_argument("calibrated", metavar="CALIBRATION",
                   help="a calibration folder, its calibrated.yaml, or a geometry file or preset")
    p.add_argument("--urdf", metavar="OUT.urdf")
    p.add_argument("--control", metavar="OUT.json")
    p.add_argument("--ros2", metavar="OUT.yaml")
    p.add_argument("--ros2-node", default="hexapod_controller", metavar="NAME")
    p.add_argument("--python", metavar="OUT.py")
    p.add_argument("--c-header", metavar="OUT.h")
    p.add_argument("--controller", metavar="GEOMETRY",
                   help="the model the controller keeps, for the command correction in --python "
                        "and --c-header (default: the calibration's nominal geometry; none for a "
                        "plain geometry)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pincal.cli.common import calibration_or_geometry
    from pincal.mechanisms import mechanism_of

    outputs = {k: v for k, v in (("urdf", args.urdf), ("control", args.control),
                                 ("ros2", args.ros2), ("python", args.python),
                                 ("c_header", args.c_header)) if v}
    if not outputs:
        raise UsageError("nothing to export: give at least one of --urdf, --control, --ros2, "
                         "--python, --c-header")
    cal, robot = calibration_or_geometry(args.calibrated, "pincal export")
    mech = mechanism_of(robot)
    controller = mech.load(args.controller) if args.controller else \
        None if cal is None else cal.nominal
    written = mech.export(robot, outputs, force=args.force, ros2_node=args.ros2_node,
                          controller=controller)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0
