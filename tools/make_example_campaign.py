"""Write examples/campaign/: a simulated measurement campaign in the formats real ones come in.

The paper's robot with its Table 4 errors, actuators that report motor revolutions
(5 mm per revolution nominally, each real gain off by 1-3 %), a laser tracker with a
6-D probe on the platform (quaternion orientation, scalar first), and three sessions:

* day1.csv -- 60 poses, tracker at its first place, 2 gross errors (P017, P044);
* day2.csv -- 48 poses after the tracker was moved and turned (a new session);
* check.csv -- 30 validation poses taken later with the day-2 set-up, believed unchanged,
  but the tracker had been bumped by about 1.7 mm and 0.25 deg (its rows say session day2;
  ``pincal validate --register instrument`` re-fits the frame);
* readings.csv -- readings to predict (``pincal fk --frame instrument``);
* hexapod.yaml -- the nominal geometry with its actuators' nominal gains;
* truth.yaml -- the simulated robot's true geometry (to compare a calibration with).

The README's campaign example runs on these files; tests/test_readme.py runs it.

    python tools/make_example_campaign.py [--out examples/campaign] [--seed 2026]

Seeded: the same command writes the same files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pincal  # noqa: E402
from pincal.io.tables import write_table  # noqa: E402
from pincal.measurements import Measurements  # noqa: E402
from pincal.mechanisms.hexapod.geometry_file import write_geometry  # noqa: E402
from pincal.rotations import rpy_to_matrix  # noqa: E402

NOISE = 0.05e-3  # tracker noise per position coordinate [m]
TRACKER_DAY1 = np.array([2.10, -1.40, 0.35, np.radians(1.5), np.radians(-2.0), np.radians(95.0)])
TRACKER_DAY2 = np.array([-1.80, 2.60, 0.20, np.radians(-1.0), np.radians(0.8), np.radians(-130.0)])
#: The move after day 2: about 1.7 mm and 0.25 deg.
MOVE = np.array([0.0012, -0.0011, 0.0004, np.radians(0.15), np.radians(-0.2), np.radians(0.0)])
PROBE = np.array([0.045, -0.030, 0.055, 0.0, 0.0, np.radians(30.0)])  # probe on the platform
OUTLIERS = {"day1": (16, 43)}  # P017, P044: the probe bumped


def quaternions(rpy: np.ndarray) -> np.ndarray:
    """Unit quaternions (N, 4) [w, x, y, z] of RPY angles (N, 3), w >= 0."""
    R = rpy_to_matrix(rpy)
    w = 0.5 * np.sqrt(np.maximum(1.0 + np.trace(R, axis1=1, axis2=2), 0.0))
    x = 0.5 * np.sqrt(np.maximum(1.0 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2], 0.0))
    y = 0.5 * np.sqrt(np.maximum(1.0 - R[:, 0, 0] + R[:, 1, 1] - R[:, 2, 2], 0.0))
    z = 0.5 * np.sqrt(np.maximum(1.0 - R[:, 0, 0] - R[:, 1, 1] + R[:, 2, 2], 0.0))
    x = np.copysign(x, R[:, 2, 1] - R[:, 1, 2])
    y = np.copysign(y, R[:, 0, 2] - R[:, 2, 0])
    z = np.copysign(z, R[:, 1, 0] - R[:, 0, 1])
    q = np.stack([w, x, y, z], axis=1)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def write_tracker_file(path: Path, m: Measurements, session: str | None, note: str) -> None:
    cols: list = [("id", list(m.ids))]
    if session:
        cols.append(("session", [session] * len(m)))
    cols += [(f"s{k + 1}_rev", m.readings[:, k]) for k in range(6)]
    cols += [(f"{c}_mm", m.poses[:, k] * 1e3) for k, c in enumerate("xyz")]
    q = quaternions(m.poses[:, 3:])
    cols += [(c, q[:, k]) for k, c in enumerate(("qw", "qx", "qy", "qz"))]
    write_table(path, cols, force=True, comments=(note,),
                formatter=lambda v: f"{v:.6f}" if abs(v) < 1e4 else f"{v:.4f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="examples/campaign")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    nominal = pincal.load_geometry("seed-hexapod").replace(
        reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0),
        name="docking-hexapod", metadata={
            "units": {"length": "mm", "angle": "deg"},
            "description": "the paper's hexapod with motor-revolution readings (5 mm/rev)"})
    truth = pincal.perturb(nominal, errors="table4").replace(name="docking-hexapod (true)")
    gains = nominal.gain_values * (1 + 0.03 * rng.choice([-1, 1], 6) * rng.uniform(0.33, 1.0, 6))
    truth = truth.replace(gains=gains)
    write_geometry(out / "hexapod.yaml", nominal, header=(
        "Nominal geometry of the example campaign: the paper's robot (Table 1), actuators\n"
        "reporting motor revolutions, 5 mm each (written by tools/make_example_campaign.py)"))
    write_geometry(out / "truth.yaml", truth, header=(
        "The simulated robot's TRUE geometry (paper Table 4 errors, gains off by 1-3 %):\n"
        "what a calibration should find; the tracker frames are per session and not here"))
    sessions = (("day1", TRACKER_DAY1, 60), ("day2", TRACKER_DAY2, 48))
    from pincal.error_models.frames import compose_poses

    day3 = compose_poses(MOVE, TRACKER_DAY2)
    for name, tracker, n in (*sessions, ("check", day3, 30)):
        robot = truth.replace(instrument_T_base=tracker, output_T_target=PROBE)
        poses = pincal.plan(nominal, n, design="random", seed=rng).poses
        m = pincal.simulate(nominal, robot, poses, instrument="pose", noise=NOISE, seed=rng,
                            ids=[f"{name[0].upper()}{k + 1:03d}" if name == "check" else f"P{k + 1:03d}"
                                 for k in range(n)])
        P = m.poses.copy()
        for row in OUTLIERS.get(name, ()):
            P[row, :3] += rng.choice([-1, 1], 3) * rng.uniform(2e-3, 4e-3, 3)
        m = Measurements(m.readings, P, ids=m.ids)
        note = (f"laser tracker with a 6-D probe, session {name}: readings in motor revolutions, "
                "position in mm, orientation as a unit quaternion (scalar first)")
        write_tracker_file(out / f"{name}.csv", m, "day2" if name == "check" else name, note)
    # Readings to predict with the calibrated model (no measured pose).
    poses = pincal.plan(nominal, 5, design="random", seed=rng).poses
    poses = nominal.home_pose + 0.8 * (poses - nominal.home_pose)  # well inside the workspace
    s = pincal.inverse_kinematics(truth, poses)
    write_table(out / "readings.csv", [("id", [f"R{k + 1}" for k in range(5)])]
                + [(f"s{k + 1}_rev", s[:, k]) for k in range(6)], force=True,
                comments=("actuator readings (motor revolutions) to turn into tracker poses",),
                formatter=lambda v: f"{v:.6f}")
    print(f"wrote {out}/hexapod.yaml, truth.yaml, day1.csv, day2.csv, check.csv, readings.csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
