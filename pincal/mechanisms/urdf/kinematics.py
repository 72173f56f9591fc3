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

__all__ = ["forward_poses", "assembles", "batched_evaluator", "pinocchio_forward_poses",
           "closure_rank"]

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


def assembles(robot: UrdfRobot, readings: Array, *, max_condition: float = 100.0
              ) -> NDArray[np.bool_]:
    """Whether the mechanism assembles at each row of readings, away from singularities:
    the passive joints' closure Jacobian has a condition number of at most
    ``max_condition`` (a configuration near a singularity is one where small errors move
    the output far, or where the mechanism stops assembling)."""
    readings = np.atleast_2d(np.asarray(readings, dtype=float))
    values = robot.joint_values(readings)
    chain = robot.chain
    if chain.n_constraints == 0:
        return np.ones(len(values), dtype=bool)
    ev = batched_evaluator(chain)
    if ev is not None:
        return ev.assembles(values, max_condition=max_condition)
    out = np.zeros(len(values), dtype=bool)
    rank = closure_rank(chain)
    for n, v in enumerate(values):
        sol = chain.forward(v)
        if sol.converged:
            _, Jc = chain.closure_jacobian(sol.q)
            sv = np.linalg.svd(Jc[:, chain.passive_v_forward], compute_uv=False)
            out[n] = sv[rank - 1] > 0 and sv[0] / sv[rank - 1] <= max_condition
    return out


def closure_rank(chain: ClosedChainModel) -> int:
    """The rank of the passive joints' closure Jacobian at home (closures of a planar loop
    written as 3-D points are redundant: that is structure, not a singularity)."""
    r = chain.__dict__.get("_closure_rank")
    if r is None:
        _, Jc = chain.closure_jacobian(chain.home_configuration())
        r = int(np.linalg.matrix_rank(Jc[:, chain.passive_v_forward], tol=1e-9 * max(
            np.abs(Jc).max(), 1e-300)))
        chain.__dict__["_closure_rank"] = r
    return r
