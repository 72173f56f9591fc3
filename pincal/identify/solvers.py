"""Solve ``A x ≈ b`` in the L∞, L1 or least-squares sense, behind one ``solver=``.

==========  ==========================================  =====================
method      problem                                      backends
==========  ==========================================  =====================
``linf``    min_x max_i |b - A x|_i  (LP, paper 28-31)   proxsuite, highs
``l1``      min_x sum_i |b - A x|_i  (LP)                proxsuite, highs
``ls``      min_x sum_i (b - A x)_i^2                    lapack (SVD least
                                                         squares; no LP needed)
==========  ==========================================  =====================

The L∞ LP in ``[x, y]``: minimise ``y`` subject to ``A x + y >= b`` and
``A x - y <= b``. Before solving, columns of ``A`` are scaled to unit norm and
``b`` to unit maximum, so that the solvers' tolerances act on relative
residuals; the solution is scaled back. proxsuite runs with the settings that
avoid false "primal infeasible" answers on these LPs (``eps_primal_inf =
1e-12``, ``eps_abs = 1e-9``, ``eps_rel = 0``). If a backend fails, the other
one is tried (the result says so); if both fail, :class:`SolverError` carries
their statuses. A ``penalty`` adds ``sum_j penalty_j x_j^2`` (Tikhonov /
Gaussian prior), which makes the LPs QPs (proxsuite only).

Large L∞ problems are solved by the *exchange algorithm* (``strategy=
"exchange"``, the default from :data:`EXCHANGE_MIN_ROWS` rows on, see
:mod:`pincal.identify.exchange`): a minimax fit has at most ``P + 1`` active
rows, so a dense dual simplex runs on a small working set of rows (the largest
residuals of the least-squares fit and a spread sample); whenever the working
set is solved every row is checked and the most violated ones join. It stops
when its dual lower bound and the largest residual over *all* rows agree to
1e-9 relative, i.e. at the full LP's optimum (``Solution.info`` has the bounds,
rounds and working-set size; ``Solution.solver == "exchange"`` and
``Solution.strategy == "exchange"``). If it cannot certify that, constraint
generation with the LP backends takes over (a warning says so;
``fallback_from == "exchange"``). :func:`pincal.identify.calibrate.calibrate`
uses the exchange for every unpenalised L∞ step (``strategy="auto"`` there).
``strategy="full"`` always solves the whole LP.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pincal._threads import single_threaded_blas
from pincal.choices import METHODS, SOLVERS, STRATEGIES
from pincal.exceptions import SolverError, UsageError, warn
from pincal.identify.exchange import ExchangeError, _initial_rows, chebyshev_exchange

__all__ = ["METHODS", "SOLVERS", "STRATEGIES", "EXCHANGE_MIN_ROWS", "Solution", "solve",
           "scale_problem"]

Array = NDArray[np.float64]
#: ``strategy="auto"`` solves L∞ problems with at least this many rows by constraint generation.
EXCHANGE_MIN_ROWS = 1200
_DENSE_LIMIT = 4e7  # matrix entries above which proxsuite's dense backend is not used
# proxsuite 0.8 dense aborts the whole process ("terminate called without an active
# exception") above about 28,000 inequality rows (seen from 28,089 rows with 43 variables,
# independent of the data); refuse well below that so the other backend is used instead.
_PROXSUITE_MAX_CONSTRAINTS = 24000


@dataclass
class Solution:
    """A solved identification step.

    ``objective`` is in the units of ``b``: the largest absolute residual
    (``linf``), the sum of absolute residuals (``l1``) or the sum of squares
    (``ls``), recomputed from ``x``; ``reported_objective`` is the solver's own
    value (unscaled), so the two can be compared.
    """

    x: Array
    method: str
    solver: str
    status: str
    optimal: bool
    objective: float
    reported_objective: float
    iterations: int
    time: float
    fallback_from: str | None = None
    info: dict[str, float] = field(default_factory=dict)
    #: ``"full"`` (one LP over all rows) or ``"exchange"`` (constraint generation).
    strategy: str = "full"
    #: The exchange algorithm's final reference ``(rows, signs)``: pass it as ``warm_start``
    #: to the next :func:`solve` of a nearby problem with the same rows.
    reference: tuple[NDArray[np.int64], Array] | None = None

    def residual(self, A: Array, b: Array) -> Array:
        return b - A @ self.x


def scale_problem(A: Array, b: Array) -> tuple[Array, Array, Array, float]:
    """``(A_s, b_s, col_scale, b_scale)`` with ``A = A_s * col_scale``, ``b = b_s * b_scale``."""
    col = np.linalg.norm(A, axis=0)
    col = np.where(col > 0, col, 1.0)
    beta = float(np.max(np.abs(b))) if b.size else 1.0
    if not beta > 0:
        beta = 1.0
    return A / col, b / beta, col, beta


def _objective(method: str, r: Array) -> float:
    if method == "linf":
        return float(np.max(np.abs(r))) if r.size else 0.0
    if method == "l1":
        return float(np.sum(np.abs(r)))
    return float(r @ r)


def _proxsuite_settings(qp) -> None:  # noqa: ANN001
    qp.settings.eps_abs = 1e-9
    qp.settings.eps_rel = 0.0
    qp.settings.eps_primal_inf = 1e-12
    qp.settings.eps_dual_inf = 1e-12
    qp.settings.max_iter = 1500
    qp.settings.verbose = False


def _lp_matrices(method: str, A: Array, b: Array) -> tuple[Array, Array, Array, Array]:
    """``(c, C, l, u)`` of the LP in the variables ``[x, y]`` (linf) or ``[x, t]`` (l1)."""
    m, P = A.shape
    big = 1e20
    if method == "linf":
        ones = np.ones((m, 1))
        C = np.block([[A, ones], [A, -ones]])
        c = np.zeros(P + 1)
        c[-1] = 1.0
    else:
        eye = np.eye(m)
        C = np.block([[A, eye], [A, -eye]])
        c = np.concatenate([np.zeros(P), np.ones(m)])
    lo = np.concatenate([b, np.full(m, -big)])
    hi = np.concatenate([np.full(m, big), b])
    return c, C, lo, hi


def _solve_proxsuite(method: str, A: Array, b: Array, penalty: Array | None,
                     center: Array | None = None) -> tuple[Array, str, bool, float, int, dict]:
    import proxsuite

    m, P = A.shape
    if method == "l1" and penalty is None:
        if m > _PROXSUITE_MAX_CONSTRAINTS:
            raise SolverError(f"l1 dual of {m} rows is too large for proxsuite's dense backend",
                              solver="proxsuite", status="TOO_LARGE")
        # Dual of least absolute deviations: max b.l s.t. A^T l = 0, |l| <= 1; x = multipliers.
        qp = proxsuite.proxqp.dense.QP(m, P, 0, True, proxsuite.proxqp.dense.HessianType.Zero)
        _proxsuite_settings(qp)
        qp.init(None, -b, A.T, np.zeros(P), None, None, None, -np.ones(m), np.ones(m))
        qp.solve()
        st = qp.results.info.status
        info = {"pri_res": float(qp.results.info.pri_res), "dua_res": float(qp.results.info.dua_res)}
        return np.array(qp.results.y), st.name, st == proxsuite.proxqp.PROXQP_SOLVED, \
            -float(qp.results.info.objValue), int(qp.results.info.iter), info
    c, C, lo, hi = _lp_matrices(method, A, b)
    n = c.size
    if C.size > _DENSE_LIMIT or C.shape[0] > _PROXSUITE_MAX_CONSTRAINTS:
        raise SolverError(f"{method} LP of {C.shape[0]} x {n} is too large for proxsuite's dense "
                          "backend", solver="proxsuite", status="TOO_LARGE")
    if penalty is None:
        qp = proxsuite.proxqp.dense.QP(n, 0, C.shape[0], False, proxsuite.proxqp.dense.HessianType.Zero)
        H = None
    else:
        qp = proxsuite.proxqp.dense.QP(n, 0, C.shape[0])
        H = np.zeros((n, n))
        H[np.arange(P), np.arange(P)] = 2.0 * penalty
        if center is not None:
            c = c.copy()
            c[:P] -= 2.0 * penalty * center
    _proxsuite_settings(qp)
    qp.init(H, c, None, None, C, lo, hi)
    qp.solve()
    st = qp.results.info.status
    z = np.array(qp.results.x)
    info = {"pri_res": float(qp.results.info.pri_res), "dua_res": float(qp.results.info.dua_res),
            "duality_gap": float(qp.results.info.duality_gap)}
    return z[:P], st.name, st == proxsuite.proxqp.PROXQP_SOLVED, float(qp.results.info.objValue), \
        int(qp.results.info.iter), info


def _solve_highs(method: str, A: Array, b: Array, penalty: Array | None,
                 center: Array | None = None) -> tuple[Array, str, bool, float, int, dict]:
    from scipy import sparse
    from scipy.optimize import linprog

    if penalty is not None:
        raise SolverError("HiGHS (through scipy) solves LPs only; a penalty makes this a QP: "
                          "use solver='proxsuite'", solver="highs", status="UNSUPPORTED")
    if method == "ls":
        raise SolverError("least squares does not use HiGHS", solver="highs", status="UNSUPPORTED")
    m, P = A.shape
    As = sparse.csr_matrix(A)
    if method == "linf":
        ones = sparse.csr_matrix(np.ones((m, 1)))
        A_ub = sparse.vstack([sparse.hstack([-As, -ones]), sparse.hstack([As, -ones])]).tocsr()
        c = np.zeros(P + 1)
        c[-1] = 1.0
        bounds = [(None, None)] * P + [(0, None)]
    else:
        # Dual of least absolute deviations (much smaller for HiGHS than the primal):
        # min -b.l s.t. A^T l = 0, -1 <= l <= 1; the primal x is minus the equality marginals.
        res = linprog(-b, A_eq=A.T, b_eq=np.zeros(P), bounds=[(-1.0, 1.0)] * m, method="highs",
                      options={"primal_feasibility_tolerance": 1e-10,
                               "dual_feasibility_tolerance": 1e-10})
        ok = res.status == 0 and res.eqlin is not None
        x = -np.asarray(res.eqlin.marginals) if ok else np.full(P, np.nan)
        return x, str(res.message), ok, -float(res.fun) if res.fun is not None else np.nan, \
            int(getattr(res, "nit", 0) or 0), {}
    b_ub = np.concatenate([-b, b])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    ok = res.status == 0
    x = res.x[:P] if res.x is not None else np.full(P, np.nan)
    return x, str(res.message), ok, float(res.fun) if res.fun is not None else np.nan, \
        int(getattr(res, "nit", 0) or 0), {}


_BACKENDS = {"proxsuite": _solve_proxsuite, "highs": _solve_highs}


def polish(method: str, A: Array, b: Array, x: Array) -> Array:
    """Move an interior-point solution to the exact LP vertex it approximates.

    L∞: the optimum is defined by the active rows ``A_i x + s_i y = b_i``
    (``s_i`` the residual signs); L1: by rows with zero residual. Solve those
    equations exactly and keep the result only if it is feasible and no worse.
    Interior-point solvers (proxsuite) stop ~1e-9 from the vertex; polishing
    makes backends agree to rounding.
    """
    r = b - A @ x
    P = A.shape[1]
    if method == "linf":
        y = float(np.max(np.abs(r)))
        if y == 0.0:
            return x
        best_x, best_y = x, y
        for tol in (1e-6, 1e-7, 1e-8, 1e-9):
            act = np.nonzero(np.abs(r) >= y * (1 - tol))[0]
            if act.size < 2:
                continue
            M = np.column_stack([A[act], np.sign(r[act])])
            sol, *_ = np.linalg.lstsq(M, b[act], rcond=None)
            xn = sol[:P]
            yn = float(np.max(np.abs(b - A @ xn)))
            if yn <= best_y:
                best_x, best_y = xn, yn
        return best_x
    if method == "l1":
        order = np.argsort(np.abs(r))
        base = order[:P]
        try:
            xn = np.linalg.solve(A[base], b[base])
        except np.linalg.LinAlgError:
            return x
        if np.sum(np.abs(b - A @ xn)) <= np.sum(np.abs(r)):
            return xn
    return x


def _run_backends(method: str, A_s: Array, b_s: Array, pen_s: Array | None,
                  center_s: Array | None, order: list[str],
                  failures: list[str]) -> tuple[Array, str, bool, float, int, dict, int] | None:
    """Try the backends in ``order``; the first success (polished), or None (``failures`` filled)."""
    for k, name in enumerate(order):
        try:
            z, status, ok, rep, iters, info = _BACKENDS[name](method, A_s, b_s, pen_s, center_s)
        except SolverError as err:
            failures.append(f"{name}: {err.status} ({err})")
            continue
        if ok and np.all(np.isfinite(z)):
            if pen_s is None:
                z = polish(method, A_s, b_s, z)
            return z, status, ok, rep, iters, info, k
        failures.append(f"{name}: {status}")
    return None


def _linf_cutting_plane(A_s: Array, b_s: Array, order: list[str], failures: list[str],
                        max_rounds: int = 200) -> tuple | None:
    """Constraint generation with the LP backends (the fallback of the exchange algorithm).

    Solves the L∞ LP on a working set of rows by the backends in ``order``, adds the most
    violated rows and repeats until no row exceeds the working set's optimum. Returns
    ``(z, status, rep, iters, info, k)`` (``k``: index in ``order`` of the backend of the
    last round) or None if a working-set LP failed on every backend.
    """
    m, P = A_s.shape
    W = _initial_rows(A_s, b_s, 2 * (P + 1))
    in_W = np.zeros(m, dtype=bool)
    in_W[W] = True
    iters_total = 0
    t_lp = t_check = 0.0
    z = np.zeros(P)
    y_W = 0.0
    status, rep, info = "", 0.0, {}
    for rnd in range(1, max_rounds + 1):  # noqa: B007 - reported after the loop
        t0 = time.perf_counter()
        out = _run_backends("linf", A_s[W], b_s[W], None, None, order, failures)
        t1 = time.perf_counter()
        t_lp += t1 - t0
        if out is None:
            return None
        z, status, _ok, rep, iters, info, k = out
        iters_total += iters
        absr = np.abs(b_s - A_s @ z)
        y_W = float(np.max(absr[W]))
        tol = 1e-12 + 1e-11 * y_W
        viol = absr - y_W
        viol[in_W] = -np.inf  # rows of W are within y_W by construction
        n_viol = int(np.count_nonzero(viol > tol))
        t_check += time.perf_counter() - t1
        if n_viol == 0:
            break
        # The most violated rows join; batches grow with the working set so that the
        # number of rounds stays logarithmic even for an adversarial row order.
        n_add = min(n_viol, max(2 * (P + 1), W.size // 4))
        cand = np.argpartition(viol, m - n_add)[m - n_add:]
        W = np.concatenate([W, cand])
        in_W[cand] = True
    else:
        failures.append(f"constraint generation: no convergence in {max_rounds} rounds")
        return None
    y_all = float(np.max(absr))
    info = dict(info)
    info.update({"rounds": rnd, "working_set": int(W.size), "working_set_objective": y_W,
                 "max_residual": y_all, "lp_time": t_lp, "check_time": t_check})
    return z, status, rep, iters_total, info, k


def solve(
    A: Array,
    b: Array,
    *,
    method: str = "linf",
    solver: str = "auto",
    penalty: Array | None = None,
    penalty_center: Array | None = None,
    fallback: bool = True,
    strategy: str = "auto",
    warm_start: tuple[NDArray[np.int64], Array] | None = None,
) -> Solution:
    """Solve ``A x ≈ b`` (see module docstring).

    ``solver``: the LP backend, ``proxsuite`` or ``highs``; ``auto`` (default) takes
    HiGHS for L1 (its LPs have 2m + P variables: proxsuite's dense ADMM needed 77 s where
    HiGHS's simplex took 1.7 s on a 108-pose campaign) and proxsuite for L∞ (whose steps
    mostly go to the exchange algorithm anyway). The other backend is the fallback.

    ``penalty`` adds ``sum_j penalty_j (x_j - c_j)^2`` with ``c = penalty_center``
    (default 0); penalty in SI (per parameter unit squared, times the objective's unit).
    ``strategy`` (L∞ only): ``"full"`` solves one LP over all rows, ``"exchange"`` by
    constraint generation on a working set of rows (same optimum, far faster on many
    rows), ``"auto"`` picks exchange from :data:`EXCHANGE_MIN_ROWS` rows on (unpenalised).
    ``warm_start``: an earlier exchange's ``Solution.reference`` on the same rows (the
    exchange starts from it; same optimum, fewer steps).
    """
    # Small dense LAPACK/BLAS calls: threads cannot help, and on a loaded machine OpenBLAS
    # threads waiting for a busy core made lstsq, QR and SVD of ~400 x 42 matrices 20-80x
    # slower (seen on the 2-core benchmark machine).
    with single_threaded_blas():
        return _solve(A, b, method=method, solver=solver, penalty=penalty,
                      penalty_center=penalty_center, fallback=fallback, strategy=strategy,
                      warm_start=warm_start)


def _solve(A: Array, b: Array, *, method: str, solver: str, penalty: Array | None,
           penalty_center: Array | None, fallback: bool, strategy: str,
           warm_start: tuple[NDArray[np.int64], Array] | None = None) -> Solution:
    if method not in METHODS:
        raise UsageError(f"method {method!r}: valid methods are {', '.join(METHODS)}")
    if solver == "auto":
        solver = "highs" if method == "l1" else "proxsuite"
    if solver not in SOLVERS and solver != "lapack":
        raise UsageError(f"solver {solver!r}: valid solvers are auto, {', '.join(SOLVERS)}")
    if strategy not in STRATEGIES:
        raise UsageError(f"strategy {strategy!r}: valid strategies are {', '.join(STRATEGIES)}")
    if strategy == "exchange" and (method != "linf" or penalty is not None):
        raise UsageError("strategy='exchange' applies to method='linf' without a penalty")
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim != 2 or b.shape != (A.shape[0],):
        raise ValueError(f"A {A.shape} and b {b.shape} do not match")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
        raise SolverError("the identification problem contains NaN or infinite values",
                          solver=solver, status="INVALID_INPUT")
    t0 = time.perf_counter()
    A_s, b_s, col, beta = scale_problem(A, b)
    pen_s = None
    center_s = None
    if penalty is not None:
        pen = np.asarray(penalty, dtype=float)
        # x = z * beta / col  =>  pen x^2 = pen beta^2 / col^2 z^2, objective scaled by beta^2.
        pen_s = pen / col**2
        if method != "ls":
            pen_s = pen_s * beta  # the LP objective scales with beta, the quadratic with beta^2
        if penalty_center is not None:
            center_s = np.asarray(penalty_center, dtype=float) * col / beta

    def unscale(z: Array) -> Array:
        return z * beta / col

    if method == "ls":
        # Least squares needs no LP/QP backend: LAPACK's SVD least squares on the scaled
        # problem (augmented by the penalty) is more accurate than normal equations.
        M, rhs = A_s, b_s
        if pen_s is not None:
            M = np.vstack([A_s, np.diag(np.sqrt(pen_s))])
            c0 = np.zeros(A.shape[1]) if center_s is None else center_s
            rhs = np.concatenate([b_s, np.sqrt(pen_s) * c0])
        z, *_ = np.linalg.lstsq(M, rhs, rcond=None)
        x = unscale(z)
        obj = _objective("ls", b - A @ x)
        return Solution(x, "ls", "lapack", "solved", True, obj, obj, 1, time.perf_counter() - t0)

    m, P = A.shape
    exchange = strategy == "exchange" or (
        strategy == "auto" and method == "linf" and pen_s is None and m >= EXCHANGE_MIN_ROWS
    )
    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    failures: list[str] = []
    if exchange:
        try:
            ex = chebyshev_exchange(A_s, b_s, warm_start=warm_start)
            # Optimal when its bounds agree (1e-9 relative, or at the rounding floor).
            if ex.certified and np.all(np.isfinite(ex.x)):
                x = unscale(ex.x)
                obj = _objective(method, b - A @ x)
                info = {"rounds": ex.rounds, "working_set": ex.working_set, "rank": ex.rank,
                        "lower_bound": ex.lower * beta, "upper_bound": ex.upper * beta,
                        "gap": ex.gap, **ex.info}
                return Solution(x, method, "exchange", "optimal", True, obj, ex.lower * beta,
                                ex.iterations, time.perf_counter() - t0, None, info,
                                strategy="exchange", reference=(ex.reference, ex.signs))
            failures.append(f"exchange: stopped with bounds [{ex.lower:.6g}, {ex.upper:.6g}] "
                            "that do not agree")
        except ExchangeError as err:
            failures.append(f"exchange: {err}")
        cp = _linf_cutting_plane(A_s, b_s, order, failures)
        if cp is not None:
            z, status, rep, iters, info, k = cp
            x = unscale(z)
            obj = _objective(method, b - A @ x)
            for key in ("working_set_objective", "max_residual"):
                info[key] *= beta
            warn(f"the exchange algorithm failed ({failures[0]}); solved by constraint "
                          f"generation with {order[k]} instead")
            return Solution(x, method, order[k], status, True, obj, rep * beta, iters,
                            time.perf_counter() - t0, "exchange", info, strategy="exchange")
    else:
        out = _run_backends(method, A_s, b_s, pen_s, center_s, order, failures)
        if out is not None:
            z, status, _ok, rep, iters, info, k = out
            x = unscale(z)
            obj = _objective(method, b - A @ x)
            scale = beta**2 if method == "ls" else beta
            if k > 0:
                warn(f"{solver} failed ({failures[-1]}); solved with {order[k]} instead")
            return Solution(x, method, order[k], status, True, obj, rep * scale, iters,
                            time.perf_counter() - t0, order[0] if k > 0 else None, info)
    raise SolverError(
        f"the {method} identification problem ({A.shape[0]} rows, {A.shape[1]} parameters) was not "
        f"solved{' by constraint generation' if exchange else ''}: {'; '.join(failures)}. An L∞/L1 "
        "fit is always feasible, so this is a solver failure; check the data for extreme values "
        "or try the other solver.",
        solver=solver,
        status="; ".join(failures),
    )
