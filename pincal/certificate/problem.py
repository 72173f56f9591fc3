"""What is certified: the linearised measurement rows at the deployed parameters with
callbacks for the workspace, how hard to search, and both certificates of a problem."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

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
        (d, 2) absolute workspace box [m, rad] (d = 6 for a pose workspace).
    feasible:
        Commanded points (N, d) -> mask: commandable (stroke, singularity margin).
    directions:
        Commanded points (N, d) (poses, or a URDF robot's joint readings) -> (N, 6, P)
        first-order pose error of the deployed robot per unit parameter deviation
        [m or rad per unit].
    row_hessians:
        () -> (m, P, P) second derivatives of the weighted measured rows, or None.
    direction_hessians:
        Poses (N, 6) -> (N, 6, P, P) second derivatives of the pose error, or None.
    cell_curvature:
        (centres, half-widths) (N, d) -> :class:`~pincal.certificate.branch_bound.CellCurvature`,
        an enclosure of the second derivatives of ``directions`` over boxes of the
        workspace coordinates (what the branch and bound needs), or None (no proof
        of the workspace maximum, only the search).
    curvature_basis:
        (Pb, P) matrix ``B`` of the basis ``ζ = B z`` the curvature is given in
        (None: the parameters themselves).
    cell_remainder:
        ``(centres, half-widths, linear_bounds (N, 6), bounds)`` -> (N, 6): a rigorous
        bound of the linearisation remainder over each box (half-width 0: at a
        point), given bounds of the linear error there; ``bounds`` bounds linear
        functionals over the consistent parameters (:class:`ParameterBounds`).
    row_remainder:
        ``(bounds, instrument_rotation (n,))`` -> (m,): a rigorous bound of each weighted
        measured row's linearisation remainder over the consistent parameters (the
        instrument's rotation error per measurement at most ``instrument_rotation``
        [rad]), or None (the Hessian estimate is used).
    coordinates:
        Names of the workspace coordinates (the box's axes): the pose's six, or (a URDF
        robot) its actuated joints, any number of them.
    coordinate_units:
        SI unit of each coordinate (``m`` or ``rad``; None: those of a pose).
    identifiable:
        ``(rank, n_parameters, gauge)``: the identifiable count as calibrate states it
        (rank of the column-scaled Jacobian over all the model's parameters) and the
        number of gauge equations that remove the directions it misses, or None.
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
    cell_curvature: Callable[[Array, Array], Any] | None = None
    curvature_basis: Array | None = None
    cell_remainder: Callable[[Array, Array, Array, Any], Array] | None = None
    row_remainder: Callable[[Any, Array], Array] | None = None
    coordinates: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
    coordinate_units: tuple[str, ...] | None = None
    identifiable: tuple[int, int, int] | None = None


@dataclass
class SearchOptions:
    """How hard the workspace search works.

    ``samples``: random feasible poses for the guaranteed certificate (half of
    them with coordinates pushed to the box faces); ``stat_samples``: the same
    for the statistical certificate (closed form, so many more); ``refine``:
    local ascents started from the best poses of each group; ``map_resolution``:
    grid points per axis of each map (0: no maps); ``seed``: random seed.
    ``prove``: prove the workspace maximum of the guaranteed certificate by branch and
    bound (when the problem allows it), until the proven bound is within
    ``1 + tolerance`` of the attained one or ``prove_time`` [s] / ``prove_cells`` are spent
    (the proven bound is valid either way, the gap is reported).
    """

    samples: int = 600
    stat_samples: int = 8000
    refine: int = 4
    refine_iterations: int = 20
    map_resolution: int = 11
    seed: int = 0
    hessian_poses: int = 48
    prove: bool = True
    tolerance: float = 0.2
    prove_time: float = 100.0
    prove_cells: int = 40000
