"""Measurement-pose design: random, factorial and coordinate-exchange pose sets.

A :class:`DesignSpace` says where poses may go (a box, a feasibility test)
and how informative a pose is (the rows of the weighted identification
Jacobian it contributes). The criteria act on the information matrix
``M = Σ_n J_nᵀ J_n`` restricted to the identifiable parameters, with the
columns scaled by fixed reference norms so values compare across designs:

* ``d``    -- D-optimality: maximise ``log det(M) / P`` (the mean log
  eigenvalue; higher is better);
* ``cond`` -- minimise the condition number of the column-scaled Jacobian
  (the paper's choice, Section 3: "its condition number will be used to
  choose the optimal pose measurement configurations");
* ``bound`` -- minimise the certified bound (see :mod:`pincal.certificate`): the
  largest predicted standard deviation, per unit instrument noise, of any
  pose-error component of the calibrated robot at the workspace's corners,
  face centres and centre, ``max_r sqrt(c_rᵀ M⁻¹ c_r)``. It is the
  statistical certificate's a-priori value up to the factor ``k σ`` (a
  G-optimality criterion over the workspace) and needs no measured data;
  orientation components count with the design's length per radian.

:func:`coordinate_exchange` is the Meyer-Nachtsheim algorithm: starting from
a random feasible design, it cycles through every pose and every coordinate,
tries each of a grid of levels for that coordinate (keeping the others), and
keeps the best feasible value; passes repeat until no change improves the
criterion. Unlike a textbook D-optimal design it never replicates a pose:
replicates only average noise, while distinct poses also check the model
across the workspace.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pincal.choices import CRITERIA, DESIGNS
from pincal.exceptions import InputError, UsageError

__all__ = [
    "sample_feasible",
    "DesignSpace",
    "Design",
    "CRITERIA",
    "DESIGNS",
    "criterion_value",
    "random_design",
    "factorial_design",
    "coordinate_exchange",
    "make_design",
    "evenly_distributed",
]

Array = NDArray[np.float64]


@dataclass
class DesignSpace:
    """Where poses may be placed and what they tell.

    Attributes
    ----------
    bounds:
        (d, 2) absolute limits of each coordinate: the six pose coordinates [m, rad], or
        (``coordinates="joints"``) each actuated joint's reading [rad, m].
    feasible:
        Poses (N, 6) -> mask (N,): inside the workspace, readings in the
        stroke, far enough from singularities.
    jacobian:
        Poses (N, 6) -> weighted identification Jacobian rows (N, r, P).
    columns:
        Identifiable parameter columns (indices) the criteria use.
    column_scale:
        Reference column norms per parameter (one pose's RMS contribution).
    reference:
        Scaled pose-error directions (R, len(columns)) at the workspace's
        corners, face centres and centre, for the ``bound`` criterion.
    """

    bounds: Array
    feasible: Callable[[Array], NDArray[np.bool_]]
    jacobian: Callable[[Array], Array]
    columns: NDArray[np.int64] | None = None
    column_scale: Array | None = None
    names: list[str] = field(default_factory=list)
    reference: Array | None = None
    #: ``"pose"``: points are output poses (N, 6); ``"joints"``: actuated joint readings (N, k).
    coordinates: str = "pose"

    def calibrate_scaling(self, rng: np.random.Generator, n: int = 400) -> None:
        """Fix the identifiable columns and their reference scaling from a random design."""
        from pincal.identify.identifiability import analyse_identifiability

        poses = sample_feasible(self, n, rng)
        J = self.jacobian(poses)
        A = J.reshape(-1, J.shape[-1])
        ident = analyse_identifiability(A, self.names or [f"p{k}" for k in range(A.shape[1])])
        self.columns = ident.identifiable_index
        self.column_scale = np.linalg.norm(A[:, self.columns], axis=0) / np.sqrt(n)
        # Where the certified bound is evaluated a priori (criterion "bound").
        centre = self.bounds.mean(axis=1)
        corners = np.array(list(itertools.product(*self.bounds)), dtype=float)
        d = len(self.bounds)
        faces = np.repeat(centre[None], 2 * d, axis=0)
        for k in range(d):
            faces[2 * k, k], faces[2 * k + 1, k] = self.bounds[k]
        ref = _shrink_to_feasible(self, np.vstack([corners, faces, centre[None]]), centre)
        Jr = self.jacobian(ref)
        self.reference = (Jr[..., self.columns] / self.column_scale).reshape(-1, len(self.columns))


@dataclass
class Design:
    """A pose set and its criterion values."""

    poses: Array
    kind: str
    criterion: str
    d_value: float
    cond_value: float
    passes: int = 0
    evaluations: int = 0
    bound_value: float = float("nan")
    #: For a joint-space design: the actuated joints' readings (n, k); ``poses`` are then
    #: the nominal robot's output poses there.
    readings: Array | None = None

    def value(self, criterion: str | None = None) -> float:
        c = criterion or self.criterion
        if c == "bound":
            return self.bound_value
        return self.d_value if c == "d" else self.cond_value


def _info(space: DesignSpace, J: Array) -> Array:
    assert space.columns is not None and space.column_scale is not None
    Js = J[..., space.columns] / space.column_scale
    return np.einsum("...rp,...rq->...pq", Js, Js)


def _crit_from_M(M: Array, criterion: str, ref: Array | None = None) -> Array:
    """Criterion of information matrices (..., P, P), oriented so that smaller is better."""
    if criterion == "bound":
        return _bound_from_M(M, ref)
    if criterion == "d":
        sign, logdet = np.linalg.slogdet(M)
        P = M.shape[-1]
        return np.where(sign > 0, -logdet / P, np.inf)
    # cond of the column-scaled Jacobian = sqrt(cond of its normalised information matrix)
    d = np.sqrt(np.clip(np.einsum("...ii->...i", M), 1e-300, None))
    Mn = M / d[..., :, None] / d[..., None, :]
    ev = np.linalg.eigvalsh(Mn)
    return np.where(ev[..., 0] > 0, np.sqrt(ev[..., -1] / np.clip(ev[..., 0], 1e-300, None)), np.inf)


def _bound_from_M(M: Array, ref: Array | None) -> Array:
    """``max_r sqrt(r^T M^-1 r)`` over the reference directions (inf if M is singular)."""
    if ref is None:
        raise UsageError("criterion 'bound' needs the design space's reference directions: "
                         "call DesignSpace.calibrate_scaling first")
    M = np.asarray(M)
    flat = M.reshape((-1,) + M.shape[-2:])
    out = np.full(flat.shape[0], np.inf)
    # Singular (rank-deficient) information matrices score as infinitely bad. The sign of
    # the determinant is not a test: rounding can make a rank-18 matrix "positive definite".
    ev = np.linalg.eigvalsh(flat)
    ok = np.nonzero(ev[:, 0] > 1e-12 * np.maximum(ev[:, -1], 1e-300))[0]
    if ok.size:
        X = np.linalg.solve(flat[ok], np.broadcast_to(ref.T, (ok.size,) + ref.T.shape))
        q = np.einsum("kpr,rp->kr", X, ref).max(axis=1)
        out[ok] = np.where(q > 0, np.sqrt(np.maximum(q, 0.0)), np.inf)
    return out.reshape(M.shape[:-2])


def _bound_exchange(Mk: Array, Jc: Array, ref: Array) -> Array:
    """``bound`` of ``Mk + Jcᵀ Jc`` for each candidate's scaled rows ``Jc`` (L, r, P), by
    the Woodbury formula on one factorisation of ``Mk`` (falls back to direct solves when
    ``Mk`` is singular)."""
    import scipy.linalg

    try:
        cf = scipy.linalg.cho_factor(Mk)
    except np.linalg.LinAlgError:
        return _bound_from_M(Mk + np.einsum("lrp,lrq->lpq", Jc, Jc), ref)
    Y = scipy.linalg.cho_solve(cf, ref.T)  # (P, R)
    q0 = np.einsum("pr,rp->r", Y, ref)
    G = Jc @ Y  # (L, r, R)
    Z = scipy.linalg.cho_solve(cf, np.concatenate(list(np.swapaxes(Jc, 1, 2)), axis=1))
    Z = np.stack(np.split(Z, Jc.shape[0], axis=1))  # (L, P, r)
    S = np.eye(Jc.shape[1]) + Jc @ Z
    q = q0[None] - np.einsum("lar,lar->lr", G, np.linalg.solve(S, G))
    return np.where(np.all(q > 0, axis=1), np.sqrt(np.max(q, axis=1)), np.inf)


def criterion_value(space: DesignSpace, poses: Array, criterion: str) -> float:
    """``log det(M)/P`` (criterion ``d``, larger is better), the condition number, or the
    predicted bound per unit noise (``bound``)."""
    M = _info(space, space.jacobian(np.atleast_2d(poses))).sum(axis=0)
    v = float(_crit_from_M(M, criterion, space.reference))
    return -v if criterion == "d" else v


def sample_feasible(space: DesignSpace, n: int, rng: np.random.Generator,
                    max_tries: int = 200) -> Array:
    """``n`` poses (n, 6) [m, rad] drawn uniformly in the box, keeping the feasible ones."""
    out = []
    have = 0
    for _ in range(max_tries):
        cand = rng.uniform(space.bounds[:, 0], space.bounds[:, 1],
                           size=(max(2 * n, 64), len(space.bounds)))
        ok = cand[space.feasible(cand)]
        out.append(ok)
        have += len(ok)
        if have >= n:
            break
    poses = np.vstack(out)[:n] if out else np.zeros((0, len(space.bounds)))
    if len(poses) < n:
        raise InputError(f"could not find {n} feasible poses in the workspace (found {len(poses)}); "
                         "check the workspace, stroke and singularity limits")
    return poses


def _finish(space: DesignSpace, poses: Array, kind: str, criterion: str, **kw: int) -> Design:
    bound = criterion_value(space, poses, "bound") if space.reference is not None else float("nan")
    return Design(poses, kind, criterion, criterion_value(space, poses, "d"),
                  criterion_value(space, poses, "cond"), bound_value=bound, **kw)


def random_design(space: DesignSpace, n: int, rng: np.random.Generator,
                  criterion: str = "d") -> Design:
    """``n`` feasible poses drawn uniformly in the workspace box."""
    return _finish(space, sample_feasible(space, n, rng), "random", criterion)


def _shrink_to_feasible(space: DesignSpace, corners: Array, centre: Array) -> Array:
    """Move infeasible corners towards the centre until they are feasible (bisection)."""
    ok = space.feasible(corners)
    out = corners.copy()
    for k in np.nonzero(~ok)[0]:
        lo, hi = 0.0, 1.0  # fraction of the way from centre to corner
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            if space.feasible((centre + mid * (corners[k] - centre))[None])[0]:
                lo = mid
            else:
                hi = mid
        out[k] = centre + lo * (corners[k] - centre)
    return out


def factorial_design(space: DesignSpace, n: int | None, rng: np.random.Generator,
                     criterion: str = "d") -> Design:
    """Two-level full factorial on the six pose limits (64 corners).

    Corners that are infeasible (stroke, singularity) are pulled towards the
    workspace centre until feasible. With ``n`` below 64 the ``n`` corners that
    are best together under ``criterion`` are kept (greedy selection then
    pairwise exchange); with ``n`` above 64, random feasible poses are added.
    """
    centre = space.bounds.mean(axis=1)
    corners = np.array(list(itertools.product(*space.bounds)), dtype=float)
    corners = _shrink_to_feasible(space, corners, centre)
    if n is None or n == len(corners):
        return _finish(space, corners, "factorial", criterion)
    if n > len(corners):
        extra = sample_feasible(space, n - len(corners), rng)
        return _finish(space, np.vstack([corners, extra]), "factorial", criterion)
    Jc = space.jacobian(corners)
    Mi = _info(space, Jc)  # (64, P, P) per corner
    P = Mi.shape[-1]
    chosen: list[int] = []
    M = 1e-9 * np.eye(P)
    for _ in range(n):
        rest = [k for k in range(len(corners)) if k not in chosen]
        vals = _crit_from_M(M + Mi[rest], criterion if len(chosen) >= 1 else "d", space.reference)
        k = rest[int(np.argmin(vals))]
        chosen.append(k)
        M = M + Mi[k]
    # Exchange: swap a chosen corner for an unchosen one while it improves.
    improved = True
    while improved:
        improved = False
        cur = float(_crit_from_M(M, criterion, space.reference))
        for i, k in enumerate(list(chosen)):
            rest = [j for j in range(len(corners)) if j not in chosen]
            vals = _crit_from_M(M - Mi[k] + Mi[rest], criterion, space.reference)
            j = int(np.argmin(vals))
            if vals[j] < cur - 1e-12 * abs(cur):
                M = M - Mi[k] + Mi[rest[j]]
                chosen[i] = rest[j]
                cur = float(vals[j])
                improved = True
    return _finish(space, corners[sorted(chosen)], "factorial", criterion)


def coordinate_exchange(
    space: DesignSpace,
    n: int,
    rng: np.random.Generator,
    criterion: str = "d",
    *,
    levels: int = 9,
    max_passes: int = 10,
    start: Array | None = None,
) -> Design:
    """Meyer-Nachtsheim coordinate exchange (see module docstring).

    For ``bound`` (a maximum over directions, whose exchanges stall in poor local optima
    from a random start) the search starts from the D-optimal coordinate-exchange design,
    so it can only improve on it; candidates are scored by a rank-update formula.
    """
    if criterion not in CRITERIA:
        raise UsageError(f"criterion {criterion!r}: valid: {', '.join(CRITERIA)}")
    if criterion == "bound" and start is None:
        start = coordinate_exchange(space, n, rng, "d", levels=levels, max_passes=max_passes).poses
    poses = sample_feasible(space, n, rng) if start is None else np.array(start, dtype=float)
    grid = [np.linspace(lo, hi, levels) for lo, hi in space.bounds]
    Mi = _info(space, space.jacobian(poses))
    M = Mi.sum(axis=0)
    cur = float(_crit_from_M(M, criterion, space.reference))
    evaluations = 0
    passes = 0
    for passes in range(1, max_passes + 1):  # noqa: B007 - the count is returned
        changed = False
        for k in range(n):
            for c in range(len(space.bounds)):
                cand = np.repeat(poses[k][None], levels, axis=0)
                cand[:, c] = grid[c]
                ok = space.feasible(cand)
                # No replicates: a pose already in the design adds no new information
                # about the model's validity elsewhere, and users want coverage.
                others = np.delete(poses, k, axis=0)
                if len(others):
                    same = np.all(np.abs(cand[:, None, :] - others[None]) < 1e-12, axis=2).any(axis=1)
                    ok &= ~same
                if not np.any(ok):
                    continue
                cand = cand[ok]
                Jc = space.jacobian(cand)
                Mc = _info(space, Jc)
                if criterion == "bound":
                    vals = _bound_exchange(M - Mi[k], Jc[..., space.columns] / space.column_scale,
                                           space.reference)
                else:
                    vals = _crit_from_M(M - Mi[k] + Mc, criterion, space.reference)
                evaluations += len(cand)
                j = int(np.argmin(vals))
                if vals[j] < cur - 1e-10 * abs(cur):
                    M = M - Mi[k] + Mc[j]
                    Mi[k] = Mc[j]
                    poses[k] = cand[j]
                    cur = float(vals[j])
                    changed = True
        if not changed:
            break
    return _finish(space, poses, "coordinate-exchange", criterion, passes=passes,
                   evaluations=evaluations)


def make_design(space: DesignSpace, kind: str, n: int, rng: np.random.Generator,
                criterion: str = "d") -> Design:
    """One entry point for the three designs."""
    if criterion not in CRITERIA:
        raise UsageError(f"criterion {criterion!r}: valid: {', '.join(CRITERIA)}")
    if n < 1:
        raise UsageError(f"number of poses must be positive, got {n}")
    if kind not in DESIGNS:
        raise UsageError(f"design {kind!r}: valid: {', '.join(DESIGNS)}")
    from pincal._threads import single_threaded_blas

    with single_threaded_blas():
        if space.columns is None:
            space.calibrate_scaling(rng)
        if kind == "random":
            return random_design(space, n, rng, criterion)
        if kind == "factorial":
            return factorial_design(space, n, rng, criterion)
        return coordinate_exchange(space, n, rng, criterion)


def evenly_distributed(space: DesignSpace, n: int, rng: np.random.Generator | None = None) -> Array:
    """``n`` feasible poses (n, 6) [m, rad] spread evenly through the workspace box: the
    feasible points of a scrambled Halton sequence, in order (a low-discrepancy set, for
    verification poses "evenly distributed in the workspace" as the paper's Section 5.3)."""
    from scipy.stats import qmc

    if n < 1:
        raise UsageError(f"number of poses must be positive, got {n}")
    seq = qmc.Halton(d=space.bounds.shape[0], scramble=True,
                     seed=rng if rng is not None else np.random.default_rng(0))
    lo, hi = space.bounds[:, 0], space.bounds[:, 1]
    out: list[Array] = []
    have = 0
    for _ in range(200):
        cand = lo + seq.random(max(2 * n, 64)) * (hi - lo)
        ok = cand[space.feasible(cand)]
        out.append(ok)
        have += len(ok)
        if have >= n:
            return np.vstack(out)[:n]
    raise InputError(f"could not find {n} feasible poses in the workspace (found {have}); "
                     "check the workspace, stroke and singularity limits")
