#!/usr/bin/env python3
"""Gepetto's closed-loop models through pincal's reader: closure residual and a noise-free
calibration of each.

Gepetto's example-parallel-robots (github Gepetto/example-parallel-robots; models only,
no calibration; not on PyPI) describes each robot as ``robots/<name>/robot.urdf`` and a
``robot.yaml`` (``closed_loop: [[frameA, frameB], ...]``, ``type: ['3d'|'6d']``,
``name_mot``, optional ``joint_name``/``joint_type``). pincal reads that pair as it is.
Their files are not part of pincal: give this script a local copy::

    python tools/gepetto_check.py /path/to/example-parallel-robots [--markdown docs/gepetto.md]

For each model: does it load, does it assemble at its neutral configuration (the
files give no home), the largest closure residual of the forward kinematics at random
actuator values near there; then a noise-free round trip -- random errors of 0.1-1 mm
and 0.1-1 deg in the parameters a full-pose calibration identifies, poses of the
measured frame (the deepest link the actuated joints determine: the files name none)
simulated at those
configurations, a least-squares and an L-infinity calibration with every joint
placement, offset and closure anchor proposed -- and the calibrated model's error at
fresh configurations.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def determined_frame(robot) -> str:  # noqa: ANN001
    """The deepest link whose pose the actuated joints determine: the files name no
    measured frame, and a link that a free passive dof (a spinning rod, an under-
    constrained loop) moves would give poses the readings do not fix."""
    import pinocchio as pin

    chain = robot.chain
    model, data = chain.model, chain.data
    q = chain.home_configuration()
    _, Jc = chain.closure_jacobian(q)
    pas = chain.passive_v_forward
    if Jc.shape[0] and len(pas):
        _, sv, Vt = np.linalg.svd(Jc[:, pas])
        rank = int(np.sum(sv > 1e-9 * sv[0]))
        N = Vt[rank:].T  # free passive motions
    else:
        N = np.zeros((len(pas), 0))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    best, depth = robot.spec.output_frame, -1
    for fid, f in enumerate(model.frames):
        if f.type != pin.FrameType.BODY:
            continue
        Jf = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        if N.shape[1] and np.abs(Jf[:, pas] @ N).max() > 1e-9:
            continue
        d = len(model.supports[f.parentJoint])
        if d > depth:
            best, depth = f.name, d
    return best


def check(folder: Path, n_fit: int, n_fresh: int, spread: float) -> dict:
    import pincal
    from pincal.error_models.frames import observed_poses
    from pincal.mechanisms.urdf.calibration import random_errors
    from pincal.mechanisms.urdf.kinematics import assembles
    from pincal.rotations import pose_error

    row: dict = {"model": folder.name}
    t0 = time.perf_counter()
    try:
        robot = pincal.load_geometry(folder)
        frame = determined_frame(robot)
        if frame != robot.spec.output_frame:
            robot = robot.replace(spec=robot.spec.with_changes(measured_frame=frame))
    except pincal.PincalError as err:
        row["load"] = f"refused: {err.detail if hasattr(err, 'detail') else err}"[:140]
        return row
    chain = robot.chain
    d = chain.describe()
    row.update(load="ok", nq=d["nq"], nv=d["nv"],
               closures=", ".join(sorted({c.type for c in robot.spec.closures})) +
               f" x{len(robot.spec.closures)}", equations=d["closure_equations"],
               actuated=len(robot.actuated_joints), passive=d["passive_dof"],
               frame=robot.spec.output_frame)
    home = robot.home_readings
    rng = np.random.default_rng(1)

    def configurations(n: int) -> np.ndarray:
        out = []
        while sum(len(o) for o in out) < n:
            cand = home + rng.uniform(-spread, spread, (4 * n, len(home)))
            out.append(cand[assembles(robot, cand, max_condition=1e4)])
            if len(out) > 20:
                break
        return np.vstack(out)[:n]

    q = configurations(n_fit)
    if len(q) < n_fit:
        row["fk"] = f"only {len(q)} of {4 * n_fit * 21} sampled configurations assemble"
        return row
    from pincal.mechanisms.urdf.kinematics import batched_evaluator

    ev = batched_evaluator(chain)
    if ev is not None:
        B = ev.forward(robot.joint_values(q))
        row["fk_residual"] = float(B.residual.max())
        row["evaluator"] = "batched"
    else:
        res = [chain.forward(v).residual for v in robot.joint_values(q)]
        row["fk_residual"] = float(max(res))
        row["evaluator"] = "per pose"
    actual, errors = random_errors(robot, 0.0, np.random.default_rng(2), uniform=(1e-4, 1e-3),
                                   uniform_angles=(math.radians(0.1), math.radians(1.0)),
                                   configurations=q)
    row["errors"] = len(errors)
    try:
        m = pincal.simulate(robot, actual, readings=q, instrument="pose")
        fresh = configurations(n_fresh)
        seen = observed_poses(pincal.forward_kinematics(actual, fresh))
        for method in ("ls", "linf"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cal = pincal.calibrate(robot, m, method=method, outliers="off")
            e = pose_error(seen, pincal.forward_kinematics(cal.calibrated, fresh))
            row[f"{method}_fresh_m"] = float(np.abs(e[:, :3]).max())
            row[f"{method}_fresh_rad"] = float(np.abs(e[:, 3:]).max())
            row["rank"] = f"{cal.rank}/{len(cal.parameters)}"
            row["before_m"] = float(cal.before.position_max)
    except pincal.PincalError as err:
        row["calibration"] = f"failed: {err}"[:140]
    row["seconds"] = round(time.perf_counter() - t0, 1)
    return row


def table(rows: list[dict]) -> str:
    cols = ["model", "load", "nq", "nv", "closures", "equations", "actuated", "passive",
            "frame", "fk_residual", "rank", "before_m", "ls_fresh_m", "linf_fresh_m",
            "linf_fresh_rad", "seconds", "calibration", "fk"]
    head = "| " + " | ".join(cols) + " |"
    sep = "|" + "|".join("---" for _ in cols) + "|"

    def fmt(v: object) -> str:
        if isinstance(v, float):
            return f"{v:.2e}"
        return "" if v is None else str(v)

    return "\n".join([head, sep] + ["| " + " | ".join(fmt(r.get(c)) for c in cols) + " |"
                                    for r in rows])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("copy", type=Path, help="a local copy of Gepetto/example-parallel-robots")
    ap.add_argument("--models", default=None, help="comma-separated model folders (default: all)")
    ap.add_argument("--poses", type=int, default=60)
    ap.add_argument("--fresh", type=int, default=30)
    ap.add_argument("--spread", type=float, default=0.15,
                    help="actuator values drawn within this of the neutral ones [rad, m]")
    ap.add_argument("--markdown", type=Path, default=None,
                    help="replace the table between the gepetto markers in this file")
    args = ap.parse_args(argv)
    robots = args.copy / "robots" if (args.copy / "robots").is_dir() else args.copy
    folders = sorted(p for p in robots.iterdir()
                     if (p / "robot.urdf").is_file() and (p / "robot.yaml").is_file())
    if args.models:
        keep = set(args.models.split(","))
        folders = [p for p in folders if p.name in keep]
    rows = []
    for f in folders:
        print(f"{f.name} ...", file=sys.stderr, flush=True)
        rows.append(check(f, args.poses, args.fresh, args.spread))
    out = table(rows)
    print(out)
    if args.markdown:
        start, end = "<!-- gepetto:start -->", "<!-- gepetto:end -->"
        text = args.markdown.read_text() if args.markdown.exists() else f"{start}\n{end}\n"
        head, rest = text.split(start, 1)
        text = head + start + "\n\n" + out + "\n\n" + end + rest.split(end, 1)[1]
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
