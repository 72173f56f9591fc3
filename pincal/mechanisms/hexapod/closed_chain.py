"""The hexapod as a Pinocchio closed-chain model, in pincal's pose/reading terms.

A thin adapter over the generic :class:`pincal.model.ClosedChainModel`: it
renders the geometry's URDF, and converts between hexapod poses
``[x, y, z, roll, pitch, yaw]`` / readings ``s_i`` and Pinocchio
configurations. The prismatic joint value *is* the reading ``s_i`` (the leg
offset ``l0_i`` lives in the prismatic joint's placement) times the actuator
gain ``k_i`` (1 for length readings without a gain).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from pincal.exceptions import ConvergenceError
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.urdf import closure_spec, render_urdf
from pincal.model.closed_chain import ClosedChainModel
from pincal.rotations import matrix_to_rpy, rpy_to_matrix

__all__ = ["HexapodClosedChain"]

Array = NDArray[np.float64]


class HexapodClosedChain:
    """Pinocchio closed-chain kinematics of a hexapod geometry."""

    def __init__(self, geometry: HexapodGeometry) -> None:
        self.geometry = geometry
        xml = render_urdf(geometry)
        self.chain = ClosedChainModel.from_xml(
            xml, closure_spec(geometry, f"{geometry.name}.urdf"), source=f"{geometry.name}.urdf"
        )

    @classmethod
    def from_chain(cls, geometry: HexapodGeometry, chain: ClosedChainModel) -> HexapodClosedChain:
        self = cls.__new__(cls)
        self.geometry = geometry
        self.chain = chain
        return self

    def pose_of(self, q: Array) -> Array:
        """Platform pose ``[x, y, z, roll, pitch, yaw]`` of configuration ``q``."""
        oM = self.chain.output_placement(q)
        return np.concatenate([oM.translation, matrix_to_rpy(oM.rotation)])

    def forward_kinematics(self, readings: ArrayLike, *, tol: float = 1e-12) -> tuple[Array, Array]:
        """Poses (N, 6) and the closure residuals (N,) [m] for readings (N, 6) [m]."""
        s = np.atleast_2d(np.asarray(readings, dtype=float)) * self.geometry.gain_values
        sols = self.chain.forward_batch(s, tol=tol)
        poses = np.array([self.pose_of(sol.q) for sol in sols])
        return poses, np.array([sol.residual for sol in sols])

    def inverse_kinematics(self, poses: ArrayLike, *, tol: float = 1e-12) -> Array:
        """Readings (N, 6) [m] for poses (N, 6) [m, rad], solved on the closures."""
        q = np.atleast_2d(np.asarray(poses, dtype=float))
        out = np.empty((q.shape[0], 6))
        bad = []
        for k, row in enumerate(q):
            oM = pin.SE3(rpy_to_matrix(row[3:]), row[:3].copy())
            sol = self.chain.inverse(oM, tol=tol)
            if not sol.converged:
                bad.append(k + 1)
            out[k] = self.chain.actuated(sol.q) / self.geometry.gain_values
        if bad:
            raise ConvergenceError(f"closed-chain inverse kinematics did not converge for rows {bad[:10]}",
                                   rows=bad)
        return out
