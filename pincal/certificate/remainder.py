"""Bounds of the linearisation's second-order remainder: over the polytope's principal
box, over the statistical confidence ball, at the measured rows and over the workspace."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.results import GROUPS

if TYPE_CHECKING:
    from pincal.certificate.polytope import Polytope
    from pincal.certificate.problem import CertificationProblem

Array = NDArray[np.float64]

def box_remainder(H: Array, V: Array, col: Array, W: Array) -> Array:
    """``½ Wᵀ |Vᵀ H̃ V| W`` for Hessians ``H`` (..., P, P) in parameter units.

    ``H̃ = H / (col colᵀ)`` is the Hessian in column-scaled parameters, ``V``
    the principal axes (P, r), ``W`` (r,) bounds of the principal coordinates.
    The Hessians are symmetrised first.
    """
    Hs = 0.5 * (H + np.swapaxes(H, -1, -2))
    Vc = V / col[:, None]
    Hw = np.matmul(np.matmul(Vc.T, Hs), Vc)
    return 0.5 * np.einsum("...b,b->...", np.abs(Hw) @ W, W)

def row_bch_allowance(problem: CertificationProblem, per_pose_rot_bound: Array) -> Array:
    """Second-order effect of composing the instrument's rotation error with the model's.

    ``log(exp(η) exp(f)) = η + f + ½ η×f + …``: per orientation row at most
    ``½ |η| (|r| + |η|)`` (with ``|f| ≤ |r| + |η|``), weighted like the row.
    """
    n = problem.measured_poses.shape[0]
    comp = np.nonzero(np.asarray(problem.components, dtype=bool) & (problem.weights > 0))[0]
    out = np.zeros((n, 6))
    if not np.any(comp >= 3):
        return out[:, comp].reshape(-1)
    r = np.zeros((n, 6))
    r[:, comp] = (problem.b.reshape(n, len(comp)) / problem.weights[comp])
    eta = np.linalg.norm(per_pose_rot_bound, axis=1)
    allow = 0.5 * eta * (np.linalg.norm(r[:, 3:], axis=1) + eta)
    out[:, 3:] = allow[:, None] * problem.weights[3:]
    return out[:, comp].reshape(-1)

def workspace_remainder(problem: CertificationProblem, V: Array, col: Array, W: Array,
                         S0: Array, samples: Array, worst: Sequence[Array], n_extra: int,
                         rng: np.random.Generator, *, ball: float | None = None,
                         S: Array | None = None) -> dict[str, float]:
    """Largest second-order remainder per group over corners, worst poses and some samples,
    doubled to cover the poses in between (box bound, or ball bound if ``ball`` given)."""
    if problem.direction_hessians is None:
        return {g: 0.0 for g in GROUPS}
    extra = samples[rng.choice(len(samples), size=min(n_extra, len(samples)), replace=False)]
    corners = 2 ** problem.bounds.shape[0]  # structured_poses puts the box's corners first
    Q = np.vstack([S0[:max(64, corners)], np.array(worst), extra])
    H = problem.direction_hessians(Q)  # (N, 6, P, P)
    if ball is None:
        rem = box_remainder(H, V, col, W)  # (N, 6)
    else:
        rem = ball_remainder(H, V, col, S, ball)
    return {g: 2.0 * float(np.max(rem[:, list(idx)])) for g, idx in GROUPS.items()}


def ball_remainder(H: Array, V: Array, col: Array, S: Array, radius: float) -> Array:
    """``½ |S⁻¹ Vᵀ H̃ V S⁻¹|₂ radius²``: the remainder over ``|S w| ≤ radius``."""
    Hs = 0.5 * (H + np.swapaxes(H, -1, -2))
    Vc = V / S / col[:, None]
    Hy = np.matmul(np.matmul(Vc.T, Hs), Vc)
    return 0.5 * np.max(np.abs(np.linalg.eigvalsh(Hy)), axis=-1) * radius**2


class ParameterBounds:
    """Upper bounds of linear functionals over the consistent parameters: for directions
    ``C`` (K, P), ``max_{z∈P} |cᵀz|`` by the polytope's principal box (``Σ_j |c_wj| W_j``,
    ``W`` from ``2r`` LPs, cheap and sound) or by LPs (tighter). The same bound holds on
    the segment from 0 to any ``z`` in ``P`` (the convex hull of ``P`` and 0), which is
    what the remainder's continuation argument needs. Directions that touch the
    unidentifiable subspace get ``inf``."""

    def __init__(self, poly: Polytope) -> None:
        self.poly = poly
        self._W: Array | None = None

    @property
    def W(self) -> Array:
        if self._W is None:
            self._W = self.poly.box()[0] if self.poly.rank else np.zeros(0)
        return self._W

    def norm(self, C: Array) -> Array:
        C = np.atleast_2d(np.asarray(C, dtype=float))
        shape = C.shape[:-1]
        flat = C.reshape(-1, C.shape[-1])
        if self.poly.rank == 0:
            out = np.where(np.any(flat != 0, axis=1), np.inf, 0.0)
        else:
            out = np.abs(self.poly.to_w(flat)) @ self.W
            out[self.poly.leakage(flat) > 1e-9] = np.inf
        return out.reshape(shape)

    def lp(self, C: Array, rtol: float = 0.02) -> Array:
        C = np.atleast_2d(np.asarray(C, dtype=float))
        shape = C.shape[:-1]
        flat = C.reshape(-1, C.shape[-1])
        r = self.poly.support(np.vstack([flat, -flat]), rtol=rtol)
        k = flat.shape[0]
        return np.minimum(np.maximum(r.upper[:k], r.upper[k:]), self.norm(flat)).reshape(shape)


def rotation_composition_error(a: Array, b: Array) -> Array:
    """A bound of ``|log(exp(α) exp(β)) − α − β|`` over rotation vectors with ``|α| <= a``,
    ``|β| <= b`` (``a + b < π``), from the quaternion product: with ``s(x) = sin(x/2)/(x/2)``
    the composed rotation vector is ``[s(a) cos(b/2) α + s(b) cos(a/2) β + ½ s(a) s(b) α×β]
    / s(θ)``, ``θ <= a + b`` and ``s`` decreasing on ``[0, 2π]``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)

    def s(x: Array) -> Array:
        return np.where(x > 0, np.sin(0.5 * x) / np.where(x > 0, 0.5 * x, 1.0), 1.0)

    ab = a + b
    if np.any(ab >= np.pi):
        return np.full(np.broadcast(a, b).shape, np.inf)
    inv = 1.0 / s(ab)  # >= 1/s(θ) >= 1
    ka = np.maximum(inv - 1.0, 1.0 - s(a) * np.cos(0.5 * b))
    kb = np.maximum(inv - 1.0, 1.0 - s(b) * np.cos(0.5 * a))
    return (a * ka + b * kb + 0.5 * a * b * inv) * (1 + 1e-12) + 1e-300
