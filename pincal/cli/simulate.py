"""``pincal simulate``: simulated measurements of an actual robot."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pincal.choices import NOISE_DISTRIBUTIONS, SIMULATED_INSTRUMENTS
from pincal.cli.common import add_output, geometry_arg, is_urdf_robot, read_poses
from pincal.exceptions import ConvergenceError, UsageError

if TYPE_CHECKING:
    import numpy as np


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate instrument measurements of an actual robot at planned poses",
        description=(
            "The controller commands POSES with the NOMINAL geometry (inverse kinematics); the "
            "robot, whose real geometry is ACTUAL, moves to the forward kinematics of those "
            "readings; an instrument measures it with Gaussian noise. Writes a measurement file "
            "that `pincal calibrate NOMINAL MEAS.csv` reads as it is."
        ),
    )
    p.add_argument("nominal", metavar="NOMINAL", help="geometry the controller uses (file or preset)")
    p.add_argument("actual", metavar="ACTUAL", help="the robot's real geometry (file or preset)")
    p.add_argument("poses", metavar="POSES.csv",
                   help="commanded poses: x, y, z and roll, pitch, yaw columns with their "
                        "units in the header (x_mm, roll_deg; as `pincal plan` writes them; a "
                        "URDF robot: its joint columns, e.g. elbow_joint_deg)")
    p.add_argument("--noise-mm", type=float, default=0.0, metavar="SIGMA",
                   help="instrument noise, standard deviation per coordinate / distance [mm]")
    p.add_argument("--instrument", choices=SIMULATED_INSTRUMENTS, default="points",
                   help="points: >=3 targets fitted by SVD (default); position: one target, "
                        "position only; distances: CMM sphere-to-sphere distances (paper 5.3); "
                        "pose: a 6-D tracker reporting the pose, SIGMA on each position "
                        "coordinate and SIGMA / (platform radius) rad on each rotation component")
    p.add_argument("--targets-mm", metavar="X,Y,Z;...",
                   help="target positions on the platform [mm] (default: 3 at 120° on the "
                        "platform-joint radius plus one raised; for --instrument position the "
                        "first target)")
    p.add_argument("--noise-distribution", choices=NOISE_DISTRIBUTIONS, default="gaussian",
                   help="gaussian (default) or uniform on +-sqrt(3) sigma (a bounded error)")
    p.add_argument("--seed", type=int, default=0)
    add_output(p, "measurement CSV")
    p.set_defaults(func=run)


def _targets(text: str | None) -> np.ndarray | None:
    """Target positions [m] from ``x,y,z;x,y,z;...`` in millimetres."""
    import numpy as np

    from pincal.units import to_si

    if text is None:
        return None
    try:
        rows = [[float(v) for v in part.split(",")] for part in text.split(";") if part.strip()]
        arr = np.array(rows, dtype=float)
    except ValueError:
        arr = np.zeros((0, 0))
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < 1 or not np.all(np.isfinite(arr)):
        raise UsageError(f"--targets-mm {text!r}: expected 'x,y,z;x,y,z;...' in mm")
    return to_si(arr, "mm")


#: What to do when the robot does not assemble at some commanded rows.
NOT_ASSEMBLED = ("the robot (NOMINAL as commanded, or ACTUAL, which moves there) does not "
                 "assemble at those rows' readings: give ACTUAL a smaller perturbation "
                 "(pincal perturb --sigma-mm), or command poses further from singularities "
                 "(pincal plan --max-condition, smaller) or drop those rows")


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pincal.instruments import (
        DistanceInstrument,
        PointsInstrument,
        PoseInstrument,
        PositionInstrument,
        default_targets,
    )
    from pincal.io.measurement_file import write_measurements
    from pincal.mechanisms.hexapod.simulate import simulate_measurements
    from pincal.units import to_si

    if not (args.noise_mm >= 0 and np.isfinite(args.noise_mm)):
        raise UsageError(f"--noise-mm {args.noise_mm}: must be a non-negative number")
    nominal = geometry_arg(args.nominal)
    actual = geometry_arg(args.actual)
    if is_urdf_robot(nominal):
        from pincal.cli.common import read_readings
        from pincal.workflow import simulate, write_measurements

        table = read_readings(args.poses, nominal)
        targets = _targets(args.targets_mm)
        try:
            meas = simulate(nominal, actual, readings=table.values["readings"],
                            instrument=args.instrument, noise=to_si(args.noise_mm, "mm"),
                            distribution=args.noise_distribution, targets=targets,
                            seed=args.seed, ids=tuple(table.passthrough.get("id", ())))
        except ConvergenceError as err:
            raise err.naming(args.poses, table.passthrough.get("id", ()), NOT_ASSEMBLED) from None
        write_measurements(args.output, meas, nominal, force=args.force, comments=(
            f"pincal simulate: nominal {nominal.name}, actual {actual.name}, instrument "
            f"{args.instrument}, noise {args.noise_mm} mm, seed {args.seed}; commanded at the "
            "joint readings of the input",))
        print(f"wrote {len(meas)} simulated measurements ({args.instrument}, noise "
              f"{args.noise_mm} mm) to {args.output}")
        return 0
    table = read_poses(args.poses)
    poses = np.hstack([table.values["position"], table.values["orientation"]])
    sigma = to_si(args.noise_mm, "mm")
    targets = _targets(args.targets_mm)
    radius = nominal.characteristic_length()
    if args.instrument == "points":
        T = default_targets(radius) if targets is None else targets
        if len(T) < 3:
            raise UsageError("--instrument points needs at least 3 targets")
        instrument = PointsInstrument(T, sigma, args.noise_distribution)
    elif args.instrument == "position":
        instrument = PositionInstrument(np.zeros(3) if targets is None else targets[0], sigma,
                                        args.noise_distribution)
    elif args.instrument == "pose":
        instrument = PoseInstrument(sigma, radius, args.noise_distribution)
    else:
        instrument = DistanceInstrument.default(radius, 0.5 * float(nominal.home_pose[2]), sigma)
        instrument.distribution = args.noise_distribution
    rng = np.random.default_rng(args.seed)
    ids = tuple(table.passthrough.get("id", ())) or ()
    try:
        sim = simulate_measurements(nominal, actual, poses, instrument, rng, ids=ids,
                                    source=args.poses)
    except ConvergenceError as err:
        raise err.naming(args.poses, ids, NOT_ASSEMBLED) from None
    units = nominal.metadata.get("units", {"length": "mm", "angle": "deg"})
    comments = (
        f"pincal simulate: nominal {nominal.name}, actual {actual.name}, instrument "
        f"{args.instrument}, noise {args.noise_mm} mm, seed {args.seed}",
    )
    if args.instrument == "position" and targets is not None and np.any(targets[0]):
        comments += (f"position of target at {targets[0].tolist()} m in the platform frame",)
    write_measurements(args.output, sim.measurements, length_unit=units["length"],
                       angle_unit=units["angle"], reading_unit=nominal.reading_unit_si,
                       force=args.force, comments=comments)
    print(f"wrote {len(sim.measurements)} simulated measurements ({args.instrument}, "
          f"noise {args.noise_mm} mm) to {args.output}")
    return 0
