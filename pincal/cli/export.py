"""``pincal export``: the calibrated model for URDF tools and control stacks."""

from __future__ import annotations

import argparse

from pincal.exceptions import UsageError
from pincal.export import (
    export_c_header,
    export_control_json,
    export_python_module,
    export_ros2_params,
    export_urdf,
)
from pincal.io.atomic import check_writable
from pincal.mechanisms.hexapod.geometry_file import load_geometry


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a calibrated geometry: URDF, control JSON, ROS 2 parameters, Python, C",
        description=(
            "Write the compensated model of CALIBRATED (a geometry file, e.g. the calibrated.yaml of "
            "pincal calibrate) for other tools: --urdf (regenerated from the xacro, with its closure "
            "sidecar), --control (JSON, SI, with conventions), --ros2 (ROS 2 parameter YAML), "
            "--python (a dependency-free module with the compensated inverse kinematics), "
            "--c-header (the same in C99)."
        ),
    )
    p.add_argument("calibrated", metavar="CALIBRATED.yaml", help="geometry file or preset")
    p.add_argument("--urdf", metavar="OUT.urdf")
    p.add_argument("--control", metavar="OUT.json")
    p.add_argument("--ros2", metavar="OUT.yaml")
    p.add_argument("--ros2-node", default="hexapod_controller", metavar="NAME")
    p.add_argument("--python", metavar="OUT.py")
    p.add_argument("--c-header", metavar="OUT.h")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    outputs = [args.urdf, args.control, args.ros2, args.python, args.c_header]
    if not any(outputs):
        raise UsageError("nothing to export: give at least one of --urdf, --control, --ros2, "
                         "--python, --c-header")
    for o in outputs:
        if o:
            check_writable(o, force=args.force)
    g = load_geometry(args.calibrated)
    written = []
    if args.urdf:
        written += [str(p) for p in export_urdf(g, args.urdf, force=args.force)]
    if args.control:
        written.append(str(export_control_json(g, args.control, force=args.force)))
    if args.ros2:
        written.append(str(export_ros2_params(g, args.ros2, node=args.ros2_node, force=args.force)))
    if args.python:
        written.append(str(export_python_module(g, args.python, force=args.force)))
    if args.c_header:
        written.append(str(export_c_header(g, args.c_header, force=args.force)))
    print("wrote " + ", ".join(written))
    return 0
