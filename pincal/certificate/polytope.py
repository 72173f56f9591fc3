"""The polytope of parameters consistent with bounded measurement errors, and its
support function: a primal simplex batched across directions, warm-started from cached
vertices (the LP engine of the guaranteed certificate); what it leaves undetermined."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.results import COMPONENT_LABELS, GROUPS
from pincal.exceptions import InputError, NumericalError

Array = NDArray[np.float64]

DEFAULT_RCOND = 1e-9

# --------------------------------------------------------------------------- LP engine
@dataclass
class SupportResult:
    """``max_{z∈P} c^T z`` for a batch of directions.

    ``upper`` is always a valid upper bound (dual certificate); ``lower`` the
    value at a vertex of ``P`` (a valid lower bound); ``exact`` says the two
    agree (the LP was solved to optimality). ``vertex`` (K, P) is that vertex
    in parameter units; ``pivots`` the simplex pivots used. ``basis`` (K, r) and
    ``side`` (K, r) are the final basis of each direction (its rows and the bound,
    ±1, each is at): any direction ``c`` has the upper bound ``λᵀ b̂_B + |λ|₁`` with
    ``M_Bᵀ λ = c_w`` (the basis' parallelotope contains the polytope), which is how
    :mod:`~pincal.certificate.branch_bound` bounds the support over a whole cell of
    directions from the basis found at its centre (``None`` when rank is 0).
    """

    upper: Array
    lower: Array
    exact: NDArray[np.bool_]
    vertex: Array
    pivots: NDArray[np.int64]
    basis: NDArray[np.int64] | None = None
    side: Array | None = None


@dataclass
class Consistency:
    """Whether the instrument bound is consistent with the measurements.

    ``scale`` is the smallest factor ``y*`` such that ``y* ε`` is consistent
    (the optimum of the L∞ fit with rows scaled by their bounds);
    ``consistent`` is ``scale <= 1``. ``conflicts`` lists the rows active at
    that optimum (the measurements that cannot all be explained within
    ``ε``), each with its residual at the L∞ fit and its bound.
    """

    scale: float
    consistent: bool
    conflicts: list[dict[str, Any]] = field(default_factory=list)


class Polytope:
    """The parameter set ``{z : |b_i − A_i z| ≤ ε_i}`` and its support function.

    Internally rows are divided by ``ε_i`` and columns by their norms, and the
    problem is rotated into the principal axes ``w = Vᵀ z̃`` of the scaled
    matrix, restricted to its numerical range (rank ``r``). Directions with a
    component in the unidentifiable subspace give an unbounded support
    (:meth:`leakage`). The support function is computed by a primal simplex
    method on the two-sided rows, warm started from the cached vertex that is
    best for the new direction, in batches; every answer carries the dual
    bound of its final basis.
    """

    def __init__(self, A: Array, b: Array, eps: Array, *, rcond: float = DEFAULT_RCOND,
                 start: Array | None = None, rng: np.random.Generator | None = None) -> None:
        A = np.asarray(A, dtype=float)
        b = np.asarray(b, dtype=float)
        eps = np.broadcast_to(np.asarray(eps, dtype=float), b.shape).copy()
        if A.ndim != 2 or b.shape != (A.shape[0],):
            raise ValueError(f"A {A.shape} and b {b.shape} do not match")
        if np.any(~(eps > 0)) or not np.all(np.isfinite(eps)):
            raise InputError("instrument bounds must be positive and finite for every row")
        self.m, self.P = A.shape
        self.eps = eps
        col = np.linalg.norm(A / eps[:, None], axis=0)
        self.col = np.where(col > 0, col, 1.0)
        As = A / eps[:, None] / self.col
        self.bh = b / eps
        U, s, Vt = np.linalg.svd(As, full_matrices=True) if self.m else (None, np.zeros(0), np.eye(self.P))
        smax = float(s[0]) if s.size else 0.0
        self.rank = int(np.sum(s > rcond * smax)) if smax > 0 else 0
        self.singular_values = s[: self.rank]
        self.V = Vt[: self.rank].T  # (P, r): scaled parameter space -> principal axes
        self.N = Vt[self.rank:].T  # (P, P - r): unidentifiable directions (scaled)
        self.M = As @ self.V  # (m, r) = U_r S_r
        self._rng = rng or np.random.default_rng(0)
        self.consistency = self._consistency()
        self._cache_B: list[NDArray[np.int64]] = []
        self._cache_side: list[Array] = []
        self._cache_w: list[Array] = []
        self._cache_Binv: list[Array] = []
        self._V_cache: Array | None = None
        self.lp_count = 0
        self.pivot_count = 0
        if self.consistency.consistent and self.rank > 0:
            self._seed_vertex(start)

    # -- geometry of the parameter space
    def to_w(self, C: Array) -> Array:
        """Directions (K, P) in parameter units -> principal-axis directions (K, r)."""
        return (np.atleast_2d(C) / self.col) @ self.V

    def to_params(self, W: Array) -> Array:
        """Principal-axis points (K, r) -> parameter deviations (K, P) [SI]."""
        return (np.atleast_2d(W) @ self.V.T) / self.col

    def leakage(self, C: Array) -> Array:
        """Relative size of each direction's unidentifiable component (0 when bounded)."""
        return leakage(C, self.col, self.N)

    # -- consistency
    def _consistency(self) -> Consistency:
        from pincal.identify.solvers import solve

        if self.rank == 0:
            scale = float(np.max(np.abs(self.bh))) if self.m else 0.0
            w = np.zeros(0)
        else:
            sol = solve(self.M, self.bh, method="linf")
            w = sol.x
            scale = float(np.max(np.abs(self.bh - self.M @ w)))
        self._w_center = w
        conflicts: list[dict[str, Any]] = []
        if scale > 1.0:
            r = self.bh - (self.M @ w if self.rank else 0.0)
            active = np.nonzero(np.abs(r) >= scale * (1 - 1e-6))[0]
            # The L-infinity optimum's dual: multipliers on the active rows with M^T lam = 0;
            # their sizes say how much each conflicting row holds the optimum up.
            weight = np.full(active.size, 1.0 / max(active.size, 1))
            if self.rank and active.size > self.rank:
                _, _, Vt = np.linalg.svd(self.M[active].T * np.sign(r[active]))
                lam = np.abs(Vt[-1])
                if lam.sum() > 0:
                    weight = lam / lam.sum()
            order = np.argsort(-weight)
            conflicts = [{"row": int(active[k]), "residual_over_bound": float(abs(r[active[k]])),
                          "weight": float(weight[k])} for k in order]
        return Consistency(scale, scale <= 1.0, conflicts)

    # -- simplex
    def _seed_vertex(self, start: Array | None) -> None:
        """A first vertex: from the L∞ centre, activate rows one by one (crash basis)."""
        r = self.rank
        M, lo, hi = self.M, self.bh - 1.0, self.bh + 1.0
        w = self._w_center.copy()
        c0 = self._rng.normal(size=r) if start is None else np.asarray(start, dtype=float)
        active: list[int] = []
        sides: list[float] = []
        for _ in range(r):
            if active:
                Q, _ = np.linalg.qr(M[active].T)
                d = c0 - Q @ (Q.T @ c0)
                if np.linalg.norm(d) < 1e-9 * np.linalg.norm(c0):
                    d = self._rng.normal(size=r)
                    d = d - Q @ (Q.T @ d)
            else:
                d = c0.copy()
            Md = M @ d
            Mw = M @ w
            Md[active] = 0.0
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                t = np.where(Md > 1e-13, (hi - Mw) / Md, np.where(Md < -1e-13, (lo - Mw) / Md, np.inf))
            t = np.maximum(t, 0.0)
            k = int(np.argmin(t))
            if not np.isfinite(t[k]):
                raise NumericalError("the certificate polytope has no vertex (unbounded); "
                                     "this should have been caught by the rank analysis")
            w = w + t[k] * d
            active.append(k)
            sides.append(1.0 if Md[k] > 0 else -1.0)
        B = np.array(active, dtype=np.int64)
        side = np.array(sides)
        self._add_cache(B, side)

    def _vertex(self, B: NDArray[np.int64], side: Array) -> Array:
        beta = self.bh[B] + side
        return np.linalg.solve(self.M[B], beta)

    def _add_cache(self, B: NDArray[np.int64], side: Array) -> None:
        self._add_cache_many(np.array(B)[None], np.array(side)[None],
                             self._vertex(np.array(B), np.array(side))[None])

    def _add_cache_many(self, B: NDArray[np.int64], side: Array, w: Array,
                        limit: int = 2000, Binv: Array | None = None) -> None:
        if Binv is None:
            Binv = np.linalg.inv(self.M[B])
        for k in range(B.shape[0]):
            self._cache_B.append(B[k].copy())
            self._cache_side.append(side[k].copy())
            self._cache_w.append(w[k].copy())
            self._cache_Binv.append(Binv[k])
        extra = len(self._cache_B) - limit
        if extra > 0:
            # Keep the seed vertex (index 0), drop the oldest others.
            for lst in (self._cache_B, self._cache_side, self._cache_w, self._cache_Binv):
                del lst[1 : 1 + extra]
        self._V_cache = None

    def _cache_matrix(self) -> Array:
        if self._V_cache is None:
            self._V_cache = np.array(self._cache_w)
        return self._V_cache

    def cached_lower(self, Cw: Array) -> tuple[Array, NDArray[np.int64]]:
        """Lower bounds ``max_v c^T v`` over cached vertices and the best vertex per direction."""
        V = self._cache_matrix()
        vals = Cw @ V.T
        k = np.argmax(vals, axis=1)
        return vals[np.arange(len(k)), k], k

    def support(self, C: Array, *, stop_below: Array | float | None = None,
                max_pivots: int | None = None, batch: int = 512,
                warm: tuple[NDArray[np.int64], Array] | None = None,
                rtol: float = 0.0) -> SupportResult:
        """``max_{z∈P} c^T z`` for each row of ``C`` (K, P) [parameter units].

        ``stop_below``: per direction, stop as soon as the dual bound is at or
        below this value (the direction cannot matter); such answers have
        ``exact`` False but a valid ``upper``. ``warm``: a starting basis and its
        sides (K, r) per direction (e.g. the final basis of a nearby direction); the
        default starts from the cached vertex that is best for each direction.
        ``rtol``: also stop once the dual bound is within this fraction of the value at
        the current vertex (a bracket good enough for a bound that needs no more).
        """
        C = np.atleast_2d(np.asarray(C, dtype=float))
        K = C.shape[0]
        if not self.consistency.consistent:
            raise NumericalError("the certificate polytope is empty (inconsistent instrument bound)")
        if self.rank == 0:
            z = np.zeros((K, self.P))
            lk = self.leakage(C)
            up = np.where(lk > 0, np.inf, 0.0)
            return SupportResult(up, np.zeros(K), lk == 0, z, np.zeros(K, dtype=np.int64))
        Cw = self.to_w(C)
        thr = np.full(K, -np.inf) if stop_below is None else \
            np.broadcast_to(np.asarray(stop_below, dtype=float), (K,)).copy()
        up = np.empty(K)
        lo = np.empty(K)
        ex = np.empty(K, dtype=bool)
        W = np.empty((K, self.rank))
        pv = np.empty(K, dtype=np.int64)
        Bs = np.empty((K, self.rank), dtype=np.int64)
        sd = np.empty((K, self.rank))
        for s in range(0, K, batch):
            sl = slice(s, min(K, s + batch))
            start = None if warm is None else (warm[0][sl], warm[1][sl])
            u_, l_, e_, w_, p_, b_, d_ = self._simplex(Cw[sl], thr[sl], max_pivots, start, rtol)
            up[sl], lo[sl], ex[sl], W[sl], pv[sl], Bs[sl], sd[sl] = u_, l_, e_, w_, p_, b_, d_
        lk = self.leakage(C)
        unb = lk > 1e-9
        up[unb] = np.inf
        ex[unb] = False
        return SupportResult(up, lo, ex, self.to_params(W), pv, Bs, sd)

    def _simplex(self, Cw: Array, thr: Array, max_pivots: int | None,
                 start: tuple[NDArray[np.int64], Array] | None = None,
                 rtol: float = 0.0) -> tuple[Array, ...]:
        """Batched primal simplex on ``l <= M w <= u`` (``u - l = 2``), maximising ``Cw w``.

        Each direction starts at the cached vertex with the best value for it.
        Pricing uses steepest-edge weights (squared lengths of the edge
        directions, updated with each pivot); after ``10 r + 50`` pivots a
        direction switches to Bland's rule, which cannot cycle. Multipliers,
        vertex, row activities and weights are updated in O(r) / O(m) per
        pivot besides the one product ``M dz`` and the rank-one update of the
        basis inverse (refactorised every 50 pivots). The state is compacted
        as directions finish.
        """
        M, bh = self.M, self.bh
        m, r = M.shape
        K = Cw.shape[0]
        cap = max_pivots if max_pivots is not None else 40 * r + 200
        bland_after = 10 * r + 50
        if start is None:
            _, kbest = self.cached_lower(Cw)
            B_out = np.array([self._cache_B[k] for k in kbest])  # (K, r)
            side_out = np.array([self._cache_side[k] for k in kbest])  # (K, r)
            Binv = np.array([self._cache_Binv[k] for k in kbest])
        else:
            B_out = np.array(start[0], dtype=np.int64)
            side_out = np.array(start[1], dtype=float)
            # Neighbouring directions often share their basis: invert each one once.
            keys = np.ascontiguousarray(B_out).view(np.dtype((np.void, B_out.itemsize * r)))
            _, first, inv_idx = np.unique(keys.ravel(), return_index=True, return_inverse=True)
            Binv = np.linalg.inv(M[B_out[first]])[inv_idx.ravel()]
        optimal = np.zeros(K, dtype=bool)
        piv = np.zeros(K, dtype=np.int64)
        u_row, l_row = bh + 1.0, bh - 1.0
        rowmax = float(np.max(np.abs(M))) if M.size else 1.0
        idx = np.arange(K)
        B, side, c, th = B_out.copy(), side_out.copy(), Cw.copy(), thr.copy()
        cn = np.abs(c).sum(axis=1)
        n_piv = np.zeros(K, dtype=np.int64)
        since = np.zeros(K, dtype=np.int64)
        Binv_out = np.empty((K, r, r))

        def fresh(Bm: Array, sd: Array, Bi: Array, cc: Array) -> tuple[Array, Array, Array, Array]:
            lam_ = np.matmul(cc[:, None, :], Bi)[:, 0, :]
            w_ = np.matmul(Bi, (bh[Bm] + sd)[:, :, None])[..., 0]
            return lam_, w_, w_ @ M.T, np.einsum("kpq,kpq->kq", Bi, Bi)

        lam, w, Mw, gam = fresh(B, side, Binv, c)
        for _ in range(cap + 1):
            n = idx.size
            if n == 0:
                break
            ar = np.arange(n)
            viol = -side * lam
            tol = 1e-11 * cn
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                score = np.where(viol > tol[:, None], viol * viol / gam, -1.0)
            p = np.argmax(score, axis=1)
            bland = n_piv >= bland_after
            if np.any(bland):
                rows = np.where(viol > tol[:, None], B, m + 1)
                p = np.where(bland, np.argmin(rows, axis=1), p)
            opt = viol[ar, p] <= tol[ar]
            U = np.einsum("kq,kq->k", lam, bh[B]) + np.abs(lam).sum(axis=1)
            fin = opt | (U <= th) | (n_piv >= cap)
            if rtol > 0:
                cur = np.einsum("kq,kq->k", c, w)
                fin |= U - cur <= rtol * np.abs(U)
            if np.any(fin):
                f = idx[fin]
                B_out[f], side_out[f] = B[fin], side[fin]
                Binv_out[f] = Binv[fin]
                optimal[f] = opt[fin]
                piv[f] = n_piv[fin]
                keep = ~fin
                if not np.any(keep):
                    break
                idx, B, side, c, th, Binv, cn = (idx[keep], B[keep], side[keep], c[keep],
                                                 th[keep], Binv[keep], cn[keep])
                lam, w, Mw, gam = lam[keep], w[keep], Mw[keep], gam[keep]
                n_piv, since, p, bland = n_piv[keep], since[keep], p[keep], bland[keep]
                n = idx.size
                ar = np.arange(n)
            sp = side[ar, p]
            colp = Binv[ar, :, p]  # (n, r)
            dz = -sp[:, None] * colp
            Mdz = dz @ M.T  # (n, m); basic rows other than p are ~0
            # Distance of each row to the bound it moves towards (rows stay in [l, u]).
            num = (Mdz > 0) * 2.0
            num -= Mw
            num += l_row  # (u - Mw) where Mdz > 0, (l - Mw) elsewhere
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                t = num / Mdz
            np.maximum(t, 0.0, out=t)
            absd = np.abs(Mdz)
            t[ar[:, None], B] = np.inf
            q = np.argmin(t, axis=1)
            tq = t[ar, q]
            pivot_el = absd[ar, q]
            bad = ~(pivot_el > 1e-9 * rowmax * np.abs(dz).sum(axis=1)) | ~np.isfinite(tq) | bland
            if np.any(bad):
                # Rare: a (numerically) zero pivot element, 0/0, or Bland's rule.
                for k in np.nonzero(bad)[0]:
                    tk = t[k].copy()
                    tk[~(absd[k] > 1e-11 * rowmax * np.abs(dz[k]).sum())] = np.inf
                    tk[np.isnan(tk)] = np.inf
                    if bland[k]:
                        tmin = tk.min()
                        qk = int(np.argmax(tk <= tmin * (1 + 1e-12) + 1e-15))
                    else:
                        qk = int(np.argmin(tk))
                    q[k], tq[k] = qk, tk[qk]
            flip = tq >= 2.0
            step = np.where(flip, 2.0, tq)
            w += step[:, None] * dz
            Mw += step[:, None] * Mdz
            bp = B[ar, p]
            Mw[ar, bp] = (bh[bp] + sp) - sp * step  # the leaving row's activity
            if np.any(flip):
                side[flip, p[flip]] = -sp[flip]
            sw = ~flip
            if np.any(sw):
                aq = M[q]
                rr = np.matmul(aq[:, None, :], Binv)[:, 0, :]
                denom = rr[ar, p].copy()
                rr[ar, p] -= 1.0
                coef = rr / np.where(sw, denom, 1.0)[:, None]
                coef[flip] = 0.0
                g = np.matmul(colp[:, None, :], Binv)[:, 0, :]  # colp . col_j
                lam -= coef * lam[ar, p][:, None]
                gam += -2.0 * coef * g + coef**2 * gam[ar, p][:, None]
                Binv -= colp[:, :, None] * coef[:, None, :]
                a, pp, qq = ar[sw], p[sw], q[sw]
                B[a, pp] = qq
                side[a, pp] = np.where(Mdz[a, qq] > 0, 1.0, -1.0)
                gam[a, pp] = np.einsum("kp,kp->k", Binv[a, :, pp], Binv[a, :, pp])
                # Rounding in the weight updates must not make a weight (a squared length)
                # vanish; refactorisation resets them every 50 pivots.
                np.maximum(gam, 1e-14 * gam.max(axis=1, keepdims=True), out=gam)
                since[a] += 1
                ref = a[since[a] >= 50]
                if ref.size:
                    Binv[ref] = np.linalg.inv(M[B[ref]])
                    lam[ref], w[ref], Mw[ref], gam[ref] = fresh(B[ref], side[ref], Binv[ref], c[ref])
                    since[ref] = 0
            n_piv += 1
        # Final answers from each final basis' inverse (refactorised at least every 50
        # pivots); the multipliers' residual is accounted for, so the bound stays sound.
        B, side = B_out, side_out
        MB = M[B]
        lam = np.matmul(Cw[:, None, :], Binv_out)[:, 0, :]
        resid = Cw - np.einsum("kpq,kp->kq", MB, lam)
        upper = np.einsum("kq,kq->k", lam, bh[B]) + np.abs(lam).sum(axis=1)
        # Rounding in lam: add the residual's worst case over a crude box of P.
        upper = upper + np.abs(resid) @ self._crude_box()
        wv = np.matmul(Binv_out, (bh[B] + side)[:, :, None])[..., 0]
        Mv = wv @ M.T
        viol = np.max(np.maximum(Mv - u_row, l_row - Mv), axis=1)
        lower = np.where(viol <= 1e-7, np.einsum("kq,kq->k", Cw, wv), -np.inf)
        exact = optimal & (upper - lower <= 1e-9 * np.abs(upper) + 1e-12)
        good = np.nonzero(optimal & (viol <= 1e-9))[0]
        if good.size:
            pick = good[:: max(1, good.size // 128)]
            # the final bases' inverses, to warm-start from; their accuracy only affects
            # the warm start (every LP's bound corrects for its multipliers' residual)
            self._add_cache_many(B[pick], side[pick], wv[pick], Binv=Binv_out[pick])
        self.lp_count += K
        self.pivot_count += int(piv.sum())
        return upper, lower, exact, wv, piv, B, side

    def _crude_box(self) -> Array:
        """A sound, loose bound of ``|w_j|`` over ``P`` (from one basis' parallelotope)."""
        if getattr(self, "_crude", None) is None:
            B = self._cache_B[0]
            Binv = np.linalg.inv(self.M[B])
            self._crude = np.abs(Binv @ self.bh[B]) + np.abs(Binv).sum(axis=1)
        return self._crude

    def box(self) -> tuple[Array, Array]:
        """``(W, upper_exact)``: ``W_j = max_{z∈P} |w_j|`` over the principal axes (2r LPs)."""
        r = self.rank
        E = np.vstack([np.eye(r), -np.eye(r)])
        C = (E @ self.V.T) * self.col  # directions in parameter units giving w_j
        res = self.support(C)
        Wb = np.maximum(res.upper[:r], res.upper[r:])
        return Wb, res.exact

def leakage(C: Array, col: Array, N: Array) -> Array:
    """Relative size of each direction's component along the unidentifiable directions
    ``N`` (orthonormal columns, in column-scaled coordinates; 0 when none)."""
    Cs = np.atleast_2d(C) / col
    if N.shape[1] == 0:
        return np.zeros(Cs.shape[0])
    nrm = np.linalg.norm(Cs, axis=1)
    return np.linalg.norm(Cs @ N, axis=1) / np.where(nrm > 0, nrm, 1.0)

def leaking_groups(leakage: Callable[[Array], Array], C: Array) -> list[str]:
    """Groups whose directions (N, 6, P) touch the unidentifiable subspace."""
    lk = leakage(C.reshape(-1, C.shape[-1])).reshape(C.shape[0], 6)
    return [g for g, idx in GROUPS.items() if np.any(lk[:, list(idx)] > 1e-9)]


def unbounded_message(rank: int, P: int, leaking: Sequence[str], names: Sequence[str]) -> str:
    what = " and ".join(leaking)
    msg = (f"the measurements identify only {rank} of {P} parameter directions, and the "
           f"unidentified ones change the {what} of the platform: no finite {what} bound holds")
    if any("." in n for n in names):
        msg += (". With unknown measurement frames, moving the base joints together with the "
                "instrument frame is invisible to every measurement: the base frame itself is "
                "undetermined (calibrate without --unknown-frames, or measure base references)")
    else:
        msg += ". Measure more, or more varied, poses"
    return msg


def unbounded_report(poly: Polytope, names: Sequence[str], C: Array, Q: Array,
                      limit: int = 5) -> list[dict[str, Any]]:
    """Named unidentifiable combinations that move the pose, with a pose where they do."""
    out: list[dict[str, Any]] = []
    if poly.N.shape[1] == 0:
        return out
    flat = C.reshape(-1, poly.P)
    lk = poly.leakage(flat)
    bad = np.nonzero(lk > 1e-9)[0]
    if bad.size == 0:
        return out
    for j in range(min(limit, poly.N.shape[1])):
        v = poly.N[:, j] / poly.col
        v = v / np.max(np.abs(v))
        effect = np.abs(flat @ v)
        k = int(np.argmax(effect))
        if effect[k] <= 1e-12:
            continue
        order = np.argsort(-np.abs(v))[:6]
        out.append({
            "combination": {names[i]: float(v[i]) for i in order if abs(v[i]) > 1e-3},
            "pose_si": [float(x) for x in Q[k // 6]],
            "component": COMPONENT_LABELS[k % 6],
        })
    return out
