"""The hexapod's design space: its workspace, stroke, singularity margin and
the identification Jacobian of a chosen error model."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pincal.choices import DEFAULT_MAX_CONDITION
from pincal.design import DesignSpace
from pincal.exceptions import InputError
from pincal.identify.problem import row_weights
from pincal.mechanisms.hexapod.calibration import make_model
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.input_checks import same_branch_as_home
from pincal.mechanisms.hexapod.kinematics import (
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
)

__all__ = ["hexapod_design_space", "DEFAULT_MAX_CONDITION"]



def hexapod_design_space(
    geometry: HexapodGeometry,
    *,
    model: str = "physical",
    rot_weight: float | None = None,
    components: tuple[bool, ...] = (True,) * 6,
    max_condition: float = DEFAULT_MAX_CONDITION,
    stroke_margin: float = 0.0,
) -> DesignSpace:
    """Design space of ``geometry``: its workspace box (required), the stroke (less
    ``stroke_margin`` [m]) and ``max_condition`` as constraints, ``model``'s Jacobian."""
    if geometry.workspace is None:
        raise InputError(f"geometry {geometry.name!r} has no workspace: pose design needs a "
                         "'workspace:' block")
    em = make_model(geometry, model)
    w = row_weights(geometry.characteristic_length() if rot_weight is None else rot_weight)
    comp = np.asarray(components, dtype=bool)
    bounds = geometry.workspace_absolute()

    def feasible(poses: NDArray[np.float64]) -> NDArray[np.bool_]:
        poses = np.atleast_2d(poses)
        ok = np.all((poses >= bounds[:, 0] - 1e-12) & (poses <= bounds[:, 1] + 1e-12), axis=1)
        s = inverse_kinematics(geometry, poses)
        if geometry.stroke is not None:
            lo, hi = geometry.stroke
            ok &= np.all((s >= lo + stroke_margin) & (s <= hi - stroke_margin), axis=1)
        cond = jacobian_condition(geometry, leg_jacobian(geometry, poses))
        ok &= cond <= max_condition
        if np.any(ok):
            # Reachable from home without crossing a singularity.
            idx = np.nonzero(ok)[0]
            ok[idx] = same_branch_as_home(geometry, poses[idx], max_condition=max_condition)
        return ok

    def jacobian(poses: NDArray[np.float64]) -> NDArray[np.float64]:
        poses = np.atleast_2d(poses)
        s = inverse_kinematics(geometry, poses)
        J = em.jacobian(em.zero(), s, poses)  # at the nominal poses (no FK needed)
        return J[:, comp, :] * w[comp][None, :, None]

    return DesignSpace(bounds=bounds, feasible=feasible, jacobian=jacobian,
                       names=em.parameter_names)
