"""``pincal ik``: actuator readings for platform poses (inverse kinematics)."""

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
    read_poses,
    reading_columns,
)
from pincal.exceptions import SingularityError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ik",
        help="inverse kinematics: poses -> actuator readings",
        description=(
            "Read POSES (columns x,y,z and roll,pitch,yaw with unit suffixes, e.g. x_mm, "
            "roll_deg) and write the actuator readings s1..s6 that reach them. Other columns "
            "pass through. Readings outside the stroke are an error; poses outside the "
            "workspace a warning. GEOMETRY may be a calibration folder (or its calibrated.yaml): "
            "the calibrated robot."
        ),
    )
    add_geometry(p)
    p.add_argument("poses", metavar="POSES.csv", help="platform poses")
    add_output(p, "readings CSV")
    add_units(p)
    add_frame(p, "POSES")
    add_session(p, "POSES")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pincal.io.tables import write_table
    from pincal.mechanisms.hexapod.input_checks import (
        check_poses_in_workspace,
        check_readings_in_stroke,
        same_branch_as_home,
    )
    from pincal.mechanisms.hexapod.kinematics import (
        SINGULAR_CONDITION,
        inverse_kinematics,
        singular_rows,
    )

    length_unit, angle_unit = parse_units(args.units)
    geometry, frame, where = kinematics_robot(args.geometry, args.frame, args.session, "pincal ik")
    table = read_poses(args.poses)
    poses = np.concatenate(
        [table.values["position"], table.values["orientation"]], axis=1
    )
    if is_urdf_robot(geometry):
        from pincal.workflow import inverse_kinematics as ik

        if frame == "instrument":
            from pincal.mechanisms.hexapod.leg_space import base_poses_from_measured

            poses = base_poses_from_measured(poses, *frames_or_error(geometry))
        readings = ik(geometry, poses)
        cols = table.passthrough_columns() + reading_columns(
            readings, length_unit or table.units["position"], geometry,
            angle_unit=angle_unit or table.units["orientation"])
        write_table(args.output, cols, force=args.force)
        print(f"wrote {table.n_rows} joint readings to {args.output} for poses {where} (the "
              "solution Newton reaches from home)")
        return 0
    if frame == "instrument":
        from pincal._chunks import map_rows
        from pincal.mechanisms.hexapod.leg_space import base_poses_from_measured

        I, T = frames_or_error(geometry)
        poses = map_rows(lambda m: base_poses_from_measured(m, I, T), poses)
    check_poses_in_workspace(geometry, poses, source=args.poses,
                             units=(table.units["position"], table.units["orientation"]))
    bad, cond = singular_rows(geometry, poses, SINGULAR_CONDITION)
    if bad.size:
        raise SingularityError(
            f"{args.poses}: poses in rows {(bad + 1).tolist()[:10]} are singular (condition "
            f"numbers {[f'{c:.3g}' for c in cond[:10]]} above {SINGULAR_CONDITION:.0e})",
            rows=(bad + 1).tolist(),
        )
    branch = same_branch_as_home(geometry, poses)
    if not np.all(branch):
        import warnings

        from pincal.exceptions import PincalWarning

        rows = (np.nonzero(~branch)[0] + 1).tolist()
        warnings.warn(f"{args.poses}: {len(rows)} pose(s) can only be reached from home through a "
                      f"singularity (rows {rows[:10]}{'...' if len(rows) > 10 else ''}): their "
                      "readings are computed, but the robot cannot move there safely",
                      PincalWarning, stacklevel=2)
    readings = inverse_kinematics(geometry, poses)
    check_readings_in_stroke(geometry, readings, source=args.poses)
    unit = length_unit or table.units["position"]
    cols = table.passthrough_columns() + reading_columns(readings, unit, geometry)
    write_table(args.output, cols, force=args.force)
    print(f"wrote {table.n_rows} readings to {args.output} for poses {where}")
    return 0
