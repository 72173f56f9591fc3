"""LP/QP backends: optimality, agreement, scaling, failures."""

import json

import numpy as np
import pytest
from scipy.optimize import linprog

from pincal.exceptions import SolverError, UsageError
from pincal.identify.solvers import solve


def problem(rng, m=180, P=42, noise=1e-4, scale_spread=True):
    A = rng.normal(size=(m, P))
    if scale_spread:
        A *= 10.0 ** rng.uniform(-3, 1, P)  # columns of very different sizes, as with m and rad
    x_true = rng.normal(size=P) * 1e-3
    b = A @ x_true + rng.normal(0, noise, m)
    return A, b


def linf_dual_value(A, b):
    """max b.l s.t. A^T l = 0, |l|_1 <= 1 (strong duality: equals the L∞ optimum)."""
    m = len(b)
    # l = p - q, p, q >= 0
    res = linprog(np.concatenate([-b, b]), A_eq=np.hstack([A.T, -A.T]), b_eq=np.zeros(A.shape[1]),
                  A_ub=np.ones((1, 2 * m)), b_ub=[1.0], bounds=(0, None), method="highs")
    assert res.status == 0
    return -res.fun


def l1_dual_value(A, b):
    res = linprog(-b, A_eq=A.T, b_eq=np.zeros(A.shape[1]), bounds=(-1, 1), method="highs-ipm")
    return -res.fun


@pytest.mark.parametrize("solver", ["proxsuite", "highs"])
def test_linf_is_optimal_by_strong_duality(rng, solver):
    A, b = problem(rng)
    sol = solve(A, b, method="linf", solver=solver)
    assert sol.optimal and sol.solver == solver
    dual = linf_dual_value(A, b)
    assert sol.objective == pytest.approx(dual, rel=1e-8)
    # The objective is recomputed from x, not trusted from the solver.
    assert sol.objective == pytest.approx(np.max(np.abs(b - A @ sol.x)), rel=0, abs=0)


@pytest.mark.parametrize("solver", ["proxsuite", "highs"])
def test_l1_is_optimal_by_strong_duality(rng, solver):
    A, b = problem(rng, m=120, P=20)
    sol = solve(A, b, method="l1", solver=solver)
    assert sol.objective == pytest.approx(l1_dual_value(A, b), rel=1e-8)


def test_ls_matches_normal_equations(rng):
    A, b = problem(rng, scale_spread=False)
    sol = solve(A, b, method="ls")
    assert sol.solver == "lapack"
    np.testing.assert_allclose(A.T @ (b - A @ sol.x), 0.0, rtol=0, atol=1e-12)


def test_proxsuite_and_highs_agree_to_1e_8_relative(rng):
    for _ in range(5):
        A, b = problem(rng, m=int(rng.integers(60, 400)), P=int(rng.integers(6, 60)))
        p = solve(A, b, method="linf", solver="proxsuite")
        h = solve(A, b, method="linf", solver="highs")
        assert p.objective == pytest.approx(h.objective, rel=1e-8)


def test_minimax_and_least_squares_orderings(rng):
    A, b = problem(rng)
    linf = solve(A, b, method="linf")
    ls = solve(A, b, method="ls")
    r_inf, r_ls = b - A @ linf.x, b - A @ ls.x
    assert np.max(np.abs(r_inf)) <= np.max(np.abs(r_ls)) * (1 + 1e-9)
    assert np.sqrt(np.mean(r_ls**2)) <= np.sqrt(np.mean(r_inf**2)) * (1 + 1e-12)
    assert np.max(np.abs(r_inf)) < np.max(np.abs(r_ls))  # strictly, on noisy data


def test_scaling_makes_the_result_unit_invariant(rng):
    A, b = problem(rng, m=100, P=10)
    base = solve(A, b, method="linf")
    # Express parameter 0 in mm instead of m and the residuals in um: same fit.
    D = np.ones(10)
    D[0] = 1e-3
    sol = solve(A * D * 1e6, b * 1e6, method="linf")
    np.testing.assert_allclose(sol.x * D, base.x, rtol=1e-6, atol=1e-12)
    assert sol.objective == pytest.approx(base.objective * 1e6, rel=1e-8)


def test_penalty_shrinks_the_solution(rng):
    A, b = problem(rng, m=100, P=10)
    free = solve(A, b, method="ls")
    reg = solve(A, b, method="ls", penalty=np.full(10, 1e3) * np.linalg.norm(A, axis=0) ** 2)
    assert np.linalg.norm(reg.x) < 0.5 * np.linalg.norm(free.x)
    col2 = np.linalg.norm(A, axis=0) ** 2
    weak = solve(A, b, method="linf", penalty=1.0 * col2)
    strong = solve(A, b, method="linf", penalty=100.0 * col2)
    assert weak.solver == "proxsuite" and strong.solver == "proxsuite"
    assert np.linalg.norm(strong.x) < 0.5 * np.linalg.norm(weak.x)
    # The minimax objective pays for the shrinkage.
    assert strong.objective > weak.objective


def test_failures_are_errors_with_status(rng, monkeypatch):
    A, b = problem(rng, m=50, P=5)
    with pytest.raises(SolverError, match="NaN"):
        solve(A, np.full(50, np.nan))
    with pytest.raises(UsageError, match="valid methods"):
        solve(A, b, method="l3")
    with pytest.raises(UsageError, match="valid solvers"):
        solve(A, b, solver="cplex")

    import pincal.identify.solvers as S

    def broken(*args, **kw):  # noqa: ARG001
        return np.zeros(5), "PROXQP_PRIMAL_INFEASIBLE", False, 0.0, 1, {}

    monkeypatch.setitem(S._BACKENDS, "proxsuite", broken)
    with pytest.warns(UserWarning, match="solved with highs instead"):
        sol = solve(A, b, method="linf", solver="proxsuite")
    assert sol.solver == "highs" and sol.fallback_from == "proxsuite"
    monkeypatch.setitem(S._BACKENDS, "highs", broken)
    with pytest.raises(SolverError, match="PROXQP_PRIMAL_INFEASIBLE") as info:
        solve(A, b, method="linf", solver="proxsuite")
    assert "proxsuite" in info.value.status and "highs" in info.value.status


def test_single_threaded_blas_limits_scipys_blas_too():
    """SciPy ships its own OpenBLAS; the limit must reach it even when nothing had imported
    scipy.linalg before the first limited block (checked in a fresh process)."""
    import subprocess
    import sys

    pytest.importorskip("threadpoolctl")
    code = (
        "import sys, threadpoolctl\n"
        "from pincal._threads import single_threaded_blas\n"
        "assert 'scipy.linalg' not in sys.modules\n"
        "with single_threaded_blas():\n"
        "    import scipy.linalg\n"
        "    blas = [i for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas']\n"
        "    print(json.dumps([i['num_threads'] for i in blas]))\n"
    )
    out = subprocess.run([sys.executable, "-c", "import json\n" + code], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    threads = json.loads(out.stdout)
    assert len(threads) >= 2 and set(threads) == {1}, out.stdout  # numpy's and SciPy's BLAS
