"""A unique L∞ estimate: the least-squares point among the minimax solutions.

The minimax problem ``min_x max_i |b - A x|_i`` often has a whole face of
optimal (or optimal to within rounding) solutions: with Gaussian-like noise
the largest residual is pinned by a few rows while other directions of ``x``
leave it unchanged. LP solvers return an arbitrary point of that face, and
the point jumps discontinuously when ``b`` changes slightly -- which makes an
iterated (re-linearised) L∞ calibration wander along the face instead of
converging. pincal therefore defines its L∞ estimate lexicographically:
among all ``x`` whose largest residual is within ``slack`` of the optimum
``y*``, the one with the smallest sum of squared residuals::

    min_x ½ |A x - b|²   subject to   b - y_cap <= A x <= b + y_cap,
    y_cap = y* (1 + slack)

a strictly convex QP (solved by proxsuite) whose solution is unique and
continuous in ``b``. The minimax value is preserved up to ``slack``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["least_squares_among_minimax", "DEFAULT_SLACK"]

Array = NDArray[np.float64]
DEFAULT_SLACK = 1e-6


def least_squares_among_minimax(A: Array, b: Array, x_minimax: Array, *,
                                slack: float = DEFAULT_SLACK) -> Array:
    """The least-squares solution within ``(1 + slack)`` of the minimax optimum at ``x_minimax``.

    Falls back to ``x_minimax`` if the QP is not solved or is not feasible.
    """
    from pincal.identify.solvers import scale_problem

    m, P = A.shape
    if m == 0 or P == 0:
        return x_minimax
    y_star = float(np.max(np.abs(b - A @ x_minimax)))
    if y_star == 0.0:
        return x_minimax
    # Centre on the minimax point so that the band, not the raw residual, sets the scale.
    b_c = b - A @ x_minimax
    A_s, b_s, col, beta = scale_problem(A, b_c)
    y_cap = y_star * (1.0 + slack) / beta
    H = A_s.T @ A_s
    g = -A_s.T @ b_s
    # Repeated rows (a pose measured twice) make the band degenerate for the QP solver:
    # merge identical rows of A into one double-sided constraint, the intersection of
    # their bands. The least-squares objective keeps every row.
    key = np.round(A_s, 12)
    uniq, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    lo = np.full(len(uniq), -np.inf)
    hi = np.full(len(uniq), np.inf)
    np.maximum.at(lo, inverse, b_s - y_cap)
    np.minimum.at(hi, inverse, b_s + y_cap)
    C = np.empty((len(uniq), P))
    C[inverse] = A_s
    # Constraint generation: most rows are far inside the band at the solution. Start with
    # the rows near the band's edge at the minimax point (|b_s| is its residual there) and
    # those the unconstrained least-squares point violates; add violated rows until none is
    # left. With all its constraints satisfied, the sub-QP's solution solves the full QP
    # (same objective, larger feasible set). ~4x fewer rows on 32-pose calibrations.
    mid = 0.5 * (lo + hi)  # centre of each merged band (b_s for an unrepeated row)
    half = 0.5 * (hi - lo)
    z_ls = np.linalg.lstsq(A_s, b_s, rcond=None)[0]
    work = (np.abs(C @ z_ls - mid) > half) | (np.abs(mid) >= 0.5 * y_cap)
    for _ in range(20):
        rows = np.nonzero(work)[0]
        z = _band_qp(H, g, C[rows], lo[rows], hi[rows])
        if z is None:
            return x_minimax
        viol = (np.abs(C @ z - mid) > half * (1 + 1e-9) + 1e-12) & ~work
        if not viol.any():
            break
        work |= viol
    else:
        return x_minimax
    x = x_minimax + z * beta / col
    y_new = float(np.max(np.abs(b - A @ x)))
    # Accept only if the minimax value is kept (the QP's tolerance can overshoot slightly).
    if y_new <= y_star * (1.0 + 10 * slack) + 1e-15:
        return x
    return x_minimax


def _band_qp(H: Array, g: Array, C: Array, lo: Array, hi: Array) -> Array | None:
    """``argmin ½ zᵀHz + gᵀz`` subject to ``lo <= C z <= hi`` by proxsuite (None if unsolved)."""
    import proxsuite

    P, m = H.shape[0], C.shape[0]
    qp = proxsuite.proxqp.dense.QP(P, 0, m)
    qp.settings.eps_abs = 1e-10
    qp.settings.eps_rel = 0.0
    qp.settings.eps_primal_inf = 1e-12
    # A thinner band (slack 1e-7) made proxsuite stall for seconds on some problems;
    # 1e-6 solves in ~40 iterations. Cap the work either way: a failure keeps the LP point.
    qp.settings.max_iter = 1000  # a repeated pose pinned at both band edges took ~600
    qp.settings.max_iter_in = 100
    qp.settings.verbose = False
    # A cold start: warm-starting on the band's boundary (where the minimax point lies)
    # was seen to stall proxsuite's inner iterations for minutes.
    qp.init(H, g, None, None, C, lo, hi)
    qp.solve()
    if qp.results.info.status != proxsuite.proxqp.PROXQP_SOLVED:
        return None
    return np.array(qp.results.x)
