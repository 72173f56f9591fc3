#!/usr/bin/env python3
"""pincal and FIGAROH side by side on FIGAROH's own UR10 calibration data.

FIGAROH (PyPI ``figaroh``; examples in github thanhndv212/figaroh-examples) calibrates
serial robots. Its ``examples/ur10/`` ships a UR10 URDF and 23 measured poses of the
wrist (``data/calibration.csv``: the six joint angles [rad] and the measured pose ``x1,
y1, z1`` [m], ``phix1, phiy1, phiz1`` [rad] -- roll, pitch, yaw with R = Rz Ry Rx, as
FIGAROH's own forward model writes them), with unknown base (camera) and tool frames.
Neither file is part of pincal: give this script a local copy::

    python tools/figaroh_compare.py /path/to/figaroh-examples [--markdown docs/figaroh.md]

Both tools fit the same data: pincal with every joint placement and offset proposed and
the instrument and target frames unknown (least squares and L-infinity); FIGAROH 1.0
with its example's unified configuration (``ur10_unified_config_simple.yaml``:
``full_params``, base and tip frames unknown) run through its ``BaseCalibration`` and
default cost, with the one change 1.0 requires (``regularization_coefficient`` 0: 1.0
refuses the old penalty). Errors are computed the same way for both: per pose, the
distance between measured and predicted wrist positions, and the angle between the
measured and predicted orientations. The held-out error is a 5-fold cross-validation on
one fixed split (seed 0): each tool is fitted on four folds and predicts the fifth.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
          "wrist_2_joint", "wrist_3_joint")
CONFIG = "config/ur10_unified_config_simple.yaml"


def read_data(example: Path) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles (N, 6) [rad] and measured wrist poses (N, 6) [m, rad RPY]."""
    import csv

    rows = list(csv.DictReader((example / "data" / "calibration.csv").read_text().splitlines()))
    q = np.array([[float(r[j]) for j in JOINTS] for r in rows])
    pose = np.array([[float(r[k]) for k in ("x1", "y1", "z1", "phix1", "phiy1", "phiz1")]
                     for r in rows])
    return q, pose


def errors(measured: np.ndarray, predicted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: position error [m] and orientation error angle [rad]."""
    from pincal.rotations import rpy_to_matrix

    dp = np.linalg.norm(measured[:, :3] - predicted[:, :3], axis=1)
    R = np.swapaxes(rpy_to_matrix(measured[:, 3:]), 1, 2) @ rpy_to_matrix(predicted[:, 3:])
    ang = np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return dp, ang


def pincal_robot(example: Path, tmp: Path):  # noqa: ANN201
    import shutil

    import pincal

    shutil.copy(example / "urdf" / "ur10_robot.urdf", tmp / "ur10.urdf")
    (tmp / "ur10.closures.yaml").write_text(
        "schema: pincal.closures/2\nrobot: ur10\nurdf: ur10.urdf\nmeasured_frame: wrist_3_link\n"
        f"actuated_joints: [{', '.join(JOINTS)}]\nclosures: []\n"
        "home: {joints: {shoulder_pan_joint: 0.0, shoulder_lift_joint: -1.5708, "
        "elbow_joint: 1.5708, wrist_1_joint: -1.5708, wrist_2_joint: -1.5708, "
        "wrist_3_joint: 0.0}}\n")
    return pincal.load_geometry(tmp / "ur10.urdf")


def pincal_fit(robot, q: np.ndarray, pose: np.ndarray, method: str,  # noqa: ANN001, ANN201
               rot_weight: float | None = None):
    import pincal
    from pincal.measurements import Measurements

    m = Measurements(q, pose, source="figaroh-examples/ur10/data/calibration.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pincal.calibrate(robot, m, method=method, unknown_frames=("instrument", "target"),
                                outliers="off", rot_weight=rot_weight)


def pincal_predict(cal, q: np.ndarray) -> np.ndarray:  # noqa: ANN001
    import pincal
    from pincal.error_models.frames import observed_poses

    c = cal.calibrated
    return observed_poses(pincal.forward_kinematics(c, q), c.instrument_T_base,
                          c.output_T_target)


class _Robot:
    """What FIGAROH's BaseCalibration needs of a robot: the model (its URDF's meshes are
    not in the examples repository, so no geometry is loaded), its data, a neutral q."""

    def __init__(self, urdf: Path) -> None:
        import pinocchio as pin

        self.model = pin.buildModelFromUrdf(str(urdf))
        self.data = self.model.createData()
        self.q0 = pin.neutral(self.model)


def figaroh_fit(example: Path, held_out: list[int]):  # noqa: ANN201
    """FIGAROH's calibration without the rows ``held_out``; ``(calibration, result)``."""
    import yaml
    from figaroh.calibration.base_calibration import BaseCalibration

    d = yaml.safe_load((example / CONFIG).read_text())
    d["tasks"]["calibration"]["parameters"]["regularization_coefficient"] = 0
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(d, f)
    cwd = os.getcwd()
    os.chdir(example)  # its data path is relative to the example
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            c = BaseCalibration(_Robot(example / "urdf" / "ur10_robot.urdf"), f.name,
                                del_list=list(held_out))
            c.calib_config["known_baseframe"] = False
            c.calib_config["known_tipframe"] = False
            c.initialize()
            res = c.solve(enable_logging=False, plotting=False)
    finally:
        os.chdir(cwd)
        os.unlink(f.name)
    return c, res


