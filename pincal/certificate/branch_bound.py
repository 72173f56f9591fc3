"""Proving the workspace maximum: branch and bound over the workspace box.

The guaranteed certificate's pose-error bound at a commanded point ``q`` of the
workspace box (pose coordinates for the hexapod, joint coordinates for other
mechanisms; ``d`` coordinates) is, per pose component ``i``,

    f_i(q) = max_{z ∈ P} |c_i(q)ᵀ z|          (one LP per sign)

plus the linearisation remainder. The search (:mod:`~pincal.certificate.search`)
finds large values; this module proves an upper bound of ``max_q f_i(q)`` over
the whole box.

Cell bound (why it is sound)
    A cell ``X`` is a sub-box with centre ``q0`` and half-widths ``h_k``. Let ``I c``
    be the multilinear interpolant of the vector function ``c_i`` from the ``2^d``
    corners ``q_σ`` of ``X`` (weights ``φ_σ(q) >= 0`` summing to 1). ``f_i`` is the
    composition of ``c_i`` with ``g(c) = max(h_P(c), h_P(−c))``, which is convex and
    subadditive (``h_P`` is a support function), so for ``q`` in ``X``

        f_i(q) <= g(I c(q)) + g(c(q) − I c(q)) <= Σ_σ φ_σ(q) f_i(q_σ) + ‖c(q) − I c(q)‖_P.

    The interpolation error of a C² function on a box is a sum over coordinates of
    one-dimensional errors mapped by the positive, weight-one operators of the other
    coordinates, and in one dimension ``c(x) − I c(x) = −½ (x − a)(b − x) c''(ξ)``
    (Peano kernel form, a mean of ``c''`` along the edge); hence
    ``‖c(q) − I c(q)‖_P <= Σ_k ½ (h_k² − δ_k²) S_k`` with ``δ = q − q0`` and
    ``S_k >= sup_X ‖∂²c_i/∂q_k²‖_P``. Maximising over the cell coordinate by
    coordinate -- along ``k`` the bound is a linear function of ``δ_k`` plus the
    concave ``½ (h_k² − δ_k²) S_k`` -- gives

        max_X f_i <= max_σ f_i(q_σ) + Σ_k τ_k,   τ_k = max(0, A_k − D_k)² / (4 A_k),

    ``A_k = 2 h_k² S_k`` and ``D_k >= 0`` the smallest increase of the corner values
    along the edges in direction ``k`` when all the edges increase the same way (0
    otherwise): where the bound climbs steadily across the cell its maximum is at
    a corner (``τ_k = 0`` once ``D_k >= A_k``), else ``τ_k = ½ h_k² S_k``. Corner
    values are LP upper bounds (dual certificates), and the bound only grows with
    them, so it stays an upper bound.

Curvature ``S_k``
    The mechanism encloses ``∂²c_i/∂q_k²`` over the whole cell,
    ``[mid − rad, mid + rad]`` elementwise, by evaluating its own formulas in
    interval, affine or second-order Taylor arithmetic
    (:mod:`~pincal.certificate.intervals`, :mod:`~pincal.certificate.taylor`), in a basis
    of the parameter space it chooses (``ζ = B z``) so that the enclosure stays
    tight. Then ``S_k = ‖mid‖_P + Σ_j rad_j Z_j`` with ``Z_j = max_{z∈P} |ζ_j|``
    (``2P`` LPs once), and ``‖mid‖_P`` the smaller of its box bound ``Σ_j |mid_j| Z_j``
    and its bound by the polytope's principal box, or an LP (all upper bounds). A cell
    the enclosure cannot handle (a leg Jacobian not proven invertible on it) has no
    bound and is split.

Remainder
    Each cell's bound adds the mechanism's rigorous bound of the linearisation
    remainder over the cell (given the cell's linear bound).

The search
    Cells are kept in a priority queue by their bound relative to the target
    ``(1 + tol)`` times the best value attained at a commandable point so far (its LP
    value plus its pointwise remainder: what the certificate states there); the
    worst is split in two along the coordinate contributing most to its slack;
    corner points are shared between cells and solved once (warm-started LPs).
    It stops when every cell is below the target (the proven bound is within
    ``1 + tol`` of the attained value), or when the cell or time budget is spent:
    the proven bound, the largest bound of any open cell, is valid either way, the
    gap is just larger. Rounding: corner LPs carry their dual certificate; the
    enclosures are outward rounded; the final bound is raised by a relative
    ``1e-12`` for the rounding in forming ``c(q)`` at the corners.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.remainder import ParameterBounds
from pincal.certificate.results import GROUPS

if TYPE_CHECKING:
    from pincal.certificate.polytope import Polytope
    from pincal.certificate.problem import CertificationProblem

__all__ = ["CellCurvature", "ProvenBound", "BranchAndBoundOptions", "prove_maximum"]

Array = NDArray[np.float64]
_RES = 2 ** 30  # integer grid of the box: cell corners are dyadic fractions of it
_SAFETY = 1e-12


@dataclass
class CellCurvature:
    """A mechanism's enclosure over boxes of its workspace coordinates (N boxes).

    ``mid``, ``rad`` (N, d, 6, Pb): ``∂²c/∂q_k²`` lies in ``mid ± rad`` on the whole
    box, per coordinate ``k`` and pose component, in the mechanism's basis of the
    parameter space (``CertificationProblem.curvature_basis``). ``ok`` (N,): the
    enclosure holds (else the box has to be split). ``infeasible`` (N,) or None:
    boxes proven to hold no commandable point (they are dropped).
    """

    mid: Array
    rad: Array
    ok: NDArray[np.bool_]
    infeasible: NDArray[np.bool_] | None = None


@dataclass
class BranchAndBoundOptions:
    """``tolerance``: stop when the proven bound is within ``1 + tolerance`` of the
    attained one; ``max_cells`` and ``time_limit`` [s]: the budget; ``batch``: cells
    split per round; ``lp_curvature``: bound ``‖mid‖_P`` by an LP (else its box bound);
    ``max_pivots``: cap per corner LP (a capped LP still gives a valid upper bound);
    ``stop_fraction``: a corner LP stops once its dual bound is below this fraction of
    the target (such corners cannot make their cells' bounds reach it)."""

    tolerance: float = 0.1
    max_cells: int = 20000
    time_limit: float = 100.0
    batch: int = 64
    lp_curvature: bool = False
    max_pivots: int | None = None
    stop_fraction: float = 0.5


@dataclass
class ProvenBound:
    """The proven linear workspace bound of one group and how it was obtained."""

    group: str
    proven: float  # max over the cells of their bound (linear part + remainder) [m, rad]
    attained: float  # largest proven bound at a single commandable point found
    attained_pose: Array
    complete: bool  # every cell is below the target (gap <= 1 + tolerance)
    worst_cell: tuple[Array, Array] | None = None  # centre, half-widths of the worst open cell

    @property
    def gap(self) -> float:
        return float(self.proven / self.attained) if self.attained > 0 else float("inf")


@dataclass
class _Cells:
    lo: list[NDArray[np.int64]] = field(default_factory=list)
    hi: list[NDArray[np.int64]] = field(default_factory=list)
    U: list[Array] = field(default_factory=list)  # (6,) bound per component (with remainder)
    split_axis: list[int] = field(default_factory=list)


class _BranchAndBound:
    def __init__(self, poly: Polytope, problem: CertificationProblem,
                 options: BranchAndBoundOptions,
                 remainder: Callable[[Array, Array, Array], Array] | None) -> None:
        self.poly = poly
        self.problem = problem
        self.opt = options
        self.remainder = remainder
        self.bounds = np.asarray(problem.bounds, dtype=float)
        self.d = self.bounds.shape[0]
        span = self.bounds[:, 1] - self.bounds[:, 0]
        self.span = np.where(span > 0, span, 0.0)
        self.keys: dict[tuple[int, ...], int] = {}
        self.n_points = 0
        cap = 1024
        self.f_up = np.empty((cap, 6))
        self.f_lo = np.empty((cap, 6))
        self.basis_rows = np.empty((cap, 12, max(poly.rank, 1)), dtype=np.int32)  # final bases
        self.basis_side = np.empty((cap, 12, max(poly.rank, 1)), dtype=np.int8)
        self.feas = np.empty(cap, dtype=bool)
        self.checked = np.empty(cap, dtype=bool)
        self.points = np.empty((cap, self.d))
        self.sig = np.array(list(itertools.product([0, 1], repeat=self.d)), dtype=np.int64)
        B = problem.curvature_basis
        self.basis = np.eye(poly.P) if B is None else np.asarray(B, dtype=float)
        # Z_j = max_{z in P} |zeta_j|, zeta = basis z.
        res = poly.support(np.vstack([self.basis, -self.basis]))
        nb = self.basis.shape[0]
        self.Z = np.maximum(res.upper[:nb], res.upper[nb:])
        self.principal = ParameterBounds(poly)  # the polytope's principal-axis box
        self.lp_count0 = poly.lp_count
        self.threshold: Array | None = None  # per component: corner LPs may stop below it
        self.n_cells = 0
        self.n_lp_curv = 0
        self._point_rem: dict[int, Array] = {}

    # -- points
    def pose(self, key: NDArray[np.int64]) -> Array:
        return self.bounds[:, 0] + self.span * (key / _RES)

    def eval_points(self, keys: NDArray[np.int64],
                    neighbours: NDArray[np.int64] | None = None) -> NDArray[np.int64]:
        """Indices of the points with these integer keys (K, d), solving new ones (each
        LP warm-started from the final basis of the same LP at ``neighbours``' point,
        when that one is known)."""
        idx = np.empty(len(keys), dtype=np.int64)
        new: list[int] = []
        new_keys: list[tuple[int, ...]] = []
        for n, k in enumerate(map(tuple, keys)):
            j = self.keys.get(k)
            if j is None:
                j = self.keys.get(k)
            if j is None:
                new.append(n)
                new_keys.append(k)
                idx[n] = -1
            else:
                idx[n] = j
        if new:
            first: dict[tuple[int, ...], int] = {}
            for n, k in zip(new, new_keys, strict=True):
                first.setdefault(k, n)
            uniq = list(first)
            Q = np.array([self.pose(np.array(k)) for k in uniq])
            C = self.problem.directions(Q)  # (K, 6, P)
            K = len(Q)
            S = np.stack([C, -C], axis=2).reshape(-1, C.shape[-1])
            warm = None
            if neighbours is not None and self.poly.rank:
                nb = [self.keys.get(tuple(neighbours[first[k]])) for k in uniq]
                if all(j is not None for j in nb):
                    nbi = np.array(nb)
                    WB = self.basis_rows[nbi].reshape(-1, self.poly.rank).astype(np.int64)
                    WS = self.basis_side[nbi].reshape(-1, self.poly.rank).astype(float)
                    warm = (WB, WS)
            thr = None
            if self.threshold is not None:
                thr = np.repeat(np.tile(self.threshold, K), 2)  # per (point, comp, sign)
            r = self.poly.support(S, max_pivots=self.opt.max_pivots, warm=warm, stop_below=thr)
            up = r.upper.reshape(K, 6, 2).max(axis=2)
            lo = np.where(np.isfinite(r.lower), r.lower, -np.inf).reshape(K, 6, 2).max(axis=2)
            feas = np.zeros(K, dtype=bool)  # decided lazily, for candidates (best())
            self._grow(self.n_points + K)
            sl = slice(self.n_points, self.n_points + K)
            if self.poly.rank:
                self.basis_rows[sl] = r.basis.reshape(K, 12, -1)
                self.basis_side[sl] = r.side.reshape(K, 12, -1)
            self.points[sl] = Q
            self.f_up[sl] = up * (1 + _SAFETY)
            self.f_lo[sl] = lo
            self.feas[sl] = feas
            self.checked[sl] = False
            for j, k in enumerate(uniq):
                self.keys[k] = self.n_points + j
            self.n_points += K
            for n, k in zip(new, new_keys, strict=True):
                idx[n] = self.keys[k]
        return idx

    def _grow(self, n: int) -> None:
        cap = self.f_up.shape[0]
        if n <= cap:
            return
        new = max(n, 2 * cap)
        for name in ("f_up", "f_lo", "basis_rows", "basis_side", "feas", "checked", "points"):
            a = getattr(self, name)
            b = np.empty((new,) + a.shape[1:], dtype=a.dtype)
            b[:cap] = a
            setattr(self, name, b)

    # -- cells
    def evaluate(self, lo: NDArray[np.int64], hi: NDArray[np.int64],
                 axis: NDArray[np.int64] | None = None) -> tuple[Array, Array, Array]:
        """Bounds (N, 6) of the cells ``[lo, hi]`` (integer keys), slack contributions
        (N, 6, d) and which are dropped as infeasible (N,). ``axis``: the coordinate each
        cell was split along (its new corners warm-start from the parent's)."""
        N, d = lo.shape
        corners = lo[:, None, :] + self.sig[None] * (hi - lo)[:, None, :]  # (N, 2^d, d)
        nbr = None
        if axis is not None:
            nbr = corners.copy()
            ar = np.arange(N)
            # the corner across the cell along the split axis is a corner of the parent
            other = np.where(self.sig[None, :, 0] * 0 + corners[ar, :, axis] == lo[ar, axis][:, None],
                             hi[ar, axis][:, None], lo[ar, axis][:, None])
            nbr[ar[:, None], np.arange(corners.shape[1])[None], axis[:, None]] = other
        idx = self.eval_points(corners.reshape(-1, d),
                               None if nbr is None else nbr.reshape(-1, d)).reshape(N, -1)
        F = self.f_up[idx]  # (N, 2^d, 6)
        c0 = self.pose(0.5 * (lo + hi))
        h = self.span * ((hi - lo) / (2 * _RES))
        curv = self.problem.cell_curvature(c0, h)
        Zb = self.Z
        rad = curv.rad @ Zb  # (N, d, 6)
        if self.opt.lp_curvature:
            mid_z = curv.mid @ self.basis  # directions in problem coordinates
            flat = mid_z.reshape(-1, mid_z.shape[-1])
            ok_rows = np.repeat(curv.ok, d * 6)
            mn = np.full(flat.shape[0], np.inf)
            if np.any(ok_rows):
                sub = flat[ok_rows]
                r = self.poly.support(np.vstack([sub, -sub]), rtol=0.05)
                k = sub.shape[0]
                mn[ok_rows] = np.maximum(r.upper[:k], r.upper[k:])
                self.n_lp_curv += 2 * k
            mid = np.minimum(mn.reshape(N, d, 6), self._mid_norm(curv.mid))
        else:
            mid = self._mid_norm(curv.mid)
        S = np.where(curv.ok[:, None, None], mid + rad, np.inf)  # (N, d, 6)
        tau = np.zeros((N, 6, d))
        for k in range(d):
            a = np.nonzero(self.sig[:, k] == 0)[0]
            b = a + 2 ** (d - 1 - k)  # the corner across the cell along k
            diff = F[:, b, :] - F[:, a, :]  # (N, edges, 6)
            D = np.maximum(0.0, np.maximum(diff.min(axis=1), (-diff).min(axis=1)))
            A = 2.0 * h[:, k, None] ** 2 * S[:, k, :]
            with np.errstate(invalid="ignore", divide="ignore"):
                t = np.where(A > 0, np.maximum(0.0, A - D) ** 2 / (4.0 * np.where(A > 0, A, 1.0)),
                             0.0)
            tau[:, :, k] = np.where(np.isfinite(A), t, np.inf)
        U = F.max(axis=1) + tau.sum(axis=2)
        if self.remainder is not None:
            # (infinite linear bounds give infinite remainders)
            U = U + self.remainder(c0, h, U)
        infeasible = curv.infeasible if curv.infeasible is not None else np.zeros(N, bool)
        self.n_cells += N
        return U, tau, infeasible

    def _mid_norm(self, mid: Array) -> Array:
        """Upper bounds of ``‖mid‖_P`` (N, d, 6) without LPs: the smaller of the box bounds
        in the mechanism's basis (``Σ_j |mid_j| Z_j``) and in the polytope's principal axes
        (``Σ_j |w_j| W_j``); on the study's cells the second is 20-40 % smaller where the
        curvature matters (both hold, the first is what the enclosure is tight in)."""
        box = np.abs(mid) @ self.Z
        if self.poly.rank == 0:
            return box
        flat = mid.reshape(-1, mid.shape[-1]) @ self.basis
        with np.errstate(invalid="ignore"):
            principal = self.principal.norm(np.nan_to_num(flat)).reshape(box.shape)
        return np.where(np.isfinite(box), np.minimum(box, principal), box)

    def point_value(self, k: int, idx: list[int]) -> float:
        """The certificate's bound at corner point ``k`` (the LP lower value plus the
        pointwise remainder, largest component of ``idx``): what a cell's bound is
        compared with, since cell bounds include the remainder too."""
        if self.remainder is None:
            return float(np.max(self.f_lo[k, idx]))
        r = self._point_rem.get(k)
        if r is None:
            self._solve_exactly(k)
            q = self.points[k][None]
            r = self.remainder(q, np.zeros_like(q), self.f_up[k][None])[0]
            self._point_rem[k] = r
        return float(np.max(self.f_lo[k, idx] + r[idx]))

    def _solve_exactly(self, k: int) -> None:
        """Solve point ``k``'s corner LPs that stopped early (below the threshold) to
        optimality: the pointwise remainder grows with every component's linear bound,
        and the certificate states the remainder from the exact values, so the value a
        cell is compared with must use them too (else the proof's target sits above
        ``1 + tol`` times the attained value the certificate reports)."""
        up, lo = self.f_up[k] / (1 + _SAFETY), self.f_lo[k]
        if np.all(np.isfinite(lo) & (up <= lo + 1e-9 * np.abs(lo) + 1e-12)):
            return
        C = self.problem.directions(self.points[k][None])  # (1, 6, P)
        S = np.stack([C, -C], axis=2).reshape(-1, C.shape[-1])
        r = self.poly.support(S, max_pivots=self.opt.max_pivots)
        self.f_up[k] = np.minimum(self.f_up[k], r.upper.reshape(6, 2).max(axis=1) * (1 + _SAFETY))
        self.f_lo[k] = np.maximum(
            self.f_lo[k], np.where(np.isfinite(r.lower), r.lower, -np.inf).reshape(6, 2).max(axis=1))

    def best(self) -> dict[str, tuple[float, int]]:
        """Per group the largest attained value (:meth:`point_value`) at a commandable
        point and its index; commandability is checked for the candidates only, once
        each, and the remainder is added to the few best LP values."""
        n = self.n_points
        lo = self.f_lo[:n]
        out = {}
        for g, idx in GROUPS.items():
            v = lo[:, list(idx)].max(axis=1)
            while True:
                cand = np.where(~self.checked[:n] | self.feas[:n], v, -np.inf)
                k = int(np.argmax(cand)) if n else 0
                if n == 0 or not np.isfinite(cand[k]):
                    out[g] = (-np.inf, 0)
                    break
                if self.checked[k]:
                    # the remainder may reorder the best few commandable points
                    top = np.unique(np.r_[k, np.argsort(-cand)[:8]])
                    top = top[self.checked[top] & self.feas[top] & np.isfinite(cand[top])]
                    vals = [self.point_value(int(j), list(idx)) for j in top]
                    j = int(np.argmax(vals))
                    out[g] = (float(vals[j]), int(top[j]))
                    break
                top = np.argsort(-cand)[:16]
                top = top[~self.checked[top]]
                self.feas[top] = self.problem.feasible(self.points[top])
                self.checked[top] = True
        return out


def prove_maximum(poly: Polytope, problem: CertificationProblem,
                  options: BranchAndBoundOptions | None = None, *,
                  remainder: Callable[[Array, Array, Array], Array] | None = None,
                  incumbent: dict[str, float] | None = None,
                  groups: list[str] | None = None) -> tuple[dict[str, ProvenBound],
                                                            dict[str, Any]]:
    """Branch and bound (module docstring): per group the proven bound, the attained one
    and their pose, plus statistics. ``remainder(centres, halfwidths, linear_bounds)``:
    the linearisation remainder over cells (N, 6), or None. ``incumbent``: values
    attained by the search (per group), a first target. ``groups``: those to prove (the
    others are ignored)."""
    opt = options or BranchAndBoundOptions()
    if problem.cell_curvature is None:
        raise ValueError("the problem gives no cell curvature: no branch and bound")
    t0 = time.perf_counter()
    bb = _BranchAndBound(poly, problem, opt, remainder)
    d = bb.d
    root_lo = np.zeros((1, d), dtype=np.int64)
    root_hi = np.full((1, d), _RES, dtype=np.int64)
    U, tau, infeas = bb.evaluate(root_lo, root_hi)
    names = list(GROUPS) if groups is None else [g for g in GROUPS if g in groups]
    comp_group = np.array([names.index(g) if g in names else -1
                           for g in GROUPS for _ in GROUPS[g]])
    live = comp_group >= 0

    def targets() -> Array:
        b = bb.best()
        t = np.array([max(b[g][0], (incumbent or {}).get(g, 0.0)) for g in names])
        return (1.0 + opt.tolerance) * np.maximum(t, 1e-300)

    T = targets()
    if opt.stop_fraction > 0:
        bb.threshold = np.where(live, opt.stop_fraction * T[np.maximum(comp_group, 0)], np.inf)

    def ratio(u: Array) -> float:
        return float(np.max(u[live] / T[comp_group[live]]))

    heap: list[tuple[float, int]] = []
    cells: dict[int, tuple[NDArray[np.int64], NDArray[np.int64], Array, Array]] = {}
    uid = itertools.count()
    done: list[int] = []
    if not infeas[0]:
        i = next(uid)
        cells[i] = (root_lo[0], root_hi[0], U[0], tau[0])
        heapq.heappush(heap, (-ratio(U[0]), i))
    stop = ""
    while heap:
        if time.perf_counter() - t0 > opt.time_limit:
            stop = "time limit"
            break
        if bb.n_cells >= opt.max_cells:
            stop = "cell limit"
            break
        T = targets()
        if opt.stop_fraction > 0:
            bb.threshold = np.where(live, opt.stop_fraction * T[np.maximum(comp_group, 0)],
                                    np.inf)
        batch: list[int] = []
        while heap and len(batch) < opt.batch:
            _, i = heapq.heappop(heap)
            r = ratio(cells[i][2])
            if r <= 1.0:
                done.append(i)
                continue
            batch.append(i)
        if not batch:
            break
        los, his, parents, axes = [], [], [], []
        for i in batch:
            lo, hi, u, tk = cells[i]
            width = hi - lo
            if np.all(np.isfinite(tk[live])):
                comp = int(np.argmax(np.where(live, u / T[np.maximum(comp_group, 0)], -np.inf)))
                k = int(np.argmax(tk[comp]))
                if width[k] < 2:
                    k = int(np.argmax(width))
            else:
                k = int(np.argmax(width.astype(float) / _RES))
            if width[k] < 2:
                stop = "cells at the grid resolution"
                done.append(i)
                continue
            mid = lo[k] + width[k] // 2
            a_hi = hi.copy()
            a_hi[k] = mid
            b_lo = lo.copy()
            b_lo[k] = mid
            los += [lo, b_lo]
            his += [a_hi, hi]
            parents += [i, i]
            axes += [k, k]
        if not los:
            break
        L, H = np.array(los), np.array(his)
        U, tau, infeas = bb.evaluate(L, H, np.array(axes))
        T = targets()
        for j in range(len(L)):
            del_parent = cells.get(parents[j])
            u = np.minimum(U[j], del_parent[2]) if del_parent is not None else U[j]
            if infeas[j]:
                continue
            i = next(uid)
            cells[i] = (L[j], H[j], u, tau[j])
            heapq.heappush(heap, (-ratio(u), i))
        for p in set(parents):
            cells.pop(p, None)
    open_ids = [i for _, i in heap] + done
    best = bb.best()
    out: dict[str, ProvenBound] = {}
    for gi, g in enumerate(names):
        idx = list(GROUPS[g])
        if open_ids:
            vals = np.array([np.max(cells[i][2][idx]) for i in open_ids])
            w = int(np.argmax(vals))
            proven = float(vals[w])
            lo, hi = cells[open_ids[w]][0], cells[open_ids[w]][1]
            worst = (bb.pose(0.5 * (lo + hi)), bb.span * ((hi - lo) / (2 * _RES)))
        else:
            proven, worst = 0.0, None
        val, k = best[g]
        # No commandable corner yet (a tiny budget, corners outside the stroke): no pose.
        pose = bb.points[k] if bb.n_points and np.isfinite(val) else np.full(d, np.nan)
        out[g] = ProvenBound(g, proven, val, pose,
                             complete=not stop and all(
                                 np.max(cells[i][2][idx]) <= T[gi] * (1 + 1e-12) for i in open_ids),
                             worst_cell=worst)
    stats = {"cells_evaluated": int(bb.n_cells), "corner_points": int(bb.n_points),
             "lps": int(poly.lp_count - bb.lp_count0), "lps_curvature": int(bb.n_lp_curv),
             "open_cells": len(open_ids), "stopped_by": stop or "target reached",
             "time_s": time.perf_counter() - t0, "tolerance": opt.tolerance,
             # [m, rad]; None where no commandable corner was found
             "attained_si": {g: float(out[g].attained) if np.isfinite(out[g].attained) else None
                             for g in names},
             "attained_pose_si": {g: [float(x) for x in out[g].attained_pose]
                                  if np.all(np.isfinite(out[g].attained_pose)) else None
                                  for g in names}}
    return out, stats
