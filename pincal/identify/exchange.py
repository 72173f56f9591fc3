"""The discrete Chebyshev (L∞) fit by row exchange: a dense dual simplex on a working set.

``min_x max_i |b_i - A_i x|`` is the LP ``min y`` subject to ``s (b_i - A_i x) <= y``
for every row ``i`` and sign ``s = ±1``. Its dual has only ``P + 1`` equality
rows (``sum_k mu_k s_k A_k = 0``, ``sum_k mu_k = 1``, ``mu >= 0``), so a basis
is a *reference* of ``P + 1`` signed rows, and the simplex method on the dual
is the classical exchange algorithm (Stiefel; Barrodale and Phillips): at the
vertex levelled on the reference, the most violated row enters and the ratio
test on ``mu`` says which reference row leaves. The levelled value ``y``
never decreases and is, at every step, a lower bound of the optimum (a dual
feasible point); the largest residual over all rows is an upper bound.

Dense calibration data (thousands of poses, tens of thousands of rows) is
handled by constraint generation: the exchange runs on a working set of rows
(the largest residuals at ``x = 0`` and of the least-squares fit, the extreme
rows of every column), and whenever the working set is solved every row is
checked; the most violated rows join and the exchange continues from the
current reference (adding rows keeps it dual feasible, so nothing restarts).
It stops when no row of the whole problem exceeds the levelled value by more
than ``rtol``: the two bounds then agree and the point is the full LP's optimum.

Numerics: the inverse of the ``(P+1) x (P+1)`` reference matrix is updated by
rank-one (eta) updates and refactored every :data:`REFACTOR_EVERY` steps (and
after any small pivot; pivots below ``1e-9`` of the column are not taken);
degenerate steps switch to Bland's rule (no cycling); a run of steps that no
longer raises the levelled value (rounding noise near the optimum) ends the
exchange on the working set. A rank-deficient ``A`` is first reduced to a
basis of its row space (the optimum value is unchanged; ``x`` is then the
solution in that subspace). Anything unexpected raises :class:`ExchangeError`
so that the caller can fall back to a general LP solver.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

__all__ = ["ExchangeError", "ExchangeResult", "chebyshev_exchange", "REFACTOR_EVERY"]

Array = NDArray[np.float64]
#: Steps between refactorisations of the reference matrix.
REFACTOR_EVERY = 64
_RANK_RTOL = 1e-10
#: Pivots below this fraction of the largest entry of the entering column are not taken.
_PIVOT_RTOL = 1e-9


class ExchangeError(RuntimeError):
    """The exchange could not finish (numerical trouble); use a general LP solver."""


@dataclass
class ExchangeResult:
    """Result of :func:`chebyshev_exchange`.

    ``lower`` is the levelled value (dual objective) of the final reference,
    ``upper`` the largest absolute residual of ``x`` over all rows; the optimum
    lies between them.
    """

    x: Array
    lower: float
    upper: float
    iterations: int
    rounds: int
    working_set: int
    rank: int
    reference: NDArray[np.int64]
    signs: Array
    info: dict[str, float] = field(default_factory=dict)
    #: Whether the bounds agree (to 1e-9 relative, or at the rounding floor): optimal.
    certified: bool = False

    @property
    def gap(self) -> float:
        """``(upper - lower) / upper`` (0 for a zero optimum)."""
        return (self.upper - self.lower) / self.upper if self.upper > 0 else 0.0


def _least_squares(A: Array, b: Array) -> Array:
    """Least squares by the normal equations plus one refinement step (a starting point:
    ~cond(A) eps relative accuracy, at two passes over A)."""
    P = A.shape[1]
    G = A.T @ A
    G[np.diag_indices_from(G)] += 1e-12 * max(float(np.trace(G)) / max(P, 1), 1e-300)
    try:
        c = sla.cho_factor(G, check_finite=False)
        x = sla.cho_solve(c, A.T @ b, check_finite=False)
        return x + sla.cho_solve(c, A.T @ (b - A @ x), check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        return np.linalg.lstsq(A, b, rcond=None)[0]


def _initial_rows(A: Array, b: Array, k: int) -> NDArray[np.int64]:
    """Rows likely to be active at the optimum: the ``k`` largest residuals ``|b|`` (``b`` is
    already the least-squares residual) and a spread sample (for the rank)."""
    m = A.shape[0]
    k = min(m, k)
    picks = [np.linspace(0, m - 1, k).astype(np.int64)]
    picks.append(np.argpartition(np.abs(b), m - k)[m - k:] if k < m else np.arange(m))
    return np.unique(np.concatenate(picks))


def _independent_rows(A: Array, rows: NDArray[np.int64],
                      weights: Array | None = None) -> tuple[NDArray[np.int64], int]:
    """Up to ``P`` linearly independent rows among ``rows`` (pivoted QR) and their number.

    ``weights`` (between 0.1 and 1.1) make the pivoting prefer heavier rows."""
    if rows.size == 0:
        return rows, 0
    M = A[rows] if weights is None else A[rows] * weights[:, None]
    _, R, piv = sla.qr(M.T, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int(np.count_nonzero(d > _RANK_RTOL * d[0])) if d.size and d[0] > 0 else 0
    return rows[piv[:rank]], rank


def _reference_matrix(A: Array, ref: NDArray[np.int64], sgn: Array) -> Array:
    """The (P+1) x (P+1) matrix of the reference's dual system: columns ``s_k A_k`` over a
    row of ones (``sum mu_k s_k A_k = 0``, ``sum mu_k = 1``)."""
    P = A.shape[1]
    B = np.empty((P + 1, P + 1))
    B[:P] = (sgn[:, None] * A[ref]).T
    B[P] = 1.0
    return B


def _distinct(A: Array, b: Array, rows: NDArray[np.int64], seen: dict[bytes, int]) -> NDArray[np.int64]:
    """``rows`` without exact duplicates (of each other or of rows in ``seen``, updated).

    Two identical rows in a reference make it singular; one of them represents both.
    """
    keep = []
    if rows.size == 0:
        return np.zeros(0, dtype=np.int64)
    raw = np.ascontiguousarray(np.column_stack([A[rows], b[rows]])).tobytes()  # one copy
    w = len(raw) // rows.size
    for k, i in enumerate(rows.tolist()):
        key = raw[k * w:(k + 1) * w]
        if key not in seen:
            seen[key] = i
            keep.append(i)
    return np.array(keep, dtype=np.int64)


def chebyshev_exchange(
    A: Array,
    b: Array,
    *,
    rtol: float = 1e-12,
    batch: int | None = None,
    max_iter: int | None = None,
    warm_start: tuple[NDArray[np.int64], Array] | None = None,
) -> ExchangeResult:
    """``argmin_x max_i |b_i - A_i x|`` by the exchange algorithm (see module docstring).

    The exchange runs on the residual of the least-squares fit, ``b - A x_ls``, so that
    its numbers are of the size of the optimum rather than of ``b`` (when ``b`` is mostly
    explained by ``A``, the optimum is a small fraction of ``max |b|`` and would otherwise
    drown in rounding); ``x = x_ls + delta``.

    Parameters
    ----------
    A, b:
        The problem, best column-scaled (unit columns) as
        :func:`pincal.identify.solvers.solve` passes it.
    rtol:
        A row counts as violated when it exceeds the levelled value by more than
        ``rtol`` times that value (plus ``rtol / 100`` of the largest residual).
    batch:
        Violated rows added to the working set per full check (default ``2 (P + 1)``,
        growing with the working set).
    max_iter:
        Exchange steps at most (default ``max(5000, 200 (P + 1))``).
    warm_start:
        ``(reference, signs)`` of an earlier result on a nearby problem with the same rows
        (the previous step of an iterated fit): the exchange starts from that reference if
        it is still dual feasible (else from the usual start). The optimum does not depend
        on it; the number of steps does (a handful instead of hundreds).
    """
    t_start = time.perf_counter()
    A = np.ascontiguousarray(A, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    m, P = A.shape
    beta = float(np.max(np.abs(b))) if m else 0.0
    if m == 0 or beta == 0.0 or P == 0:
        return ExchangeResult(np.zeros(P), beta, beta, 0, 0, 0, 0, np.zeros(0, np.int64),
                              np.zeros(0), certified=True)
    x_ls = _least_squares(A, b)
    r = b - A @ x_ls
    beta1 = float(np.max(np.abs(r)))
    if not np.isfinite(beta1):
        raise ExchangeError("the least-squares start is not finite")
    if beta1 <= 64 * np.finfo(float).eps * beta:
        # Consistent to rounding: the least-squares point is optimal.
        return ExchangeResult(x_ls, 0.0, beta1, 0, 0, 0, P, np.zeros(0, np.int64), np.zeros(0),
                              certified=True)
    res = _exchange_core(A, r / beta1, rtol, batch, max_iter, warm_start)
    res.x = x_ls + beta1 * res.x
    res.lower *= beta1
    res.upper = float(np.max(np.abs(b - A @ res.x)))
    floor = 64 * np.finfo(float).eps * (beta1 + beta)
    res.certified = bool(res.upper - res.lower <= 1e-9 * res.upper + floor
                         and res.info["dual_residual"] <= 1e-9)
    res.info["time"] = time.perf_counter() - t_start
    res.info["shift"] = beta1 / beta
    return res


def _exchange_core(
    A: Array,
    b: Array,
    rtol: float,
    batch: int | None,
    max_iter: int | None,
    warm_start: tuple[NDArray[np.int64], Array] | None = None,
) -> ExchangeResult:
    """The exchange on a problem with ``max |b| = 1`` whose least-squares fit is ``x = 0``."""
    t_start = time.perf_counter()
    m, P = A.shape
    atol = 1e-2 * rtol
    seen: dict[bytes, int] = {}
    warm_rows = np.zeros(0, np.int64)
    if warm_start is not None:
        wr = np.asarray(warm_start[0], dtype=np.int64)
        if wr.size == P + 1 and np.all((wr >= 0) & (wr < m)) and np.unique(wr).size == wr.size:
            warm_rows = wr
    # Warm-start rows first, so that they represent their duplicates in the working set.
    W = _distinct(A, b, np.concatenate([warm_rows, _initial_rows(A, b, 6 * (P + 1))]), seen)
    Binv: Array | None = None
    warm = False
    if warm_rows.size == P + 1 and np.all(np.isin(warm_rows, W)):
        # The earlier reference, if it is still a dual feasible basis (multipliers >= 0);
        # an invertible reference matrix also proves that A has full column rank.
        ref = warm_rows.copy()
        sgn = np.where(np.asarray(warm_start[1], dtype=float) >= 0, 1.0, -1.0)  # type: ignore[index]
        Bw = _reference_matrix(A, ref, sgn)
        try:
            Bi = np.linalg.inv(Bw)
            mw = Bi[:, P]
            # Dual feasible (multipliers >= 0), a non-negative levelled value (else the signs
            # are the wrong way round), and well conditioned: it replaces the rank check.
            cond1 = np.linalg.norm(Bw, 1) * np.linalg.norm(Bi, 1)
            if (np.all(np.isfinite(Bi)) and mw.min() >= -1e-12 * np.abs(mw).max()
                    and mw @ (sgn * b[ref]) >= 0 and cond1 < 1.0 / _RANK_RTOL):
                Binv, warm = Bi, True
        except np.linalg.LinAlgError:
            pass
    V: Array | None = None
    rank = P
    if not warm:
        # The reference starts from independent rows with large residuals (those of the
        # optimal reference usually are): ~20% fewer exchange steps than plain pivoting.
        S, rank = _independent_rows(A, W, np.abs(b[W]) + 0.1)
    if rank < P:
        # The sample may miss directions: take the rank from all rows, and reduce the
        # columns to a basis of the row space if A itself is rank-deficient.
        S, rank = _independent_rows(A, np.arange(m))
        if rank < P:
            if rank == 0:
                return ExchangeResult(np.zeros(P), 1.0, 1.0, 0, 0, 0, 0,
                                      np.zeros(0, np.int64), np.zeros(0))
            _, _, Vt = np.linalg.svd(A[S], full_matrices=False)
            V = Vt[:rank].T  # (P, rank), orthonormal
            A = np.ascontiguousarray(A @ V)
        W = np.concatenate([W, _distinct(A, b, S, seen)])
        S, rank = _independent_rows(A, W, np.abs(b[W]) + 0.1)
    Pr = A.shape[1]
    n = Pr + 1
    if W.size <= Pr:
        # No more distinct rows than unknowns: an exact fit.
        z = np.linalg.lstsq(A[W], b[W], rcond=None)[0]
        x = z if V is None else V @ z
        up = float(np.max(np.abs(b - A @ z)))
        return ExchangeResult(x, 0.0, up, 0, 0, int(W.size), rank, np.zeros(0, np.int64),
                              np.zeros(0))
    if max_iter is None:
        max_iter = max(5000, 200 * n)
    in_W = np.zeros(m, dtype=bool)
    in_W[W] = True
    wpos = np.full(m, -1, dtype=np.int64)  # position of a row in W
    wpos[W] = np.arange(W.size)

    if Binv is None:
        # Initial reference: the independent rows S plus the row the fit through S misses
        # most; the signs make the reference dual feasible (mu = |lambda| / |lambda|_1 >= 0).
        AS = A[S]
        x0 = np.linalg.solve(AS, b[S])
        r0 = np.abs(b[W] - A[W] @ x0)
        r0[np.isin(W, S)] = -1.0
        j = int(W[np.argmax(r0)])
        lam = np.empty(n)
        lam[:Pr] = -np.linalg.solve(AS.T, A[j])
        lam[Pr] = 1.0
        ref = np.concatenate([S, [j]]).astype(np.int64)
        if lam @ b[ref] < 0:
            lam = -lam
        sgn = np.where(lam >= 0, 1.0, -1.0)
        Binv = np.linalg.inv(_reference_matrix(A, ref, sgn))
    mu = np.maximum(Binv[:, Pr], 0.0)
    fresh = True  # Binv from a factorisation, not from updates
    AW, bW = A[W], b[W]
    cB = sgn * b[ref]  # right-hand side of the levelled system B^T z = c
    refpos = wpos[ref]  # positions of the reference rows in W
    Nj = np.empty(n)
    Nj[Pr] = 1.0
    iters = rounds = stalls = refactors = 0
    degenerate = 0
    bland = False
    y_best, it_best = -np.inf, 0
    t_check = 0.0
    batch0 = batch or 2 * n
    while True:
        iters += 1
        if iters > max_iter:
            raise ExchangeError(f"no convergence in {max_iter} exchange steps")
        z = cB @ Binv  # = Binv^T c
        x, y = z[:Pr], float(z[Pr])
        tol = rtol * abs(y) + atol
        if y > y_best * (1.0 + 1e-13) + 1e-300:
            y_best, it_best = y, iters
        stalled = iters - it_best > 3 * n and fresh
        rW = bW - AW @ x
        v = np.abs(rW)
        v -= y
        v[refpos] = -np.inf  # reference rows are levelled, never entering (either sign)
        if bland and not stalled:
            cand = np.nonzero(v > tol)[0]
            jj = int(cand[np.argmin(W[cand])]) if cand.size else -1
        else:
            jj = int(np.argmax(v))
            if stalled or not v[jj] > tol:
                jj = -1
        if jj < 0 and not fresh:
            # Solved by the updated inverse: confirm with a fresh factorisation first (the
            # eta updates drift on ill-conditioned references).
            try:
                Binv = np.linalg.inv(_reference_matrix(A, ref, sgn))
            except np.linalg.LinAlgError:
                raise ExchangeError("the reference matrix became singular") from None
            mu = np.maximum(Binv[:, Pr], 0.0)
            refactors += 1
            fresh = True
            iters -= 1
            continue
        if jj < 0:
            # The working set is solved: check every row.
            t0 = time.perf_counter()
            stalls += stalled
            r = b - A @ x
            vall = np.abs(r)
            vall -= y
            vall[in_W] = -np.inf
            viol = np.nonzero(vall > tol)[0]
            t_check += time.perf_counter() - t0
            if viol.size == 0:
                break
            k = min(viol.size, max(batch0, W.size // 4))
            add = viol[np.argpartition(vall[viol], viol.size - k)[viol.size - k:]]
            add = _distinct(A, b, add, seen)
            if add.size == 0:  # only duplicates of working rows: rounding, not violation
                break
            rounds += 1
            wpos[add] = W.size + np.arange(add.size)
            W = np.concatenate([W, add])
            in_W[add] = True
            AW = np.concatenate([AW, A[add]])
            bW = np.concatenate([bW, b[add]])
            it_best = iters  # a new working set: give the exchange room again
            continue
        row = int(W[jj])
        sj = 1.0 if rW[jj] >= 0 else -1.0
        Nj[:Pr] = AW[jj] if sj > 0 else -AW[jj]
        d = Binv @ Nj
        dmax = float(np.abs(d).max())
        ok = d > _PIVOT_RTOL * dmax  # a tiny pivot would make the reference near-singular
        if not ok.any():
            if not d.max() > 1e-14 * dmax:
                raise ExchangeError("no reference row can leave (the violated row is dependent "
                                    "on the reference); the problem is numerically degenerate")
            ok = d >= np.max(d)  # only poor pivots: take the best, refactor right after
            refactor_now = True
        else:
            refactor_now = False
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = np.where(ok, np.maximum(mu, 0.0) / d, np.inf)  # ratio test, mu >= 0
        k = int(np.argmin(ratios))
        tmin = float(ratios[k])
        ties = ratios <= tmin * (1.0 + 1e-12) + 1e-300  # tmin >= 0
        if bland:  # the smallest row index among the tied leaving rows
            k = int(np.argmin(np.where(ties, ref, np.iinfo(np.int64).max)))
        else:  # the largest pivot among them
            k = int(np.argmax(np.where(ties, d, -np.inf)))
        t = float(ratios[k])
        if t <= 1e-15:
            degenerate += 1
            bland = bland or degenerate > 50
        else:
            degenerate = 0
            bland = False
        mu -= t * d
        mu[k] = t
        np.maximum(mu, 0.0, out=mu)
        rowk = Binv[k] / d[k]
        Binv -= d[:, None] * rowk
        Binv[k] = rowk
        fresh = False
        ref[k] = row
        sgn[k] = sj
        cB[k] = sj * bW[jj]
        refpos[k] = jj
        if refactor_now or iters % REFACTOR_EVERY == 0 or abs(d[k]) < 1e-6 * dmax:
            try:
                Binv = np.linalg.inv(_reference_matrix(A, ref, sgn))
            except np.linalg.LinAlgError:
                raise ExchangeError("the reference matrix became singular") from None
            if not np.all(np.isfinite(Binv)):
                raise ExchangeError("the reference matrix became singular")
            mu = np.maximum(Binv[:, Pr], 0.0)
            refactors += 1
            fresh = True

    # Certificate: the levelled value of the final reference (dual objective), with the
    # dual residual |sum mu s A| (zero in exact arithmetic) as a check; from a fresh
    # factorisation, so that the point is the exact vertex of the reference.
    try:
        B = _reference_matrix(A, ref, sgn)
        lu = sla.lu_factor(B, check_finite=False)
        z = sla.lu_solve(lu, sgn * b[ref], trans=1, check_finite=False)
        z += sla.lu_solve(lu, sgn * b[ref] - B.T @ z, trans=1, check_finite=False)
        mu = np.maximum(sla.lu_solve(lu, np.eye(n)[Pr], check_finite=False), 0.0)
    except (np.linalg.LinAlgError, ValueError):
        raise ExchangeError("the final reference matrix is singular") from None
    x = z[:Pr]
    r = b - A @ x
    musum = float(np.sum(mu))
    if not musum > 0:
        raise ExchangeError("the final reference has no positive multipliers")
    mu_n = mu / musum
    lower = float(mu_n @ (sgn * b[ref]))
    dual_res = float(np.max(np.abs((sgn * mu_n) @ A[ref]))) if Pr else 0.0
    upper = float(np.max(np.abs(r)))
    xf = x if V is None else V @ x
    info: dict[str, float] = {"stalls": stalls, "refactorizations": refactors, "warm_start": warm,
                              "dual_residual": dual_res, "check_time": t_check,
                              "time": time.perf_counter() - t_start}
    return ExchangeResult(xf, lower, upper, iters, rounds, int(W.size), rank, ref.copy(),
                          sgn.copy(), info)
