"""``pincal fk``: platform poses for actuator readings (forward kinematics)."""

from __future__ import annotations

import argparse

from pincal.cli.common import (
    add_frame,
    add_geometry,
    add_output,
    add_session,
    add_units,
    frames_or_error,
    is_urdf_robot,
    kinematics_robot,
    parse_units,
    pose_columns,
    read_readings,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fk",
        help="forward kinematics: actuator readings -> poses",
        description=(
            "Read READINGS (columns s1..s6 with a unit suffix, e.g. s1_mm) and write the "
            "platform poses x,y,z,roll,pitch,yaw. Other columns pass through. The default "
            "solver is the batched analytic Newton iteration; --solver pinocchio solves the "
            "closed-chain constraints of the generated URDF instead (slower, same answer). "
            "GEOMETRY may be a calibration folder (or its calibrated.yaml): the calibrated robot."
        ),
    )
    add_geometry(p)
    p.add_argument("readings", metavar="READINGS.csv", help="actuator readings")
    add_output(p, "poses CSV")
    add_units(p)
    p.add_argument(
        "--solver",
        choices=("analytic", "pinocchio"),
        default="analytic",
        help="forward kinematics solver (default: analytic)",
    )
    add_frame(p, "output poses")
    add_session(p, "the output poses")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pincal.io.tables import write_table
    from pincal.mechanisms.hexapod.input_checks import (
        check_poses_in_workspace,
        check_readings_in_stroke,
    )
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics

    length_unit, angle_unit = parse_units(args.units)
    geometry, frame, where = kinematics_robot(args.geometry, args.frame, args.session, "pincal fk")
    if is_urdf_robot(geometry):
        from pincal.workflow import forward_kinematics as fk

        table = read_readings(args.readings, geometry)
        poses = fk(geometry, table.values["readings"])
        if frame == "instrument":
            from pincal.error_models.frames import observed_poses

            poses = observed_poses(poses, *frames_or_error(geometry))
        cols = table.passthrough_columns() + pose_columns(poses, length_unit or "mm",
                                                          angle_unit or "deg")
        write_table(args.output, cols, force=args.force)
        what = geometry.spec.output_frame if frame == "base" else "target"
        print(f"wrote {table.n_rows} poses of {what} {where} to {args.output}")
        return 0
    table = read_readings(args.readings, geometry)
    readings = table.values["readings"]
    check_readings_in_stroke(geometry, readings, source=args.readings)
    if args.solver == "pinocchio":
        from pincal.mechanisms.hexapod.closed_chain import HexapodClosedChain

        poses, _ = HexapodClosedChain(geometry).forward_kinematics(readings)
    else:
        poses = forward_kinematics(geometry, readings).poses
    lu = length_unit or (table.units["readings"] if geometry.readings_are_lengths
                         else geometry.metadata.get("units", {}).get("length", "mm"))
    au = angle_unit or geometry.metadata.get("units", {}).get("angle", "deg")
    check_poses_in_workspace(geometry, poses, source=args.readings, units=(lu, au))
    if frame == "instrument":
        from pincal.error_models.frames import observed_poses

        poses = observed_poses(poses, *frames_or_error(geometry))
    cols = table.passthrough_columns() + pose_columns(poses, lu, au)
    write_table(args.output, cols, force=args.force)
    what = "platform poses" if frame == "base" else "target poses"
    print(f"wrote {table.n_rows} {what} {where} to {args.output}")
    return 0
