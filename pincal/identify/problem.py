"""The weighted linearised identification problem ``A δp ≈ b``.

Rows are the measured pose components of every measurement: position rows in
metres, orientation rows (radians) multiplied by a length per radian
(``rot_weight``) so that one maximum or one sum of squares can mix them;
optional per-axis weights multiply both. The problem can be inspected, solved
by any backend, and saved to / loaded from an ``.npz`` file
(:mod:`pincal.io.problem_file`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError

__all__ = ["LinearProblem", "build_problem", "row_weights"]

Array = NDArray[np.float64]
COMPONENT_NAMES = ("x", "y", "z", "rx", "ry", "rz")


def row_weights(rot_weight: float, axis_weights: Array | None = None) -> Array:
    """Weights of the six pose-error components: ``[1, 1, 1, L, L, L] * axis_weights``."""
    if not (np.isfinite(rot_weight) and rot_weight > 0):
        raise InputError(f"rot_weight: expected a positive length per radian [m/rad], got {rot_weight}")
    w = np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight])
    if axis_weights is not None:
        aw = np.asarray(axis_weights, dtype=float)
        if aw.shape != (6,) or np.any(aw < 0) or not np.all(np.isfinite(aw)):
            raise InputError(f"axis_weights: expected 6 non-negative numbers, got {axis_weights}")
        w = w * aw
    return w


@dataclass
class LinearProblem:
    """``A δp ≈ b`` with row and column provenance.

    Attributes
    ----------
    A:
        (m, P) weighted Jacobian [m per parameter unit].
    b:
        (m,) weighted residuals [m].
    row_pose, row_component:
        Which measurement (0-based) and which pose component (0..5) each row is.
    weights:
        The six component weights used.
    parameter_names, parameter_units:
        Column names and SI units.
    """

    A: Array
    b: Array
    row_pose: NDArray[np.int64]
    row_component: NDArray[np.int64]
    weights: Array
    parameter_names: list[str]
    parameter_units: list[str] = field(default_factory=list)

    @property
    def shape(self) -> tuple[int, int]:
        return self.A.shape  # type: ignore[return-value]

    def columns(self, idx: NDArray[np.int64] | list[int]) -> LinearProblem:
        """The problem restricted to some columns (parameters)."""
        idx = list(idx)
        return LinearProblem(self.A[:, idx], self.b, self.row_pose, self.row_component,
                             self.weights, [self.parameter_names[i] for i in idx],
                             [self.parameter_units[i] for i in idx] if self.parameter_units else [])

    def rows(self, mask: NDArray[np.bool_]) -> LinearProblem:
        return LinearProblem(self.A[mask], self.b[mask], self.row_pose[mask],
                             self.row_component[mask], self.weights, list(self.parameter_names),
                             list(self.parameter_units))

    def residual(self, x: Array) -> Array:
        """Weighted residual ``b - A x`` [m]."""
        return self.b - self.A @ x


def build_problem(
    residuals: Array,
    jacobian: Array,
    *,
    components: tuple[bool, ...] | Array = (True,) * 6,
    weights: Array,
    parameter_names: list[str],
    parameter_units: list[str] | None = None,
) -> LinearProblem:
    """Stack residuals (N, 6) and Jacobians (N, 6, P) into weighted rows."""
    r = np.asarray(residuals, dtype=float)
    J = np.asarray(jacobian, dtype=float)
    n = r.shape[0]
    mask = np.asarray(components, dtype=bool) & (np.asarray(weights) > 0)
    comp = np.nonzero(mask)[0]
    w = np.asarray(weights)[comp]
    A = (J[:, comp, :] * w[None, :, None]).reshape(n * len(comp), J.shape[2])
    b = (r[:, comp] * w[None, :]).reshape(-1)
    row_pose = np.repeat(np.arange(n), len(comp))
    row_component = np.tile(comp, n)
    return LinearProblem(A, b, row_pose, row_component, np.asarray(weights, dtype=float),
                         list(parameter_names), list(parameter_units or []))
