"""The L∞ tie-break: the least-squares point among the minimax solutions, checked against
a general-purpose solver (SciPy's SLSQP) and against the QP over every row."""

import numpy as np
import pytest

from pincal.identify.minimax import DEFAULT_SLACK, _band_qp, least_squares_among_minimax
from pincal.identify.solvers import scale_problem, solve


def slsqp_least_squares_in_band(A, b, x0, y_cap):
    """The same QP by a general solver (SciPy's SLSQP), started from the minimax point."""
    from scipy.optimize import minimize

    cons = [{"type": "ineq", "fun": lambda x: y_cap - (b - A @ x), "jac": lambda x: A},
            {"type": "ineq", "fun": lambda x: y_cap + (b - A @ x), "jac": lambda x: -A}]
    res = minimize(lambda x: 0.5 * np.sum((A @ x - b) ** 2), x0, jac=lambda x: A.T @ (A @ x - b),
                   constraints=cons, method="SLSQP", options={"ftol": 1e-16, "maxiter": 500})
    return res.x


@pytest.mark.parametrize("seed", range(6))
def test_tiebreak_is_the_least_squares_point_of_the_optimal_face(seed):
    rng = np.random.default_rng(seed)
    m, P = int(rng.integers(80, 400)), int(rng.integers(5, 42))
    A = rng.normal(size=(m, P)) * 10.0 ** rng.uniform(-2, 1, P)
    b = A @ rng.normal(size=P) * 1e-3 + rng.normal(0, 1e-5, m)
    if seed % 2:  # repeated rows, as from poses measured twice
        k = m // 4
        A = np.vstack([A, A[:k]])
        b = np.concatenate([b, b[:k] + rng.normal(0, 1e-6, k)])
    mm = solve(A, b, method="linf", strategy="exchange")
    x = least_squares_among_minimax(A, b, mm.x)
    y_star = mm.objective
    y_cap = y_star * (1 + DEFAULT_SLACK)
    r = b - A @ x
    assert np.abs(r).max() <= y_cap * (1 + 1e-9)  # still minimax, to the slack
    assert np.sum(r**2) < np.sum((b - A @ mm.x) ** 2)  # strictly better than the vertex
    # Not worse than a general-purpose solver's (feasible) answer to the same problem.
    x_sq = slsqp_least_squares_in_band(A, b, mm.x, y_cap)
    assert np.abs(b - A @ x_sq).max() <= y_cap * (1 + 1e-9)
    assert np.sum(r**2) <= np.sum((b - A @ x_sq) ** 2) * (1 + 1e-9)
    # The same point as the QP over every row (no constraint generation).
    b_c = b - A @ mm.x
    A_s, b_s, col, beta = scale_problem(A, b_c)
    z = _band_qp(A_s.T @ A_s, -A_s.T @ b_s, A_s, b_s - y_cap / beta, b_s + y_cap / beta)
    assert z is not None
    x_full = mm.x + z * beta / col
    np.testing.assert_allclose(np.sum((b - A @ x) ** 2), np.sum((b - A @ x_full) ** 2), rtol=1e-9)


def test_tiebreak_of_a_consistent_system_is_the_minimax_point(rng):
    A = rng.normal(size=(50, 4))
    b = A @ rng.normal(size=4)
    x0 = np.linalg.lstsq(A, b, rcond=None)[0]
    np.testing.assert_allclose(least_squares_among_minimax(A, b, x0), x0, rtol=0, atol=1e-12)
