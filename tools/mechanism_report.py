#!/usr/bin/env python3
"""The numbers of docs/mechanisms.md: identifiable counts and noise-free round trips of every
shipped mechanism (the same checks as tests/test_mechanisms.py, with their values printed).

    python tools/mechanism_report.py [--markdown docs/mechanisms.md]

Per mechanism and measurement kind: the proposed parameters, the placement model's rank
on three pose sets (seeds 1, 2, 3), the independent count, and for each method the
calibrated robot's largest position and orientation error at 25 fresh configurations,
after errors of 0.1-1 mm and 0.1-1 deg in the identifiable parameters (noise-free).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CASES = [  # name, instrument, frames, every placement proposed, independent count, how
    ("seed-hexapod.urdf", "pose", (), False, 42, "the analytic physical model (b, a, l0)"),
    ("seed-hexapod.urdf", "pose", (), True, 48, "independent distance model, U offsets"),
    ("6-rus", "pose", (), True, 72, "independent distance model, U offsets"),
    ("6-pus", "pose", (), True, 60, "independent distance model, U offsets"),
    ("delta", "pose", (), True, 48, "independent distance model, U offsets"),
    ("delta", "position", (), True, 44, "independent distance model, U offsets"),
    ("five-bar", "position", (), False, 11, "hand count (planar parameters)"),
    ("ur5", "pose", ("instrument", "target"), True, 30, "4R + 2P + 6"),
    ("ur5", "position", ("instrument", "target"), True, 27, "4R + 2P + 6 - 3"),
    ("panda", "pose", ("instrument", "target"), True, 34, "4R + 2P + 6"),
]


def main(argv: list[str] | None = None) -> int:
    import pincal
    from pincal.error_models.frames import observed_poses
    from pincal.rotations import pose_error
    from tests.test_mechanisms import configurations, full_placement, placement_rank

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args(argv)
    from pincal.mechanisms.urdf.calibration import random_errors

    rows = []
    for name, inst, frames, full, independent, how in CASES:
        robot = pincal.load_geometry(name)
        if full:
            robot = full_placement(robot)
        if name in ("ur5", "panda"):
            robot = robot.replace(output_T_target=np.array([0.02, 0.03, 0.05, 0, 0, 0]))
        comps = (True,) * 6 if inst == "pose" else (True, True, True, False, False, False)
        ranks = [placement_rank(robot, configurations(robot, 40, s), comps, frames)
                 for s in (1, 2, 3)]
        actual, _ = random_errors(robot, 0.0, np.random.default_rng(0), components=comps,
                                  uniform=(1e-4, 1e-3),
                                  uniform_angles=(math.radians(0.1), math.radians(1.0)))
        if frames:
            actual = actual.replace(instrument_T_base=np.array([0.8, -0.4, 0.2, 0.1, -0.05, 0.3]),
                                    output_T_target=np.array([0.01, 0.02, 0.03, 0.05, 0.1, -0.1]))
        m = pincal.simulate(robot, actual, readings=configurations(robot, 50, 1), instrument=inst)
        fresh = configurations(robot, 25, 7)
        seen = observed_poses(pincal.forward_kinematics(actual, fresh), actual.instrument_T_base,
                              actual.output_T_target)
        errs = []
        for method in ("linf", "ls", "l1"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cal = pincal.calibrate(robot, m, method=method, unknown_frames=frames,
                                       outliers="off")
            c = cal.calibrated
            e = pose_error(seen, observed_poses(pincal.forward_kinematics(c, fresh),
                                                c.instrument_T_base, c.output_T_target))
            pos = float(np.abs(e[:, :3]).max())
            rot = float(np.abs(e[:, 3:]).max()) if inst == "pose" else float("nan")
            errs.append(f"{pos:.1e} m" + ("" if inst != "pose" else f", {rot:.1e} rad"))
        n_params = len(cal.parameters)
        rows.append(f"| {name} | {inst}{' + unknown frames' if frames else ''} | {n_params} | "
                    f"{', '.join(map(str, ranks))} | {independent} ({how}) | "
                    + " | ".join(errs) + " |")
        print(rows[-1], flush=True)
    table = ("| mechanism | measured | proposed | rank, 3 pose sets | independent count | "
             "L∞ fresh error | LS fresh error | L1 fresh error |\n|---|---|---|---|---|---|---|---|\n"
             + "\n".join(rows))
    if args.markdown:
        start, end = "<!-- mechanisms:start -->", "<!-- mechanisms:end -->"
        text = args.markdown.read_text()
        head, rest = text.split(start, 1)
        args.markdown.write_text(head + start + "\n\n" + table + "\n\n" + end
                                 + rest.split(end, 1)[1])
    return 0


if __name__ == "__main__":
    sys.exit(main())
