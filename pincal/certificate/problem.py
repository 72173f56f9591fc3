"""What is certified: the linearised measurement rows at the deployed parameters with
callbacks for the workspace, how hard to search, and both certificates of a problem."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

@dataclass
class CertificationProblem:
    """The linearised measurement rows at the deployed parameters, and the workspace.

    Attributes
    ----------
    A, b:
        Weighted identification Jacobian (m, P) and residuals (m,) at the
        deployed parameters (rows pose-major: measured components of pose 0,
        then pose 1, ...) [m per parameter unit, m].
    row_pose, row_component:
        Measurement index (0-based) and pose component (0..5) of every row.
    pose_ids:
        A label per measurement, for messages.
    measured_poses, components, weights, rot_weight:
        What was measured, the six row weights and the length per radian.
    parameter_names:
        Column names (for unbounded directions).
    bounds:
        (6, 2) absolute workspace box [m, rad].
    feasible:
        Poses (N, 6) -> mask: commandable (stroke, singularity margin).
    directions:
        Commanded poses (N, 6) -> (N, 6, P) first-order pose error of the
        deployed robot per unit parameter deviation [m or rad per unit].
    row_hessians:
        () -> (m, P, P) second derivatives of the weighted measured rows, or None.
    direction_hessians:
        Poses (N, 6) -> (N, 6, P, P) second derivatives of the pose error, or None.
    """

    A: Array
    b: Array
    row_pose: NDArray[np.int64]
    row_component: NDArray[np.int64]
    pose_ids: tuple[str, ...]
    measured_poses: Array
    components: tuple[bool, ...]
    weights: Array
    rot_weight: float
    parameter_names: list[str]
    bounds: Array
    feasible: Callable[[Array], NDArray[np.bool_]]
    directions: Callable[[Array], Array]
    row_hessians: Callable[[], Array] | None = None
    direction_hessians: Callable[[Array], Array] | None = None


@dataclass
class SearchOptions:
    """How hard the workspace search works.

    ``samples``: random feasible poses for the guaranteed certificate (half of
    them with coordinates pushed to the box faces); ``stat_samples``: the same
    for the statistical certificate (closed form, so many more); ``refine``:
    local ascents started from the best poses of each group; ``map_resolution``:
    grid points per axis of each map (0: no maps); ``seed``: random seed.
    """

    samples: int = 600
    stat_samples: int = 8000
    refine: int = 4
    refine_iterations: int = 20
    map_resolution: int = 11
    seed: int = 0
    hessian_poses: int = 48
