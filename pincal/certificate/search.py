"""The workspace search: structured and random feasible poses, nearest-neighbour order,
projected-gradient ascent, the first-order local-maximum check and the bound maps."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.results import POSE_LABELS
from pincal.exceptions import InputError

if TYPE_CHECKING:
    from pincal.certificate.problem import CertificationProblem
    from pincal.certificate.results import GroupBound

Array = NDArray[np.float64]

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
    """The ``2^d`` corners, ``2d`` face centres and the centre of the ``d``-dimensional box
    (64, 12 and 1 for a pose box), pulled in if infeasible."""
    d = bounds.shape[0]
    centre = bounds.mean(axis=1)
    corners = np.array(list(itertools.product(*bounds)), dtype=float)
    faces = np.repeat(centre[None], 2 * d, axis=0)
    for k in range(d):
        faces[2 * k, k] = bounds[k, 0]
        faces[2 * k + 1, k] = bounds[k, 1]
    pts = np.vstack([corners, faces, centre[None]])
    anchor = centre
    if not feasible(centre[None])[0]:
        # The box's centre is not commandable (a calibrated robot whose home needs a reading
        # just outside the stroke, say): pull the points towards the commandable pose
        # nearest to it instead (deterministic candidates: the centre moved along fixed
        # directions by growing fractions of the box).
        half = 0.5 * (bounds[:, 1] - bounds[:, 0])
        dirs = np.random.default_rng(0).normal(size=(256, d))
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        for frac in (0.01, 0.03, 0.1, 0.3, 0.6, 1.0):
            cand = np.clip(centre + frac * dirs * half, bounds[:, 0], bounds[:, 1])
            ok = feasible(cand)
            if np.any(ok):
                anchor = cand[np.nonzero(ok)[0][0]]
                break
        else:
            raise InputError("no pose near the centre of the workspace box is commandable "
                             "(stroke or singularity); check the workspace and the stroke")
        pts[-1] = anchor
    return _shrink_to_feasible(feasible, pts, anchor)


def sample_poses(bounds: Array, feasible: Callable[[Array], NDArray[np.bool_]], n: int,
                 rng: np.random.Generator, boundary_fraction: float = 0.5) -> Array:
    """``n`` feasible poses; a fraction has each coordinate on a face with probability 1/2."""
    d = bounds.shape[0]
    out: list[Array] = []
    have = 0
    for _ in range(200):
        if have >= n:
            break
        m = max(2 * (n - have), 64)
        cand = rng.uniform(bounds[:, 0], bounds[:, 1], size=(m, d))
        nb = int(boundary_fraction * m)
        snap = rng.random((nb, d)) < 0.5
        side = rng.integers(0, 2, size=(nb, d))
        cand[:nb] = np.where(snap, bounds[np.arange(d), side], cand[:nb])
        ok = cand[feasible(cand)]
        out.append(ok)
        have += len(ok)
    poses = np.vstack(out)[:n] if out else np.zeros((0, d))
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

def first_order_gain(value: Callable[[Array], Array], bounds: Array, q: Array,
                      h: float = 1e-4) -> float:
    """Largest first-order increase of ``value`` (poses (N, d) -> (N,)) from ``q`` per unit
    box-normalised step that stays inside the box, relative to ``value(q)``: ~0 at a local
    maximum (every coordinate at a bound pushes outwards, the others are stationary)."""
    lo, hi = bounds[:, 0], bounds[:, 1]
    span = np.where(hi > lo, hi - lo, 1.0)
    E = np.eye(len(q)) * (h * span)
    up = value(np.minimum(q[None] + E, hi))
    dn = value(np.maximum(q[None] - E, lo))
    v0 = float(value(q[None])[0])
    at_hi, at_lo = q >= hi - 1e-12, q <= lo + 1e-12
    gain_up = np.where(at_hi, 0.0, (up - v0) / h)
    gain_dn = np.where(at_lo, 0.0, (dn - v0) / h)
    return float(max(np.max(gain_up), np.max(gain_dn), 0.0) / max(abs(v0), 1e-300))


def ascend(evaluate: Callable[[Array], tuple[Array, Array, Array]],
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
    d = bounds.shape[0]
    evals = 0
    for _ in range(iterations):
        a = np.nonzero(active)[0]
        if a.size == 0:
            break
        E = np.eye(d) * (h * span)
        Qp = (q[a][:, None, :] + E[None]).reshape(-1, d)
        Qm = (q[a][:, None, :] - E[None]).reshape(-1, d)
        if vert is not None:
            Cp = directions(Qp).reshape(a.size, d, 6, -1)
            Cm = directions(Qm).reshape(a.size, d, 6, -1)
            ii = comp[a]
            dC = (Cp[np.arange(a.size), :, ii] - Cm[np.arange(a.size), :, ii]) / (2 * h)
            g = sign[a][:, None] * np.einsum("kjp,kp->kj", dC, vert[a])
        else:
            vp = evaluate(Qp)[0][:, list(group)].max(axis=1).reshape(a.size, d)
            vm = evaluate(Qm)[0][:, list(group)].max(axis=1).reshape(a.size, d)
            g = (vp - vm) / (2 * h)
            evals += 2 * d * a.size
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

def map_planes(problem: CertificationProblem) -> list[tuple[str, str, tuple[int, int]]]:
    """``(name, group, axes)`` of the maps: for a pose workspace x-y through the position's
    worst pose and roll-pitch through the orientation's; for another workspace (a URDF
    robot's joint space) the plane of its first two coordinates through each group's worst
    point; none for a one-dimensional workspace."""
    if tuple(problem.coordinates) == POSE_LABELS:
        return [("xy", "position", (0, 1)), ("roll_pitch", "orientation", (3, 4))]
    if problem.bounds.shape[0] < 2:
        return []
    c0, c1 = problem.coordinates[0], problem.coordinates[1]
    return [(f"{c0}_{c1}_position_worst", "position", (0, 1)),
            (f"{c0}_{c1}_orientation_worst", "orientation", (0, 1))]


def bound_maps(evaluate: Callable[[Array], Array], problem: CertificationProblem,
          groups: dict[str, GroupBound], res: int, remainder: dict[str, float]) -> dict[str, Any]:
    """Bounds on two planes through the worst poses (:func:`map_planes`): x-y (position) and
    roll-pitch (orientation) of a pose workspace."""
    out: dict[str, Any] = {}
    units = problem.coordinate_units or ("m",) * 3 + ("rad",) * 3
    for name, g, axes in map_planes(problem):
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
            "axes": [problem.coordinates[axes[0]], problem.coordinates[axes[1]]],
            "axis_index": list(axes),
            "axis_units_si": [units[axes[0]], units[axes[1]]],
            "axis_values_si": [a.tolist(), b.tolist()],
            "through_pose_si": base.tolist(),
            "position_bound_m": np.where(ok, pos, np.nan).reshape(res, res).tolist(),
            "orientation_bound_rad": np.where(ok, rot, np.nan).reshape(res, res).tolist(),
        }
    return out
