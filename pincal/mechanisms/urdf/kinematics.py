"""Kinematics of a URDF robot over many readings: Pinocchio's per-pose path, or the
vectorised evaluator of the same tree when it covers the model's joints."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from pincal.exceptions import ConvergenceError
from pincal.mechanisms.urdf.robot import UrdfRobot
from pincal.model.closed_chain import ClosedChainModel

__all__ = ["forward_poses", "assembles", "batched_evaluator", "pinocchio_forward_poses"]

Array = NDArray[np.float64]


def batched_evaluator(chain: ClosedChainModel) -> Any:
    """The vectorised evaluator of ``chain`` (cached on it), or ``None`` when its joints are
    not all covered (then Pinocchio's per-pose path is used)."""
    ev = chain.__dict__.get("_batched_evaluator", False)
    if ev is False:
        from pincal.model.batched import BatchedChain, UnsupportedJoint

        try:
            ev = BatchedChain(chain)
        except UnsupportedJoint:
            ev = None
        chain.__dict__["_batched_evaluator"] = ev
    return ev


def pinocchio_forward_poses(chain: ClosedChainModel, joint_values: Array, *,
                            tol: float = 1e-12) -> tuple[Array, list[Array]]:
    """Poses (N, 6) of the measured frame and configurations, one Newton solve per row."""
    out = np.empty((len(joint_values), 6))
    qs = []
    bad = []
    for n, v in enumerate(np.atleast_2d(joint_values)):
        sol = chain.forward(v, tol=tol)
        if not sol.converged:
            bad.append(n + 1)
        oM = chain.output_placement(sol.q)
        out[n, :3] = oM.translation
        out[n, 3:] = pin.rpy.matrixToRpy(oM.rotation)
        qs.append(sol.q)
    if bad:
        raise ConvergenceError(f"forward kinematics did not converge for rows {bad[:10]} (the "
                               "mechanism does not assemble there)", rows=bad)
    return out, qs


def forward_poses(robot: UrdfRobot, readings: Array, *, tol: float = 1e-12) -> Array:
    """Poses (N, 6) ``[x, y, z, roll, pitch, yaw]`` [m, rad] of the measured frame."""
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    values = robot.joint_values(readings)
    ev = batched_evaluator(robot.chain)
    if ev is not None:
        return ev.poses(ev.forward(values, tol=tol))
    return pinocchio_forward_poses(robot.chain, values, tol=tol)[0]


def assembles(robot: UrdfRobot, readings: Array) -> NDArray[np.bool_]:
    """Whether the mechanism assembles at each row of readings."""
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    values = robot.joint_values(readings)
    ev = batched_evaluator(robot.chain)
    if ev is not None:
        return ev.forward(values, tol=1e-12, raise_on_failure=False).converged
    return np.array([robot.chain.forward(v).converged for v in values], dtype=bool)