def figaroh_predict(c, x: np.ndarray, q: np.ndarray) -> np.ndarray:  # noqa: ANN001
    from figaroh.calibration.calibration_tools import calc_updated_fkm

    full = np.tile(c.q_measured[:1], (len(q), 1))
    for k, j in enumerate(JOINTS):
        full[:, c.model.joints[c.model.getJointId(j)].idx_q] = q[:, k]
    config = dict(c.calib_config, NbSample=len(q))  # it loops over NbSample rows
    return calc_updated_fkm(c.model, c.data, x, full, config).reshape(6, -1).T


def stats(dp: np.ndarray, ang: np.ndarray) -> str:
    return (f"{np.sqrt(np.mean(dp**2)) * 1e3:.2f} / {dp.max() * 1e3:.2f} mm, "
            f"{np.degrees(np.sqrt(np.mean(ang**2))):.3f} / {np.degrees(ang.max()):.3f} deg")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("copy", type=Path, help="a local copy of thanhndv212/figaroh-examples")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--markdown", type=Path, default=None,
                    help="replace the table between the figaroh markers in this file")
    args = ap.parse_args(argv)
    example = args.copy / "examples" / "ur10"
    q, pose = read_data(example)
    n = len(q)
    try:
        from importlib.metadata import version

        import figaroh

        fig_version = version("figaroh")
        del figaroh
    except ImportError:
        fig_version = None
        print("figaroh is not installed here: pincal only (pip install figaroh)", file=sys.stderr)
    rng = np.random.default_rng(0)
    folds = np.array_split(rng.permutation(n), args.folds)
    rows: list[tuple[str, str, str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        robot = pincal_robot(example, Path(tmp))
        L = robot.characteristic_length()
        for method, rot in (("ls", None), ("linf", None), ("ls", 0.1), ("linf", 0.1)):
            cal = pincal_fit(robot, q, pose, method, rot)
            fit = stats(*errors(pose, pincal_predict(cal, q)))
            held = [np.concatenate(x) for x in zip(*[
                errors(pose[f], pincal_predict(pincal_fit(robot, np.delete(q, f, 0),
                                                          np.delete(pose, f, 0), method, rot),
                                               q[f]))
                for f in folds])]
            rows.append((f"pincal {method}, {L if rot is None else rot:.3g} m/rad",
                         f"{cal.rank} of {len(cal.parameters)}", fit, stats(*held)))
    if fig_version is not None:
        c, res = figaroh_fit(example, [])
        fit = stats(*errors(pose, figaroh_predict(c, res.x, q)))
        held_parts = []
        for f in folds:
            cf, rf = figaroh_fit(example, sorted(int(i) for i in f))
            held_parts.append(errors(pose[f], figaroh_predict(cf, rf.x, q[f])))
        held = [np.concatenate(x) for x in zip(*held_parts)]
        rows.append((f"FIGAROH {fig_version} (LM)", f"{len(c.calib_config['param_name'])}",
                     fit, stats(*held)))
    head = ("| tool | identifiable parameters | fit error, RMS / max (23 poses) | "
            f"{args.folds}-fold held-out error, RMS / max |\n|---|---|---|---|")
    table = head + "\n" + "\n".join(f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows)
    print(table)
    if args.markdown:
        start, end = "<!-- figaroh:start -->", "<!-- figaroh:end -->"
        text = args.markdown.read_text() if args.markdown.exists() else f"{start}\n{end}\n"
        head_, rest = text.split(start, 1)
        args.markdown.write_text(head_ + start + "\n\n" + table + "\n\n" + end
                                 + rest.split(end, 1)[1])
    return 0


if __name__ == "__main__":
    sys.exit(main())
