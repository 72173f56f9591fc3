"""Accuracy certificates: how large the calibrated robot's pose error can be anywhere.

Two certificates bound the pose error of the *calibrated* robot (the controller
uses the calibrated model; the robot has its true, unknown geometry) over the
whole workspace, for position and for orientation:

**Guaranteed** (set membership, bounded instrument error)
    Every measured coordinate has an error of at most ``ε`` (a datasheet
    value). Linearised at the calibrated parameters, the true parameter
    deviation ``z = δp_true − δp̂`` lies in the polytope

        P = {z : |b_i − A_i z| ≤ ε_i  for every residual row i}

    (``A``, ``b`` the weighted identification Jacobian and residuals at the
    calibrated parameters; ``ε_i`` each row's bound, see
    :class:`InstrumentModel`). The first-order pose error at a commanded pose
    ``q`` is ``J_q z``, so each error component is bounded by the support
    function ``max_{z∈P} |c^T z|`` with ``c`` a row of ``J_q``: one linear
    program per component and sign. Every value pincal reports is an *upper*
    bound backed by a dual certificate (a basis whose parallelotope contains
    ``P``), so rounding inside the LP solver cannot make it too small.
    If ``P`` is empty, the bound ``ε`` or the model is wrong: the smallest
    consistent bound is the L∞ fit's optimum ``y*`` (rows scaled by
    ``ε_i``), and the rows active at that optimum are the conflicting
    measurements (:class:`Consistency`).

**Statistical** (Gaussian instrument noise)
    With noise ``N(0, σ² Ω)`` on the weighted residual rows (``σ`` given, or
    estimated from the generalised-least-squares residuals with ``m − r``
    degrees of freedom), the GLS estimate ``ẑ`` of ``z`` has covariance
    ``Σ = σ² (Aᵀ Ω⁻¹ A)⁻¹`` on the identifiable subspace. Whatever estimate
    was deployed (L∞, least squares), ``z = ẑ − ξ`` with ``ξ ~ N(0, Σ)``
    and ``ẑ`` known, so with probability ``conf``, simultaneously for every
    direction ``c`` (every pose and component -- Scheffé's argument),

        |c^T z| ≤ |c^T ẑ| + k sqrt(c^T Σ c),   k = sqrt(χ²_r(conf))  (σ known)
                                               k = sqrt(r F_{r,m−r}(conf))  (σ estimated).

    The band holds at every pose at once, so the workspace search only looks
    for its largest value; the probability statement does not depend on it.

Linearisation remainder
    Both certificates use the linear model. The second-order remainder is
    bounded with Hessians of the pose error (central differences of the
    model Jacobian) in the polytope's principal axes: with ``Ã = U S Vᵀ``
    (rows scaled by ``ε_i``, columns by their norms) and ``w = Vᵀ z̃``,
    ``|ρ(z)| ≤ ½ Wᵀ |Vᵀ H̃ V| W`` where ``W_j = max_{z∈P} |w_j|`` (``2r``
    LPs). Measured rows' remainders widen ``ε_i`` (a fixed point, iterated
    until it holds; if it cannot hold the status is ``nonlinear``). The
    workspace remainder -- the largest over the corners, the worst poses and
    some samples, doubled to cover the poses in between -- is added to the
    bound, with ``½ θ²`` more for orientation (rotation vector versus
    integrated twist). Third-order terms are neglected. For the statistical
    certificate the same bound uses the confidence ellipsoid
    (``|S w| ≤ |S ŵ| + σ k``) and the spectral norm; the measured rows'
    remainders enter as a bias of the GLS estimate.

Speed
    The support function is evaluated by a primal simplex batched across
    directions, each warm-started at the cached vertex that is best for it,
    with the poses visited in nearest-neighbour chunks so that consecutive
    LPs start near their optimum; a direction stops as soon as its dual bound
    is below the incumbent (it cannot change the maximum). BLAS runs
    single-threaded (the matrices are small).

What is and is not guaranteed about the workspace search
    The bound at any pose that pincal evaluates is proven (given the
    assumptions). The *maximum over the workspace* is found by search:
    every corner of the workspace box (where pose-error bounds of a
    hexapod peak), face centres, random samples (half of them pushed to the
    box faces) and projected-gradient ascent from the best poses. Samples
    whose sound but cheap least-squares-dual bound is already below the
    incumbent are skipped without an LP, so the reported maximum is the exact
    maximum over all samples; the worst pose is checked to be a local maximum
    to first order (no feasible coordinate step increases the bound); between
    samples nothing is proven. A Lipschitz
    covering of the 6-D box at this accuracy would need ~10⁶ cells of 12 LPs
    (the bound varies by about its own size across the workspace), which is
    not done; the report states the search's size and how much the local
    refinement added.

This module is mechanism independent: :class:`CertificationProblem` holds
the linearised measurement rows and callbacks for the workspace (pose-error
Jacobians at commanded poses, Hessians, feasibility); the hexapod glue is
:mod:`pincal.mechanisms.hexapod.certify`.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError, NumericalError, UsageError

__all__ = [
    "Polytope",
    "SupportResult",
    "Consistency",
    "InstrumentModel",
    "CertificationProblem",
    "SearchOptions",
    "GroupBound",
    "GuaranteedCertificate",
    "StatisticalCertificate",
    "Certificate",
    "certify",
    "certify_guaranteed",
    "certify_statistical",
    "structured_poses",
    "sample_poses",
    "path_order",
    "scheffe_factor",
    "box_remainder",
    "ball_remainder",
    "COMPONENT_LABELS",
]

Array = NDArray[np.float64]
COMPONENT_LABELS = ("x", "y", "z", "rx", "ry", "rz")
POSE_LABELS = ("x", "y", "z", "roll", "pitch", "yaw")
#: Relative singular value below which a direction of the (scaled) identification
#: Jacobian counts as unidentifiable for the certificates.
DEFAULT_RCOND = 1e-9
_GROUPS = {"position": (0, 1, 2), "orientation": (3, 4, 5)}


# --------------------------------------------------------------------------- LP engine
@dataclass
class SupportResult:
    """``max_{z∈P} c^T z`` for a batch of directions.

    ``upper`` is always a valid upper bound (dual certificate); ``lower`` the
    value at a vertex of ``P`` (a valid lower bound); ``exact`` says the two
    agree (the LP was solved to optimality). ``vertex`` (K, P) is that vertex
    in parameter units; ``pivots`` the simplex pivots used.
    """

    upper: Array
    lower: Array
    exact: NDArray[np.bool_]
    vertex: Array
    pivots: NDArray[np.int64]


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
        return _leakage(C, self.col, self.N)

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
                        limit: int = 2000) -> None:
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
                max_pivots: int | None = None, batch: int = 512) -> SupportResult:
        """``max_{z∈P} c^T z`` for each row of ``C`` (K, P) [parameter units].

        ``stop_below``: per direction, stop as soon as the dual bound is at or
        below this value (the direction cannot matter); such answers have
        ``exact`` False but a valid ``upper``.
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
        for s in range(0, K, batch):
            sl = slice(s, min(K, s + batch))
            u_, l_, e_, w_, p_ = self._simplex(Cw[sl], thr[sl], max_pivots)
            up[sl], lo[sl], ex[sl], W[sl], pv[sl] = u_, l_, e_, w_, p_
        lk = self.leakage(C)
        unb = lk > 1e-9
        up[unb] = np.inf
        ex[unb] = False
        return SupportResult(up, lo, ex, self.to_params(W), pv)

    def _simplex(self, Cw: Array, thr: Array, max_pivots: int | None) -> tuple[Array, ...]:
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
        _, kbest = self.cached_lower(Cw)
        B_out = np.array([self._cache_B[k] for k in kbest])  # (K, r)
        side_out = np.array([self._cache_side[k] for k in kbest])  # (K, r)
        optimal = np.zeros(K, dtype=bool)
        piv = np.zeros(K, dtype=np.int64)
        u_row, l_row = bh + 1.0, bh - 1.0
        rowmax = float(np.max(np.abs(M))) if M.size else 1.0
        idx = np.arange(K)
        B, side, c, th = B_out.copy(), side_out.copy(), Cw.copy(), thr.copy()
        Binv = np.array([self._cache_Binv[k] for k in kbest])
        cn = np.abs(c).sum(axis=1)
        n_piv = np.zeros(K, dtype=np.int64)
        since = np.zeros(K, dtype=np.int64)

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
            if np.any(fin):
                f = idx[fin]
                B_out[f], side_out[f] = B[fin], side[fin]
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
        # Final answers from a fresh factorisation of each final basis.
        B, side = B_out, side_out
        MB = M[B]
        lam = np.linalg.solve(np.swapaxes(MB, 1, 2), Cw[:, :, None])[..., 0]
        resid = Cw - np.einsum("kpq,kp->kq", MB, lam)
        upper = np.einsum("kq,kq->k", lam, bh[B]) + np.abs(lam).sum(axis=1)
        # Rounding in lam: add the residual's worst case over a crude box of P.
        upper = upper + np.abs(resid) @ self._crude_box()
        wv = np.linalg.solve(MB, (bh[B] + side)[:, :, None])[..., 0]
        Mv = wv @ M.T
        viol = np.max(np.maximum(Mv - u_row, l_row - Mv), axis=1)
        lower = np.where(viol <= 1e-7, np.einsum("kq,kq->k", Cw, wv), -np.inf)
        exact = optimal & (upper - lower <= 1e-9 * np.abs(upper) + 1e-12)
        good = np.nonzero(optimal & (viol <= 1e-9))[0]
        if good.size:
            pick = good[:: max(1, good.size // 128)]
            self._add_cache_many(B[pick], side[pick], wv[pick])
        self.lp_count += K
        self.pivot_count += int(piv.sum())
        return upper, lower, exact, wv, piv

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


# --------------------------------------------------------------------------- instruments
@dataclass
class InstrumentModel:
    """What the instrument measures, for the bounds and the noise model.

    kind
        ``pose``: each pose component is measured directly; position
        components with error ``≤ ε`` [m], rotation-vector components (base
        frame, ``R_measured = exp([η]x) R_true``) with error ``≤ κ ε`` [rad],
        ``κ = angle_per_length`` [rad/m] (default ``1 / rot_weight``, so every
        weighted row has the same bound). ``points``: the pose is the rigid
        least-squares fit to targets at ``targets_platform`` (k, 3) [m], each
        point coordinate with error ``≤ ε``; to first order the pose error is
        ``G η`` (``G = (KᵀK)⁻¹Kᵀ``, ``K`` the points' pose Jacobian), bounded
        per pose component by ``ε |G_i|₁`` -- a box around the exact zonotope,
        so sound and somewhat conservative; second-order terms of the fit,
        ``O(ε²/target radius)``, are neglected. ``position``: positions only,
        each coordinate with error ``≤ ε``.
    """

    kind: str = "pose"
    targets_platform: Array | None = None
    angle_per_length: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("pose", "points", "position"):
            raise UsageError(f"instrument {self.kind!r}: valid: pose, points, position")
        if self.kind == "points":
            if self.targets_platform is None:
                raise UsageError("a points instrument needs its targets (k, 3) on the platform")
            T = np.asarray(self.targets_platform, dtype=float)
            if T.ndim != 2 or T.shape[1] != 3 or T.shape[0] < 3:
                raise InputError(f"points instrument targets: expected (k >= 3, 3), got {T.shape}")
            self.targets_platform = T

    def pose_error_map(self, measured_poses: Array) -> Array:
        """(N, 6, q) linear map from the instrument's own errors to pose-component errors."""
        from pincal.rotations import rpy_to_matrix, skew

        n = measured_poses.shape[0]
        if self.kind in ("pose", "position"):
            return np.broadcast_to(np.eye(6), (n, 6, 6)).copy()
        R = rpy_to_matrix(measured_poses[:, 3:])
        T = self.targets_platform
        Ra = np.einsum("nij,kj->nki", R, T)  # (N, k, 3)
        k = T.shape[0]
        K = np.zeros((n, k, 3, 6))
        K[..., :3] = np.eye(3)
        K[..., 3:] = -skew(Ra)  # δp_j = δt + δω x (R a_j) = δt - [R a_j]x δω
        K = K.reshape(n, 3 * k, 6)
        KtK = np.swapaxes(K, 1, 2) @ K
        return np.linalg.solve(KtK, np.swapaxes(K, 1, 2))  # (N, 6, 3k)

    def row_bounds(self, eps: float, measured_poses: Array, components: Sequence[bool],
                   weights: Array, rot_weight: float) -> Array:
        """Bound of each weighted residual row (pose-major, measured components) [m]."""
        comp = np.nonzero(np.asarray(components, dtype=bool) & (np.asarray(weights) > 0))[0]
        n = measured_poses.shape[0]
        if self.kind == "points":
            G = self.pose_error_map(measured_poses)
            per = eps * np.abs(G).sum(axis=2)  # (N, 6)
        else:
            kappa = 1.0 / rot_weight if self.angle_per_length is None else self.angle_per_length
            per = np.tile(np.array([eps, eps, eps, kappa * eps, kappa * eps, kappa * eps]), (n, 1))
        return (per[:, comp] * np.asarray(weights)[comp]).reshape(-1)

    def row_covariance(self, sigma: float, measured_poses: Array, components: Sequence[bool],
                       weights: Array, rot_weight: float) -> Array:
        """(N, q, q) covariance of each pose's weighted measured rows for noise ``sigma``."""
        comp = np.nonzero(np.asarray(components, dtype=bool) & (np.asarray(weights) > 0))[0]
        n = measured_poses.shape[0]
        w = np.asarray(weights)[comp]
        if self.kind == "points":
            G = self.pose_error_map(measured_poses)
            cov = sigma**2 * G @ np.swapaxes(G, 1, 2)
        else:
            kappa = 1.0 / rot_weight if self.angle_per_length is None else self.angle_per_length
            d = np.array([1, 1, 1, kappa, kappa, kappa]) ** 2 * sigma**2
            cov = np.broadcast_to(np.diag(d), (n, 6, 6)).copy()
        cov = cov[:, comp][:, :, comp]
        return cov * w[None, :, None] * w[None, None, :]

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.targets_platform is not None:
            out["targets_platform_m"] = np.asarray(self.targets_platform).tolist()
        if self.angle_per_length is not None:
            out["angle_per_length_rad_per_m"] = self.angle_per_length
        return out


def scheffe_factor(confidence: float, rank: int, dof: int | None) -> float:
    """``sqrt(χ²_r(conf))`` (σ known, ``dof`` None) or ``sqrt(r F_{r,dof}(conf))``."""
    from scipy import special

    if not 0 < confidence < 1:
        raise UsageError(f"confidence {confidence}: expected a probability in (0, 1), e.g. 0.95")
    if rank <= 0:
        return 0.0
    if dof is None:
        return float(np.sqrt(special.chdtri(rank, 1.0 - confidence)))
    if dof <= 0:
        return float("inf")
    return float(np.sqrt(rank * special.fdtri(rank, dof, confidence)))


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


# --------------------------------------------------------------------------- problem & results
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


@dataclass
class GroupBound:
    """The certified bound of one group (position [m] or orientation [rad])."""

    group: str
    bound: float  # certified: search maximum + linearisation remainder
    linear_max: float  # maximum of the linear worst case found by the search
    remainder: float  # added for the linearisation
    worst_pose: Array
    worst_component: str
    per_axis: dict[str, float]
    norm_bound: float  # bound of the error vector's length anywhere: sqrt(3) x bound
    sample_max: float  # maximum over the sampled poses (before local refinement)
    refinement_gain: float  # relative increase due to local refinement

    @property
    def unbounded(self) -> bool:
        return not np.isfinite(self.bound)

    @classmethod
    def infinite(cls, group: str) -> GroupBound:
        """A group the measurements leave unbounded."""
        inf = float("inf")
        return cls(group, inf, inf, 0.0, np.full(6, np.nan), "", {}, inf, inf, 0.0)

    def to_dict(self, unit: str) -> dict[str, Any]:
        from pincal.units import from_si

        def conv(v: float) -> float | None:
            return None if not np.isfinite(v) else float(from_si(v, unit))

        return {
            "bound": conv(self.bound),
            "unbounded": self.unbounded,
            "unit": unit,
            "linear_worst_case": conv(self.linear_max),
            "linearisation_remainder": conv(self.remainder),
            "norm_bound": conv(self.norm_bound),
            "worst_component": self.worst_component,
            "worst_pose_si": None if self.unbounded else [float(v) for v in self.worst_pose],
            "per_axis_at_worst_pose": {k: conv(v) for k, v in self.per_axis.items()},
            "sample_maximum": conv(self.sample_max),
            "refinement_gain_relative": float(self.refinement_gain),
        }


@dataclass
class GuaranteedCertificate:
    """Result of the set-membership certificate."""

    status: str  # "certified", "partial" (one group unbounded), "inconsistent", "unbounded",
    #               "nonlinear" (the linearisation remainder cannot be bounded)
    instrument_bound: float  # ε [m]
    instrument: dict[str, Any]
    groups: dict[str, GroupBound] = field(default_factory=dict)
    consistency: Consistency | None = None
    conflicts: list[dict[str, Any]] = field(default_factory=list)
    min_consistent_bound: float | None = None  # [m] (y* ε)
    unbounded: list[dict[str, Any]] = field(default_factory=list)
    row_remainder_max: float = 0.0  # largest widening of a row's bound [m, weighted]
    remainder_iterations: int = 0
    rank: int = 0
    n_parameters: int = 0
    search: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def bound(self, group: str) -> float:
        """The certified bound of ``group`` (``position`` [m] or ``orientation`` [rad]);
        ``inf`` when there is none."""
        return self.groups[group].bound if group in self.groups else float("inf")

    def pointwise(self, poses: Array) -> Array:
        """Proven bounds (N, 6) of each pose-error component at ``poses`` [m, rad]: the LP
        worst case plus the workspace remainder allowance (12 LPs per pose)."""
        if self.status not in ("certified", "partial"):
            return np.full((np.atleast_2d(poses).shape[0], 6), np.inf)
        vals, _, _ = self._evaluator.exact(np.atleast_2d(poses), chunk=16)
        allow = np.array([self.groups["position"].remainder] * 3
                         + [self.groups["orientation"].remainder] * 3)
        return vals + allow

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        return {
            "status": self.status,
            "message": self.message,
            "instrument_bound": float(from_si(self.instrument_bound, length_unit)),
            "instrument_bound_unit": length_unit,
            "instrument": self.instrument,
            "position": self.groups["position"].to_dict(length_unit) if "position" in self.groups else None,
            "orientation": self.groups["orientation"].to_dict(angle_unit) if "orientation" in self.groups else None,
            "smallest_consistent_instrument_bound": None if self.min_consistent_bound is None
            else float(from_si(self.min_consistent_bound, length_unit)),
            "conflicting_measurements": self.conflicts,
            "unbounded_directions": self.unbounded,
            "row_bound_widening_max_m": self.row_remainder_max,
            "remainder_iterations": self.remainder_iterations,
            "rank": self.rank,
            "n_parameters": self.n_parameters,
            "search": self.search,
            "maps": _maps_to_dict(self.maps, length_unit, angle_unit),
            "assumptions": GUARANTEED_ASSUMPTIONS,
        }


@dataclass
class StatisticalCertificate:
    """Result of the simultaneous Gaussian (Scheffé) certificate."""

    status: str  # "certified", "partial" (one group unbounded), "unbounded"
    confidence: float
    sigma: float  # [m] (for the instrument's length coordinates)
    sigma_estimated: bool
    k: float
    rank: int
    dof: int
    groups: dict[str, GroupBound] = field(default_factory=dict)
    unbounded: list[dict[str, Any]] = field(default_factory=list)
    search: dict[str, Any] = field(default_factory=dict)
    maps: dict[str, Any] = field(default_factory=dict)
    message: str = ""

    def bound(self, group: str) -> float:
        """The certified bound of ``group`` (``position`` [m] or ``orientation`` [rad])."""
        return self.groups[group].bound if group in self.groups else float("inf")

    def pointwise(self, poses: Array, k: float | None = None) -> Array:
        """The band (N, 6) at ``poses`` [m, rad], remainder allowance included; ``k``
        replaces the Scheffé factor (e.g. 1.96 for a pointwise band, for comparison)."""
        if self.status not in ("certified", "partial"):
            return np.full((np.atleast_2d(poses).shape[0], 6), np.inf)
        band = self._band
        k0 = band.k
        try:
            if k is not None:
                band.k = k
            vals = band(self._directions(np.atleast_2d(poses)))
        finally:
            band.k = k0
        allow = np.array([self.groups["position"].remainder] * 3
                         + [self.groups["orientation"].remainder] * 3)
        return vals + allow

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        return {
            "status": self.status,
            "message": self.message,
            "confidence": self.confidence,
            "sigma": float(from_si(self.sigma, length_unit)),
            "sigma_unit": length_unit,
            "sigma_estimated_from_residuals": self.sigma_estimated,
            "scheffe_factor_k": self.k,
            "rank": self.rank,
            "degrees_of_freedom": self.dof,
            "position": self.groups["position"].to_dict(length_unit) if "position" in self.groups else None,
            "orientation": self.groups["orientation"].to_dict(angle_unit) if "orientation" in self.groups else None,
            "unbounded_directions": self.unbounded,
            "search": self.search,
            "maps": _maps_to_dict(self.maps, length_unit, angle_unit),
            "assumptions": STATISTICAL_ASSUMPTIONS,
        }


GUARANTEED_ASSUMPTIONS = [
    "every measured coordinate's error is within the stated instrument bound (pose instrument: "
    "each position component within EPS, each base-frame rotation-vector component within the "
    "angle bound; points instrument: each point coordinate within EPS, propagated to the pose "
    "through the linearised rigid fit)",
    "the error model (per leg l0, a, b) describes the real robot exactly: no other error source",
    "the true parameters lie in the region where the second-order Taylor bound holds (the "
    "calibration converged; the remainder is bounded with finite-difference Hessians and added)",
    "the workspace maximum is found by search (corners, faces, random samples, local ascent); "
    "the bound is proven at every evaluated pose, not between them",
]
STATISTICAL_ASSUMPTIONS = [
    "instrument errors are Gaussian, independent between measurements, with the stated "
    "covariance structure (sigma given, or estimated from the residuals)",
    "the error model describes the real robot exactly",
    "the simultaneous (Scheffe) band holds at every pose of the workspace at once with the stated "
    "confidence; its maximum over the workspace is found by search",
]


@dataclass
class Certificate:
    """Both certificates of one calibration."""

    guaranteed: GuaranteedCertificate | None
    statistical: StatisticalCertificate | None
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        return {
            "schema": "pincal.certificate/1",
            "guaranteed": None if self.guaranteed is None
            else self.guaranteed.to_dict(length_unit, angle_unit),
            "statistical": None if self.statistical is None
            else self.statistical.to_dict(length_unit, angle_unit),
            "timings_s": self.timings,
            "units": {"length": length_unit, "angle": angle_unit},
        }


# --------------------------------------------------------------------------- workspace sampling
def _shrink_to_feasible(feasible: Callable[[Array], NDArray[np.bool_]], poses: Array,
                        centre: Array) -> Array:
    ok = feasible(poses)
    out = poses.copy()
    for k in np.nonzero(~ok)[0]:
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if feasible((centre + mid * (poses[k] - centre))[None])[0]:
                lo = mid
            else:
                hi = mid
        out[k] = centre + lo * (poses[k] - centre)
    return out


def structured_poses(bounds: Array, feasible: Callable[[Array], NDArray[np.bool_]]) -> Array:
    """The 64 corners, 12 face centres and the centre of the box (pulled in if infeasible)."""
    centre = bounds.mean(axis=1)
    corners = np.array(list(itertools.product(*bounds)), dtype=float)
    faces = np.repeat(centre[None], 12, axis=0)
    for k in range(6):
        faces[2 * k, k] = bounds[k, 0]
        faces[2 * k + 1, k] = bounds[k, 1]
    pts = np.vstack([corners, faces, centre[None]])
    if not feasible(centre[None])[0]:
        raise InputError("the centre of the workspace box is not commandable (stroke or "
                         "singularity); check the workspace")
    return _shrink_to_feasible(feasible, pts, centre)


def sample_poses(bounds: Array, feasible: Callable[[Array], NDArray[np.bool_]], n: int,
                 rng: np.random.Generator, boundary_fraction: float = 0.5) -> Array:
    """``n`` feasible poses; a fraction has each coordinate on a face with probability 1/2."""
    out: list[Array] = []
    have = 0
    for _ in range(200):
        if have >= n:
            break
        m = max(2 * (n - have), 64)
        cand = rng.uniform(bounds[:, 0], bounds[:, 1], size=(m, 6))
        nb = int(boundary_fraction * m)
        snap = rng.random((nb, 6)) < 0.5
        side = rng.integers(0, 2, size=(nb, 6))
        cand[:nb] = np.where(snap, bounds[np.arange(6), side], cand[:nb])
        ok = cand[feasible(cand)]
        out.append(ok)
        have += len(ok)
    poses = np.vstack(out)[:n] if out else np.zeros((0, 6))
    if len(poses) < n:
        raise InputError(f"could not find {n} commandable poses in the workspace box (found "
                         f"{len(poses)}); check the workspace, stroke and singularity limits")
    rng.shuffle(poses)
    return poses


def path_order(Q: Array, bounds: Array, start: int = 0) -> NDArray[np.int64]:
    """A greedy nearest-neighbour tour through poses (box-normalised): consecutive poses are
    close, so each batch of LPs starts from vertices cached by the previous ones."""
    n = len(Q)
    if n <= 2:
        return np.arange(n)
    span = np.where(bounds[:, 1] > bounds[:, 0], bounds[:, 1] - bounds[:, 0], 1.0)
    X = (Q - bounds[:, 0]) / span
    left = np.ones(n, dtype=bool)
    order = np.empty(n, dtype=np.int64)
    cur = start
    for k in range(n):
        order[k] = cur
        left[cur] = False
        if k == n - 1:
            break
        d = np.sum((X - X[cur]) ** 2, axis=1)
        d[~left] = np.inf
        cur = int(np.argmin(d))
    return order


# --------------------------------------------------------------------------- evaluation helpers
def _leakage(C: Array, col: Array, N: Array) -> Array:
    """Relative size of each direction's component along the unidentifiable directions
    ``N`` (orthonormal columns, in column-scaled coordinates; 0 when none)."""
    Cs = np.atleast_2d(C) / col
    if N.shape[1] == 0:
        return np.zeros(Cs.shape[0])
    nrm = np.linalg.norm(Cs, axis=1)
    return np.linalg.norm(Cs @ N, axis=1) / np.where(nrm > 0, nrm, 1.0)


def _signed(C: Array) -> Array:
    """(N, 6, P) -> (N*6*2, P): every component with both signs, index (n, i, s)."""
    N, six, P = C.shape
    return np.stack([C, -C], axis=2).reshape(N * six * 2, P)


class _GuaranteedEvaluator:
    """Exact worst cases ``max_{z∈P} |c^T z|`` per pose and component, with bookkeeping."""

    def __init__(self, poly: Polytope, directions: Callable[[Array], Array]) -> None:
        self.poly = poly
        self.directions = directions
        self.n_exact = 0
        self.n_pruned = 0

    def exact(self, Q: Array, groups: Sequence[int] = range(6),
              stop_below: dict[str, float] | None = None, chunk: int | None = None,
              bounds: Array | None = None) -> tuple[Array, Array, Array]:
        """(N, 6) bounds (NaN for components not asked), (N, 6) sign of the worst case,
        (N, 6, P) worst-case vertex. With ``stop_below`` per group, values proven below it
        are returned as that proven upper bound (not exact). With ``chunk``, the poses are
        solved ``chunk`` at a time along a nearest-neighbour tour (``bounds`` normalise the
        distances), so every chunk warm-starts from the vertices of the previous ones."""
        Q = np.atleast_2d(Q)
        if chunk is not None and len(Q) > chunk:
            order = path_order(Q, bounds) if bounds is not None else np.arange(len(Q))
            out = [self.exact(Q[order[s:s + chunk]], groups, stop_below)
                   for s in range(0, len(Q), chunk)]
            inv = np.empty_like(order)
            inv[order] = np.arange(len(order))
            return tuple(np.concatenate([o[i] for o in out])[inv] for i in range(3))
        C = self.directions(Q)
        N = Q.shape[0]
        comps = list(groups)
        sub = C[:, comps, :]
        S = _signed(sub)
        thr = None
        if stop_below is not None:
            t = np.array([stop_below.get(_group_of(i), -np.inf) for i in comps])
            thr = np.repeat(np.tile(t, N)[:, None], 2, axis=1).reshape(-1)
        res = self.poly.support(S, stop_below=thr)
        self.n_exact += int(np.sum(res.exact))
        self.n_pruned += int(np.sum(~res.exact))
        up = res.upper.reshape(N, len(comps), 2)
        vx = res.vertex.reshape(N, len(comps), 2, -1)
        out = np.full((N, 6), np.nan)
        sign = np.zeros((N, 6))
        vert = np.zeros((N, 6, self.poly.P))
        k = np.argmax(up, axis=2)
        out[:, comps] = np.take_along_axis(up, k[..., None], axis=2)[..., 0]
        sign[:, comps] = np.where(k == 0, 1.0, -1.0)
        vert[:, comps] = np.take_along_axis(vx, k[..., None, None], axis=2)[:, :, 0]
        return out, sign, vert

    def ls_dual_upper(self, C: Array) -> Array:
        """Sound, cheap upper bounds of ``max |c^T z|`` from the least-squares dual (N, 6)."""
        poly = self.poly
        N = C.shape[0]
        Cw = poly.to_w(C.reshape(-1, poly.P))
        s = poly.singular_values
        U = poly.M / s  # (m, r) = U_r
        lam = (Cw / s) @ U.T  # (K, m): M^T lam = c
        centre = lam @ poly.bh
        spread = np.abs(lam).sum(axis=1)
        up = np.abs(centre) + spread
        lk = poly.leakage(C.reshape(-1, poly.P))
        up[lk > 1e-9] = np.inf
        return up.reshape(N, 6)


def _group_of(i: int) -> str:
    return "position" if i < 3 else "orientation"



# --------------------------------------------------------------------------- the guaranteed certificate
def _row_bch_allowance(problem: CertificationProblem, per_pose_rot_bound: Array) -> Array:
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


def _leaking_groups(leakage: Callable[[Array], Array], C: Array) -> list[str]:
    """Groups whose directions (N, 6, P) touch the unidentifiable subspace."""
    lk = leakage(C.reshape(-1, C.shape[-1])).reshape(C.shape[0], 6)
    return [g for g, idx in _GROUPS.items() if np.any(lk[:, list(idx)] > 1e-9)]


def _unbounded_message(rank: int, P: int, leaking: Sequence[str], names: Sequence[str]) -> str:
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


def _unbounded_report(poly: Polytope, names: Sequence[str], C: Array, Q: Array,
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


def _first_order_gain(value: Callable[[Array], Array], bounds: Array, q: Array,
                      h: float = 1e-4) -> float:
    """Largest first-order increase of ``value`` (poses (N, 6) -> (N,)) from ``q`` per unit
    box-normalised step that stays inside the box, relative to ``value(q)``: ~0 at a local
    maximum (every coordinate at a bound pushes outwards, the others are stationary)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    span = np.where(hi > lo, hi - lo, 1.0)
    E = np.eye(6) * (h * span)
    up = value(np.minimum(q[None] + E, hi))
    dn = value(np.maximum(q[None] - E, lo))
    v0 = float(value(q[None])[0])
    at_hi, at_lo = q >= hi - 1e-12, q <= lo + 1e-12
    gain_up = np.where(at_hi, 0.0, (up - v0) / h)
    gain_dn = np.where(at_lo, 0.0, (dn - v0) / h)
    return float(max(np.max(gain_up), np.max(gain_dn), 0.0) / max(abs(v0), 1e-300))


def _ascend(evaluate: Callable[[Array], tuple[Array, Array, Array]],
            directions: Callable[[Array], Array], bounds: Array,
            feasible: Callable[[Array], NDArray[np.bool_]], starts: Array, values: Array,
            comps: Array, signs: Array, vertices: Array | None, iterations: int,
            group: Sequence[int]) -> tuple[Array, Array, int]:
    """Projected-gradient ascent of a group's worst case from several starts, in lockstep.

    The worst case at a pose is ``s c_i(q)ᵀ z*`` near ``q`` (envelope theorem: the optimal
    vertex ``z*`` is the gradient of the LP value in ``c``); ``vertices`` None means the
    value is evaluated by finite differences of ``evaluate`` itself (closed-form bounds).
    Steps are in box-normalised coordinates; a step is kept if the exact value increases.
    """
    lo, hi = bounds[:, 0], bounds[:, 1]
    span = np.where(hi > lo, hi - lo, 1.0)
    q = starts.copy()
    v = values.copy()
    comp, sign = comps.copy(), signs.copy()
    vert = None if vertices is None else vertices.copy()
    alpha = np.full(len(q), 0.05)
    active = np.ones(len(q), dtype=bool)
    h = 1e-4
    evals = 0
    for _ in range(iterations):
        a = np.nonzero(active)[0]
        if a.size == 0:
            break
        E = np.eye(6) * (h * span)
        Qp = (q[a][:, None, :] + E[None]).reshape(-1, 6)
        Qm = (q[a][:, None, :] - E[None]).reshape(-1, 6)
        if vert is not None:
            Cp = directions(Qp).reshape(a.size, 6, 6, -1)
            Cm = directions(Qm).reshape(a.size, 6, 6, -1)
            ii = comp[a]
            dC = (Cp[np.arange(a.size), :, ii] - Cm[np.arange(a.size), :, ii]) / (2 * h)
            g = sign[a][:, None] * np.einsum("kjp,kp->kj", dC, vert[a])
        else:
            vp = evaluate(Qp)[0][:, list(group)].max(axis=1).reshape(a.size, 6)
            vm = evaluate(Qm)[0][:, list(group)].max(axis=1).reshape(a.size, 6)
            g = (vp - vm) / (2 * h)
            evals += 12 * a.size
        at_lo = q[a] <= lo + 1e-12
        at_hi = q[a] >= hi - 1e-12
        g[(at_lo & (g < 0)) | (at_hi & (g > 0))] = 0.0
        gmax = np.max(np.abs(g), axis=1)
        stuck = gmax <= 1e-12 * np.maximum(np.abs(v[a]), 1e-300)
        active[a[stuck]] = False
        a, g, gmax = a[~stuck], g[~stuck], gmax[~stuck]
        if a.size == 0:
            break
        trial = np.clip(q[a] + (alpha[a] / gmax)[:, None] * g * span, lo, hi)
        ok = feasible(trial)
        tv, ts, tz = evaluate(trial)
        evals += a.size
        gv = tv[:, list(group)]
        best = np.nanargmax(gv, axis=1)
        val = gv[np.arange(a.size), best]
        better = ok & (val > v[a] * (1 + 1e-9))
        acc = a[better]
        q[acc] = trial[better]
        v[acc] = val[better]
        comp[acc] = np.asarray(group)[best[better]]
        if ts is not None:
            sign[acc] = ts[better, comp[acc]]
        if vert is not None:
            vert[acc] = tz[better, comp[acc]]
        alpha[acc] *= 1.5
        rej = a[~better]
        alpha[rej] *= 0.5
        active[rej[alpha[rej] < 1e-3]] = False
    return q, v, evals


def certify_guaranteed(problem: CertificationProblem, instrument: InstrumentModel, eps: float,
                       options: SearchOptions | None = None) -> GuaranteedCertificate:
    """The set-membership certificate for instrument bound ``eps`` [m] (see module docstring)."""
    opt = options or SearchOptions()
    rng = np.random.default_rng([opt.seed, 1])
    if not (eps > 0 and np.isfinite(eps)):
        raise UsageError(f"instrument bound {eps!r}: expected a positive length")
    t0 = time.perf_counter()
    eps_rows = instrument.row_bounds(eps, problem.measured_poses, problem.components,
                                     problem.weights, problem.rot_weight)
    n = problem.measured_poses.shape[0]
    per_pose = np.zeros((n, 6))
    comp = np.nonzero(np.asarray(problem.components, dtype=bool) & (problem.weights > 0))[0]
    per_pose[:, comp] = eps_rows.reshape(n, len(comp)) / problem.weights[comp]
    if instrument.kind == "points":
        G = instrument.pose_error_map(problem.measured_poses)
        per_pose[:, 3:] = eps * np.abs(G[:, 3:]).sum(axis=2)
    base_rows = eps_rows + _row_bch_allowance(problem, per_pose[:, 3:])
    cert = GuaranteedCertificate("certified", eps, instrument.describe(),
                                 n_parameters=problem.A.shape[1])
    H_rows = problem.row_hessians() if problem.row_hessians is not None else None

    def row_rem(poly: Polytope) -> Array:
        if H_rows is None or poly.rank == 0:
            return np.zeros(problem.A.shape[0])
        W, _ = poly.box()
        return box_remainder(H_rows, poly.V, poly.col, W)

    poly = Polytope(problem.A, problem.b, base_rows)
    raw = poly
    cert.rank = poly.rank
    cert.consistency = raw.consistency
    if not raw.consistency.consistent:
        scale = raw.consistency.scale
        probe = Polytope(problem.A, problem.b, base_rows * scale * (1 + 1e-6))
        rho = row_rem(probe)
        poly = Polytope(problem.A, problem.b, base_rows + rho)
        if not poly.consistency.consistent:
            cert.status = "inconsistent"
            cert.min_consistent_bound = float(eps * scale)
            for c in raw.consistency.conflicts[:50]:
                i = c["row"]
                k = int(problem.row_component[i])
                w = problem.weights[k]
                need = abs(problem.b[i] - problem.A[i] @ _w_to_z(raw)) / w
                cert.conflicts.append({
                    "measurement": problem.pose_ids[int(problem.row_pose[i])],
                    "component": COMPONENT_LABELS[k],
                    "residual_at_best_fit": float(need),
                    "residual_unit": "m" if k < 3 else "rad",
                    "bound": float(base_rows[i] / w),
                    "ratio": float(c["residual_over_bound"]),
                    "weight": c["weight"],
                })
            cert.message = (
                f"the instrument bound is inconsistent with the measurements: no parameter set "
                f"explains every measured coordinate within its bound (the smallest consistent "
                f"bound is {scale:.4g} times the given one). Either the bound is too small or the "
                f"error model misses an error source; the {len(raw.consistency.conflicts)} "
                "measurement components active at the best L-infinity fit conflict (listed by "
                "their weight in the fit's dual, largest first)")
            cert.search = {"time_s": time.perf_counter() - t0}
            return cert
    # Directions the measurements cannot see, if they move the platform, leave no finite bound.
    S0 = structured_poses(problem.bounds, problem.feasible)
    C0 = problem.directions(S0)
    samples = sample_poses(problem.bounds, problem.feasible, opt.samples, rng)
    Cs = problem.directions(samples)
    leaking: list[str] = []
    if poly.rank < poly.P:
        leaking = _leaking_groups(poly.leakage, np.concatenate([C0, Cs]))
        if leaking:
            cert.unbounded = _unbounded_report(poly, problem.parameter_names,
                                               np.concatenate([C0, Cs]), np.vstack([S0, samples]))
            cert.message = _unbounded_message(poly.rank, poly.P, leaking, problem.parameter_names)
            if len(leaking) == len(_GROUPS):
                cert.status = "unbounded"
                cert.search = {"time_s": time.perf_counter() - t0}
                return cert
            cert.status = "partial"
        else:
            cert.message = (f"{poly.P - poly.rank} unidentified parameter direction(s) do not "
                            "move the platform; the linearisation remainder ignores them")
    active = {g: idx for g, idx in _GROUPS.items() if g not in leaking}
    # Fixed point: every row's bound covers its own linearisation remainder.
    settled = False
    ratio = 0.0
    iterations = 0
    while iterations < 5:
        iterations += 1
        rho = row_rem(poly)
        need = base_rows + rho
        ratio = float(np.max(rho / base_rows))
        if np.all(poly.eps >= need * (1 - 1e-12)):
            settled = True
            break
        if ratio > 0.5:
            break
        poly = Polytope(problem.A, problem.b, base_rows + 1.25 * rho)
    if not settled:
        # Quadratic growth: rho(t eps) ~ t^2 rho(eps) has no fixed point t = 1 + ratio t^2
        # once ratio > 1/4; the linear model is not accurate over the consistent set.
        cert.status = "nonlinear"
        cert.message = (
            "the parameters consistent with the measurements spread so far that the linearised "
            f"model's second-order remainder reaches {ratio:.2g} times the instrument bound on "
            "some measured row: a linear certificate cannot be trusted. Measure more (or more "
            "varied) poses, or full poses instead of positions")
        cert.search = {"time_s": time.perf_counter() - t0}
        return cert
    cert.row_remainder_max = float(np.max(poly.eps - base_rows))
    cert.remainder_iterations = iterations
    cert.rank = poly.rank
    t_poly = time.perf_counter()

    ev = _GuaranteedEvaluator(poly, problem.directions)
    v0, s0, z0 = ev.exact(S0, chunk=16, bounds=problem.bounds)
    inc = {g: float(np.max(v0[:, list(idx)])) for g, idx in active.items()}
    # Samples: skip those whose least-squares-dual bound is already below the incumbent.
    U_ls = ev.ls_dual_upper(Cs)
    vals = np.full((len(samples), 6), np.nan)
    proven = np.zeros((len(samples), 6), dtype=bool)
    signs_s = np.zeros((len(samples), 6))
    verts_s = np.zeros((len(samples), 6, poly.P))
    n_lp_before = poly.lp_count
    for g, idx in active.items():
        idx_l = list(idx)
        ub = U_ls[:, idx_l].max(axis=1)
        cand = np.nonzero(ub > inc[g])[0]
        proven[np.setdiff1d(np.arange(len(samples)), cand)[:, None], idx_l] = True
        if cand.size:
            # Start at the most promising sample, then walk to near neighbours.
            lower, _ = poly.cached_lower(poly.to_w(_signed(Cs[cand][:, idx_l])))
            lower = lower.reshape(cand.size, -1).max(axis=1)
            cand = cand[path_order(samples[cand], problem.bounds, int(np.argmax(lower)))]
        for s in range(0, cand.size, 48):
            blk = cand[s:s + 48]
            v, sg, zz = ev.exact(samples[blk], groups=idx_l, stop_below={g: inc[g]})
            vals[blk[:, None], idx_l] = v[:, idx_l]
            signs_s[blk[:, None], idx_l] = sg[:, idx_l]
            verts_s[blk[:, None], idx_l] = zz[:, idx_l]
            inc[g] = max(inc[g], float(np.nanmax(v[:, idx_l])))
    sample_max = dict(inc)
    n_lp_samples = poly.lp_count - n_lp_before

    # Local refinement from the best poses of each group.
    allQ = np.vstack([S0, samples])
    allV = np.vstack([v0, vals])
    allS = np.vstack([s0, signs_s])
    allZ = np.concatenate([z0, verts_s])
    worst: dict[str, tuple[Array, float]] = {}
    n_refine_evals = 0
    for g, idx in active.items():
        idx_l = list(idx)
        gv = np.nan_to_num(allV[:, idx_l], nan=-np.inf)
        best_c = np.argmax(gv, axis=1)
        score = gv[np.arange(len(gv)), best_c]
        top = np.argsort(-score)[: max(1, opt.refine)]
        top = top[np.isfinite(score[top])]
        comps = np.asarray(idx_l)[best_c[top]]
        q_r, v_r, ne = _ascend(lambda Q, gl=idx_l: ev.exact(Q, groups=gl), problem.directions,
                               problem.bounds, problem.feasible, allQ[top], score[top], comps,
                               allS[top, comps], allZ[top, comps], opt.refine_iterations, idx_l)
        n_refine_evals += ne
        k = int(np.argmax(v_r))
        worst[g] = (q_r[k], float(v_r[k]))
        inc[g] = max(inc[g], float(v_r[k]))
    # Remainder of the workspace poses: Hessians at the worst poses, corners and samples.
    rem = _workspace_remainder(problem, poly.V, poly.col, poly.box()[0], S0, samples,
                               [w[0] for w in worst.values()], opt.hessian_poses, rng)
    local_gain: dict[str, float] = {}
    for g in leaking:
        cert.groups[g] = GroupBound.infinite(g)
    for g, idx in active.items():
        q, lin = worst[g]
        if lin < inc[g]:  # a sample or corner stayed the maximum
            kk = int(np.nanargmax(np.nan_to_num(allV[:, list(idx)], nan=-np.inf).max(axis=1)))
            q, lin = allQ[kk], inc[g]
        pv, ps, _ = ev.exact(q[None])
        per_axis = {COMPONENT_LABELS[i]: float(pv[0, i]) for i in idx}
        local_gain[g] = _first_order_gain(
            lambda Q, gl=list(idx): np.max(ev.exact(Q, groups=gl)[0][:, gl], axis=1),
            problem.bounds, q)
        r_g = rem[g]
        if g == "orientation":
            r_g += 0.5 * lin**2  # rotation vector vs integrated twist (second order)
        wc = COMPONENT_LABELS[int(np.asarray(list(idx))[np.argmax(pv[0, list(idx)])])]
        cert.groups[g] = GroupBound(
            group=g, bound=lin + r_g, linear_max=lin, remainder=r_g, worst_pose=q,
            worst_component=wc, per_axis=per_axis,
            norm_bound=float(np.sqrt(3.0) * (lin + r_g)),
            sample_max=sample_max[g],
            refinement_gain=float(lin / sample_max[g] - 1.0) if sample_max[g] > 0 else 0.0)
    t_search = time.perf_counter()
    if opt.map_resolution > 0:
        cert.maps = _maps(lambda Q: ev.exact(Q, chunk=opt.map_resolution)[0], problem,
                          cert.groups, opt.map_resolution,
                          {g: cert.groups[g].remainder for g in _GROUPS})
    t_maps = time.perf_counter()
    cert.search = {
        "structured_poses": int(len(S0)),
        "random_samples": int(len(samples)),
        "samples_pruned_by_least_squares_dual": int(np.sum(proven[:, [0, 3]])),
        "lps_for_samples": int(n_lp_samples),
        "refinement_evaluations": int(n_refine_evals),
        "lps_total": int(poly.lp_count),
        "pivots_total": int(poly.pivot_count),
        "lps_solved_to_optimality": int(ev.n_exact),
        "lps_stopped_below_incumbent": int(ev.n_pruned),
        "worst_pose_first_order_gain": local_gain,
        "worst_pose_is_local_maximum": {g: bool(v <= 1e-3) for g, v in local_gain.items()},
        "time_polytope_s": t_poly - t0,
        "time_search_s": t_search - t_poly,
        "time_maps_s": t_maps - t_search,
        "time_s": t_maps - t0,
        "guarantee": "proven at every evaluated pose; workspace maximum by search "
                     "(corners, faces, samples, local ascent), not proven between samples",
    }
    cert._poly = poly  # type: ignore[attr-defined]
    cert._evaluator = ev  # type: ignore[attr-defined]
    return cert


def _w_to_z(poly: Polytope) -> Array:
    return poly.to_params(poly._w_center[None])[0] if poly.rank else np.zeros(poly.P)


def _workspace_remainder(problem: CertificationProblem, V: Array, col: Array, W: Array,
                         S0: Array, samples: Array, worst: Sequence[Array], n_extra: int,
                         rng: np.random.Generator, *, ball: float | None = None,
                         S: Array | None = None) -> dict[str, float]:
    """Largest second-order remainder per group over corners, worst poses and some samples,
    doubled to cover the poses in between (box bound, or ball bound if ``ball`` given)."""
    if problem.direction_hessians is None:
        return {g: 0.0 for g in _GROUPS}
    extra = samples[rng.choice(len(samples), size=min(n_extra, len(samples)), replace=False)]
    Q = np.vstack([S0[:64], np.array(worst), extra])
    H = problem.direction_hessians(Q)  # (N, 6, P, P)
    if ball is None:
        rem = box_remainder(H, V, col, W)  # (N, 6)
    else:
        rem = ball_remainder(H, V, col, S, ball)
    return {g: 2.0 * float(np.max(rem[:, list(idx)])) for g, idx in _GROUPS.items()}


def ball_remainder(H: Array, V: Array, col: Array, S: Array, radius: float) -> Array:
    """``½ |S⁻¹ Vᵀ H̃ V S⁻¹|₂ radius²``: the remainder over ``|S w| ≤ radius``."""
    Hs = 0.5 * (H + np.swapaxes(H, -1, -2))
    Vc = V / S / col[:, None]
    Hy = np.matmul(np.matmul(Vc.T, Hs), Vc)
    return 0.5 * np.max(np.abs(np.linalg.eigvalsh(Hy)), axis=-1) * radius**2


def _maps(evaluate: Callable[[Array], Array], problem: CertificationProblem,
          groups: dict[str, GroupBound], res: int, remainder: dict[str, float]) -> dict[str, Any]:
    """Bounds on two planes through the worst poses: x-y (position) and roll-pitch (orientation)."""
    out: dict[str, Any] = {}
    for name, g, axes in (("xy", "position", (0, 1)), ("roll_pitch", "orientation", (3, 4))):
        if groups[g].unbounded:
            continue
        base = groups[g].worst_pose
        a = np.linspace(*problem.bounds[axes[0]], res)
        b = np.linspace(*problem.bounds[axes[1]], res)
        A_, B_ = np.meshgrid(a, b, indexing="xy")
        Q = np.repeat(base[None], A_.size, axis=0)
        Q[:, axes[0]] = A_.ravel()
        Q[:, axes[1]] = B_.ravel()
        ok = problem.feasible(Q)
        vals = np.full((A_.size, 6), np.nan)
        # Snake order (alternate rows reversed) keeps consecutive poses close.
        snake = np.arange(A_.size).reshape(res, res)
        snake[1::2] = snake[1::2, ::-1]
        snake = snake.ravel()
        snake = snake[ok[snake]]
        if snake.size:
            vals[snake] = evaluate(Q[snake])
        pos = np.nanmax(vals[:, :3], axis=1) + remainder["position"]
        rot = np.nanmax(vals[:, 3:], axis=1) + remainder["orientation"]
        out[name] = {
            "axes": [POSE_LABELS[axes[0]], POSE_LABELS[axes[1]]],
            "axis_values_si": [a.tolist(), b.tolist()],
            "through_pose_si": base.tolist(),
            "position_bound_m": np.where(ok, pos, np.nan).reshape(res, res).tolist(),
            "orientation_bound_rad": np.where(ok, rot, np.nan).reshape(res, res).tolist(),
        }
    return out


def _maps_to_dict(maps: dict[str, Any], length_unit: str, angle_unit: str) -> dict[str, Any]:
    from pincal.units import from_si

    def conv(a: Any, unit: str) -> Any:
        arr = np.asarray(a, dtype=float)
        v = from_si(arr, unit)
        return [[None if not np.isfinite(x) else float(x) for x in row] for row in np.atleast_2d(v)]

    out = {}
    for name, m in maps.items():
        units = [length_unit if ax in ("x", "y", "z") else angle_unit for ax in m["axes"]]
        out[name] = {
            "axes": m["axes"],
            "axis_units": units,
            "axis_values": [[float(from_si(v, u)) for v in vals]
                            for vals, u in zip(m["axis_values_si"], units, strict=True)],
            "through_pose_si": m["through_pose_si"],
            "through_pose_display": [float(from_si(m["through_pose_si"][POSE_LABELS.index(ax)], u))
                                     for ax, u in zip(m["axes"], units, strict=True)],
            "position_bound": conv(m["position_bound_m"], length_unit),
            "position_unit": length_unit,
            "orientation_bound": conv(m["orientation_bound_rad"], angle_unit),
            "orientation_unit": angle_unit,
            "rows_are": "second axis, columns the first",
        }
    return out


# --------------------------------------------------------------------------- the statistical certificate
class _StatisticalBand:
    """``|c^T ẑ| + k σ |S⁻¹ c_w| + bias`` per pose component (closed form)."""

    def __init__(self, problem: CertificationProblem, instrument: InstrumentModel,
                 sigma: float | None, confidence: float, rcond: float = DEFAULT_RCOND) -> None:
        A, b = problem.A, problem.b
        n = problem.measured_poses.shape[0]
        cov = instrument.row_covariance(1.0, problem.measured_poses, problem.components,
                                        problem.weights, problem.rot_weight)
        q = cov.shape[1]
        self.L = np.linalg.cholesky(cov)  # (N, q, q)
        At = np.linalg.solve(self.L, A.reshape(n, q, -1)).reshape(n * q, -1)
        bt = np.linalg.solve(self.L, b.reshape(n, q, 1)).reshape(-1)
        col = np.linalg.norm(At, axis=0)
        self.col = np.where(col > 0, col, 1.0)
        U, s, Vt = np.linalg.svd(At / self.col, full_matrices=True)
        smax = float(s[0]) if s.size else 0.0
        r = int(np.sum(s > rcond * smax)) if smax > 0 else 0
        self.rank = r
        self.S = s[:r]
        self.V = Vt[:r].T
        self.N = Vt[r:].T
        self.U = U[:, :r]
        self.w_hat = (self.U.T @ bt) / self.S
        resid = bt - self.U @ (self.S * self.w_hat)
        self.m = At.shape[0]
        self.dof = self.m - r
        self.sigma_estimated = sigma is None
        if sigma is None:
            if self.dof <= 0:
                raise InputError(f"{self.m} residual rows for {r} identifiable parameters: no "
                                 "degrees of freedom to estimate the noise; give --sigma-mm")
            sigma = float(np.sqrt(resid @ resid / self.dof))
        if not (sigma >= 0 and np.isfinite(sigma)):
            raise UsageError(f"noise sigma {sigma!r}: expected a non-negative length")
        self.sigma = float(sigma)
        self.confidence = confidence
        self.rows_bias = 0.0
        self.k = scheffe_factor(confidence, r, self.dof if self.sigma_estimated else None)

    def set_effective_rank(self, C: Array) -> None:
        """Use the dimension actually spanned by the workspace's directions (Scheffé over a
        subspace) when it is smaller than the identifiable rank."""
        Cw = (C.reshape(-1, C.shape[-1]) / self.col) @ self.V / self.S
        sv = np.linalg.svd(Cw, compute_uv=False)
        r_eff = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
        if 0 < r_eff < self.rank:
            self.k = scheffe_factor(self.confidence, r_eff,
                                    self.dof if self.sigma_estimated else None)
        self.r_eff = min(r_eff, self.rank) if r_eff else self.rank

    def leakage(self, C: Array) -> Array:
        return _leakage(C, self.col, self.N)

    def radius(self) -> float:
        """Radius of the confidence region in the principal coordinates ``S w`` (about 0)."""
        return float(np.linalg.norm(self.S * self.w_hat) + self.sigma * self.k)

    def __call__(self, C: Array) -> Array:
        shp = C.shape[:-1]
        flat = C.reshape(-1, C.shape[-1])
        Cw = (flat / self.col) @ self.V
        centre = np.abs(Cw @ self.w_hat)
        sd = np.linalg.norm(Cw / self.S, axis=1)
        band = centre + self.k * self.sigma * sd + np.sqrt(self.m) * sd * self.rows_bias
        band[self.leakage(flat) > 1e-9] = np.inf
        return band.reshape(shp)


def certify_statistical(problem: CertificationProblem, instrument: InstrumentModel, *,
                        confidence: float = 0.95, sigma: float | None = None,
                        options: SearchOptions | None = None) -> StatisticalCertificate:
    """The simultaneous Gaussian certificate (see module docstring)."""
    opt = options or SearchOptions()
    rng = np.random.default_rng([opt.seed, 2])
    t0 = time.perf_counter()
    band = _StatisticalBand(problem, instrument, sigma, confidence)
    cert = StatisticalCertificate("certified", confidence, band.sigma, band.sigma_estimated,
                                  band.k, band.rank, band.dof)
    S0 = structured_poses(problem.bounds, problem.feasible)
    samples = sample_poses(problem.bounds, problem.feasible, opt.stat_samples, rng)
    C0 = problem.directions(S0)
    Cs = problem.directions(samples)
    leaking = _leaking_groups(band.leakage, np.concatenate([C0, Cs]))
    if leaking:
        fake = Polytope.__new__(Polytope)
        fake.N, fake.col, fake.P = band.N, band.col, band.col.size
        cert.unbounded = _unbounded_report(fake, problem.parameter_names,
                                           np.concatenate([C0, Cs]), np.vstack([S0, samples]))
        cert.message = _unbounded_message(band.rank, band.col.size, leaking,
                                          problem.parameter_names)
        if len(leaking) == len(_GROUPS):
            cert.status = "unbounded"
            cert.search = {"time_s": time.perf_counter() - t0}
            return cert
        cert.status = "partial"
    active = {g: idx for g, idx in _GROUPS.items() if g not in leaking}
    comps = [i for idx in active.values() for i in idx]
    # Scheffé over the subspace the certified directions span.
    band.set_effective_rank(np.concatenate([C0, Cs[:2000]])[:, comps])
    cert.k = band.k
    # Linearisation: measured rows (a bias of the GLS estimate) and workspace poses.
    R = band.radius()
    if problem.row_hessians is not None:
        Hr = problem.row_hessians()
        n = problem.measured_poses.shape[0]
        q = band.L.shape[1]
        # Whiten the rows' Hessians like the rows.
        Hw = np.linalg.solve(band.L, Hr.reshape(n, q, -1)).reshape(Hr.shape)
        rho = ball_remainder(Hw, band.V, band.col, band.S, R)
        band.rows_bias = float(np.max(rho))
    evaluate = lambda Q: (band(problem.directions(Q)), None, None)  # noqa: E731
    v0 = band(C0)
    vs = band(Cs)
    allQ = np.vstack([S0, samples])
    allV = np.vstack([v0, vs])
    worst: dict[str, Array] = {}
    sample_max: dict[str, float] = {}
    for g, idx in active.items():
        idx_l = list(idx)
        score = allV[:, idx_l].max(axis=1)
        sample_max[g] = float(score.max())
        top = np.argsort(-score)[: max(1, opt.refine)]
        comps = np.asarray(idx_l)[np.argmax(allV[top][:, idx_l], axis=1)]
        q_r, v_r, _ = _ascend(evaluate, problem.directions, problem.bounds, problem.feasible,
                              allQ[top], score[top], comps, np.ones(len(top)), None,
                              opt.refine_iterations, idx_l)
        worst[g] = q_r[int(np.argmax(v_r))]
    rem = _workspace_remainder(problem, band.V, band.col, np.zeros(0), S0, samples,
                               list(worst.values()), opt.hessian_poses, rng, ball=R, S=band.S)
    local_gain: dict[str, float] = {}
    for g in leaking:
        cert.groups[g] = GroupBound.infinite(g)
    for g, idx in active.items():
        q = worst[g]
        pv = band(problem.directions(q[None]))[0]
        lin = float(np.max(pv[list(idx)]))
        if lin < sample_max[g]:
            kk = int(np.argmax(allV[:, list(idx)].max(axis=1)))
            q = allQ[kk]
            pv = band(problem.directions(q[None]))[0]
            lin = float(np.max(pv[list(idx)]))
        r_g = rem[g] + (0.5 * lin**2 if g == "orientation" else 0.0)
        local_gain[g] = _first_order_gain(
            lambda Q, gl=list(idx): np.max(band(problem.directions(Q))[:, gl], axis=1),
            problem.bounds, q)
        wc = COMPONENT_LABELS[int(np.asarray(list(idx))[np.argmax(pv[list(idx)])])]
        cert.groups[g] = GroupBound(
            group=g, bound=lin + r_g, linear_max=lin, remainder=r_g, worst_pose=q,
            worst_component=wc, per_axis={COMPONENT_LABELS[i]: float(pv[i]) for i in idx},
            norm_bound=float(np.sqrt(3.0) * (lin + r_g)),
            sample_max=sample_max[g],
            refinement_gain=float(lin / sample_max[g] - 1.0) if sample_max[g] > 0 else 0.0)
    if opt.map_resolution > 0:
        cert.maps = _maps(lambda Q: band(problem.directions(Q)), problem, cert.groups,
                          opt.map_resolution, {g: cert.groups[g].remainder for g in _GROUPS})
    cert.search = {
        "structured_poses": int(len(S0)),
        "random_samples": int(len(samples)),
        "effective_rank": int(getattr(band, "r_eff", band.rank)),
        "worst_pose_first_order_gain": local_gain,
        "worst_pose_is_local_maximum": {g: bool(v <= 1e-3) for g, v in local_gain.items()},
        "measured_row_bias_bound": band.rows_bias,
        "time_s": time.perf_counter() - t0,
        "guarantee": "the band holds at every pose simultaneously (Scheffe); its workspace "
                     "maximum is found by search",
    }
    cert._band = band  # type: ignore[attr-defined]
    cert._directions = problem.directions  # type: ignore[attr-defined]
    return cert


def certify(problem: CertificationProblem, instrument: InstrumentModel, *,
            bound: float | None = None, confidence: float | None = 0.95,
            sigma: float | None = None, options: SearchOptions | None = None) -> Certificate:
    """Both certificates (the guaranteed one only when an instrument ``bound`` [m] is given,
    the statistical one unless ``confidence`` is None). BLAS runs single-threaded: the LPs
    are small, and threaded BLAS on busy cores is many times slower."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    with threadpool_limits(limits=1):
        g = s = None
        if bound is not None:
            g = certify_guaranteed(problem, instrument, bound, options)
            timings["guaranteed"] = time.perf_counter() - t0
        if confidence is not None:
            t1 = time.perf_counter()
            s = certify_statistical(problem, instrument, confidence=confidence, sigma=sigma,
                                    options=options)
            timings["statistical"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return Certificate(g, s, timings)
