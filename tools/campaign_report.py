"""Reproduce the table of docs/campaigns.md: a simulated campaign that looks like a real one.

The paper's robot with its Table 4 errors; actuators reporting motor revolutions
(5 mm per revolution nominally, each gain off by 1-3 %); a 6-D tracker whose frame
is rotated 90 deg about z, 20 and -15 deg about x and y and shifted by
(2.0, -1.5, 0.4) m; a target 50-60 mm from the platform origin, turned by 40 deg;
80 random poses of which 2 (2.5 %) carry a gross error; 40 validation poses.
Least squares with ``--gains --unknown-frames instrument,target --exclude-outliers``
against an oracle (true frames to start from, true outliers removed) and two
ablations (outliers kept, gains not identified). Then the tracker is moved (by
1.7 mm and 0.25 deg) before 40 more validation poses: their validation raw and with
the instrument frame re-registered (``--register instrument``), against the oracle
(the true geometry, registered the same way); and the 80 poses measured as two
sessions (40 and 40, the tracker moved and turned by 120 deg in between) in one
calibration, validated on the moved tracker's poses.

    python tools/campaign_report.py [--noise-mm 0.1 0.3 1.0] [--seed 91]

Prints validation position error (RMS / max, mm) per noise level and which poses
the outlier screening named. Seeded: the same command prints the same table.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pincal.exceptions import PincalWarning  # noqa: E402
from pincal.instruments import PoseInstrument  # noqa: E402
from pincal.measurements import Measurements  # noqa: E402
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod  # noqa: E402
from pincal.mechanisms.hexapod.error_tables import load_error_set  # noqa: E402
from pincal.mechanisms.hexapod.geometry_file import load_geometry  # noqa: E402
from pincal.mechanisms.hexapod.simulate import simulate_measurements  # noqa: E402
from pincal.validation import validate_robot as validate  # noqa: E402

INSTRUMENT_T_BASE = np.array([2.0, -1.5, 0.4, np.radians(20), np.radians(-15), np.radians(90)])
PLATFORM_T_TARGET = np.array([0.05, -0.03, 0.06, np.radians(2), np.radians(-3), np.radians(40)])
OUTLIER_ROWS = (7, 41)  # P008, P042
FRAMES = ("instrument", "target")


def robots(seed: int):
    """Nominal (revolution readings) and actual geometry (Table 4 errors, gains, frames)."""
    rng = np.random.default_rng(seed)
    nominal = load_geometry("seed-hexapod").replace(reading_unit="rev", gains=np.full(6, 0.005),
                                                    stroke=(-180.0, 180.0))
    actual = load_error_set("table4").actual(nominal)
    gains = nominal.gain_values * (1 + 0.03 * rng.choice([-1, 1], 6) * rng.uniform(0.33, 1.0, 6))
    actual = actual.replace(gains=gains, instrument_T_base=INSTRUMENT_T_BASE,
                            output_T_target=PLATFORM_T_TARGET)
    return nominal, actual, rng


def measure(nominal, actual, n: int, noise: float, rng, outliers=(), outlier_size=5e-3):
    lim = nominal.workspace_absolute()
    poses = rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))
    ids = tuple(f"P{k + 1:03d}" for k in range(n))
    instrument = PoseInstrument(noise, nominal.characteristic_length())
    meas = simulate_measurements(nominal, actual, poses, instrument, rng, ids=ids).measurements
    measured = meas.poses.copy()
    for r in outliers:  # gross errors: 3 sigma-of-size displacements of the target
        measured[r, :3] += outlier_size * rng.normal(size=3) / np.sqrt(3) * 3
    return Measurements(meas.readings, measured, ids=ids)


def position_error(result, nominal, check) -> tuple[float, float]:
    after = validate(result.calibrated, nominal, check).after
    return after.position_rms * 1e3, after.position_max * 1e3


MOVE = np.array([0.0012, -0.0011, 0.0004, np.radians(0.15), np.radians(-0.2), 0.0])
SECOND_PLACE = np.array([-1.8, 2.6, 0.2, np.radians(-1.0), np.radians(0.8), np.radians(-30.0)])


def registered_rms(robot, nominal, check) -> tuple[float, float]:
    """Validation position RMS [mm]: raw (the robot's own frames) and registered."""
    v = validate(robot, nominal, check, register="instrument")
    return v.after.position_rms * 1e3, v.after_registered.position_rms * 1e3


def run(noise: float, seed: int) -> dict[str, object]:
    nominal, actual, rng = robots(seed)
    meas = measure(nominal, actual, 80, noise, rng, OUTLIER_ROWS, max(20 * noise, 5e-3))
    check = measure(nominal, actual, 40, 0.0, np.random.default_rng(seed + 1))
    kw = dict(method="ls", unknown_frames=FRAMES)
    keep = np.ones(len(meas), dtype=bool)
    keep[list(OUTLIER_ROWS)] = False
    oracle_nominal = nominal.replace(instrument_T_base=INSTRUMENT_T_BASE,
                                     output_T_target=PLATFORM_T_TARGET)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        t0 = time.perf_counter()
        pose = calibrate_hexapod(nominal, meas, gains=True, outliers="exclude", **kw)
        t_pose = time.perf_counter() - t0
        leg = calibrate_hexapod(nominal, meas, gains=True, outliers="exclude", residual="leg", **kw)
        oracle = calibrate_hexapod(oracle_nominal, meas.subset(keep), gains=True, outliers="off", **kw)
        kept = calibrate_hexapod(nominal, meas, gains=True, outliers="off", **kw)
        no_gains = calibrate_hexapod(nominal, meas, gains=False, outliers="exclude", **kw)
    # The tracker was moved before a second validation set.
    from pincal.error_models.frames import compose_poses

    moved = actual.replace(instrument_T_base=compose_poses(MOVE, INSTRUMENT_T_BASE))
    check_moved = measure(nominal, moved, 40, noise, np.random.default_rng(seed + 2))
    raw, reg = registered_rms(pose.calibrated, nominal, check_moved)
    _, oracle_reg = registered_rms(moved, nominal, check_moved)
    # Two sessions: the same 80 poses, the second half from another tracker place.
    from pincal.measurements import combine_sessions

    elsewhere = actual.replace(instrument_T_base=SECOND_PLACE)
    rng2 = np.random.default_rng(seed + 3)
    day1 = measure(nominal, actual, 40, noise, rng2, (7,), max(20 * noise, 5e-3))
    day2 = measure(nominal, elsewhere, 40, noise, rng2, (1,), max(20 * noise, 5e-3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        sessions = calibrate_hexapod(nominal, combine_sessions([day1, day2], ["day1", "day2"]),
                                     gains=True, outliers="exclude", **kw)
    _, sessions_reg = registered_rms(sessions.calibrated, nominal, check_moved)
    return {
        "moved_raw": raw, "moved_registered": reg, "moved_oracle": oracle_reg,
        "sessions_registered": sessions_reg,
        "sessions_named": sorted(sessions.notes.get("outliers", {}).get("ids", [])),
        "pose": position_error(pose, nominal, check),
        "leg": position_error(leg, nominal, check),
        "oracle": position_error(oracle, nominal, check),
        "kept": position_error(kept, nominal, check),
        "no_gains": position_error(no_gains, nominal, check),
        "named": sorted(pose.notes.get("outliers", {}).get("ids", [])),
        "named_leg": sorted(leg.notes.get("outliers", {}).get("ids", [])),
        "gain_error": float(np.max(np.abs(pose.calibrated.gains - actual.gains)) / 0.005),
        "seconds": t_pose,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--noise-mm", type=float, nargs="+", default=[0.1, 0.3, 1.0])
    ap.add_argument("--seed", type=int, default=91)
    args = ap.parse_args(argv)
    print("| tracker noise | pincal, pose space | pincal, leg space | oracle | outliers kept "
          "| without the gains | outliers named (pose / leg) | max gain error | time (pose) |")
    print("|---|---:|---:|---:|---:|---:|---|---:|---:|")
    results = {}
    for noise_mm in args.noise_mm:
        r = results[noise_mm] = run(noise_mm * 1e-3, args.seed)

        def cell(key: str, r: dict = r) -> str:
            rms, mx = r[key]
            return f"{rms:.4f} / {mx:.3f}"

        print(f"| {noise_mm:g} mm | {cell('pose')} | {cell('leg')} | {cell('oracle')} | {cell('kept')} "
              f"| {cell('no_gains')} | {', '.join(r['named'])} / {', '.join(r['named_leg'])} "  # type: ignore[arg-type]
              f"| {100 * r['gain_error']:.3f} % | {r['seconds']:.2f} s |")
    print("\n(validation position error at 40 fresh poses, RMS / max in mm; gain error relative "
          "to the nominal 5 mm/rev)")
    print("\nThe tracker moved by 1.7 mm and 0.25 deg before 40 more validation poses "
          "(validation position RMS, mm):\n")
    print("| tracker noise | raw (the calibration's frame) | registered (`--register instrument`) "
          "| oracle, registered | two sessions in one calibration, registered | outliers named "
          "(two sessions) |")
    print("|---|---:|---:|---:|---:|---|")
    for noise_mm in args.noise_mm:
        r = results[noise_mm]
        print(f"| {noise_mm:g} mm | {r['moved_raw']:.4f} | {r['moved_registered']:.4f} | "
              f"{r['moved_oracle']:.4f} | {r['sessions_registered']:.4f} | "
              f"{', '.join(r['sessions_named'])} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
