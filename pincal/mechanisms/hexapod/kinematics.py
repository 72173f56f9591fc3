"""Batched analytic kinematics of the hexapod (paper eqs. 3-6).

Inverse kinematics is closed form: ``l_i = |R a_i + t - b_i|`` (eq. 4) and
``s_i = l_i - l0_i`` (eq. 5). Forward kinematics is a vectorised Newton
iteration on the six leg equations (the paper's Section 2.2 Newton-Raphson),
but with the orientation updated on SO(3) (``R <- exp([dw]x) R``) rather than
in RPY angles, so that the Jacobian is the classical leg Jacobian
``[u_i^T, ((R a_i) x u_i)^T]`` and no Euler-angle singularity enters the
iteration. Poses whose Newton step stalls are retried with a damped
(Levenberg-Marquardt) iteration before being reported as not converged.

The batched solver is written for throughput (about 1.5 µs per pose on
100,000 poses, see docs/benchmarks.md): component-major arrays in cache-sized
chunks, a second-order first guess from home, an unrolled LU on the
preconditioned Jacobian, Cayley rotation updates and a certified bound in
place of a per-pose SVD for the singularity check (the fast path,
:mod:`pincal.mechanisms.hexapod.batched_fk`). The plain iteration (:func:`_newton`) remains as the
fallback and as the reference the tests compare with.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal._chunks import map_rows
from pincal.exceptions import ConvergenceError, InputError, SingularityError
from pincal.mechanisms.hexapod.batched_fk import FastSetup, fast_setup, forward_fast
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.rotations import matrix_to_rpy, rpy_to_matrix, so3_exp

__all__ = [
    "FKResult",
    "leg_vectors",
    "leg_lengths",
    "inverse_kinematics",
    "leg_jacobian",
    "jacobian_condition",
    "pose_condition",
    "condition_at_most",
    "singular_rows",
    "leg_jacobian_fast",
    "forward_kinematics",
    "DEFAULT_FK_TOL",
    "SINGULAR_CONDITION",
]

Array = NDArray[np.float64]

#: Forward kinematics stops when every leg length matches to this [m].
DEFAULT_FK_TOL = 1e-12
#: A pose whose scaled leg Jacobian has a condition number above this is
#: treated as singular (no trustworthy forward kinematics).
SINGULAR_CONDITION = 1e6


def _as_poses(poses: ArrayLike) -> Array:
    q = np.asarray(poses, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != 6:
        raise InputError(f"poses: expected shape (N, 6), got {np.shape(poses)}")
    return q


def leg_vectors(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """(N, 6, 3) leg vectors ``R a_i + t - b_i`` in the base frame [m] (eq. 3)."""
    q = _as_poses(poses)
    R = rpy_to_matrix(q[:, 3:])
    return np.einsum("nij,kj->nki", R, geometry.a_platform) + q[:, None, :3] - geometry.b_base


def leg_lengths(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """(N, 6) leg lengths ``l_i`` [m] at poses (N, 6) [m, rad] (eq. 4), in row blocks."""
    return map_rows(lambda q: np.linalg.norm(leg_vectors(geometry, q), axis=-1),
                    _as_poses(poses))


def inverse_kinematics(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """(N, 6) actuator readings ``s_i`` [m] that put the platform at ``poses`` (eqs. 4-5)."""
    return geometry.readings_from_lengths(leg_lengths(geometry, poses))


def _jacobian_from(R: Array, t: Array, geometry: HexapodGeometry) -> tuple[Array, Array]:
    aR = np.einsum("nij,kj->nki", R, geometry.a_platform)
    v = aR + t[:, None, :] - geometry.b_base
    lengths = np.linalg.norm(v, axis=-1)
    u = v / lengths[..., None]
    J = np.concatenate([u, np.cross(aR, u)], axis=-1)
    return J, lengths


def leg_jacobian(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """(N, 6, 6) ``dl/d[t, w]``: rows ``[u_i^T, ((R a_i) x u_i)^T]``.

    ``w`` is a small rotation in the base frame (``R <- exp([w]x) R``), the
    paper's angular error vector ``δω`` of eq. 9. Units: [m/m, m/rad].
    """
    q = _as_poses(poses)
    J, _ = _jacobian_from(rpy_to_matrix(q[:, 3:]), q[:, :3], geometry)
    return J


def leg_jacobian_fast(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """:func:`leg_jacobian` computed component by component (about 4x faster; equal to it to
    rounding, ~1e-15): for the threshold checks that evaluate many Jacobians a pose."""
    q = _as_poses(poses)
    cr, cp, cy = np.cos(q[:, 3]), np.cos(q[:, 4]), np.cos(q[:, 5])
    sr, sp, sy = np.sin(q[:, 3]), np.sin(q[:, 4]), np.sin(q[:, 5])
    R = ((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
         (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
         (-sp, cp * sr, cp * cr))
    a, b = geometry.a_platform, geometry.b_base
    aR = [R[i][0][:, None] * a[:, 0] + R[i][1][:, None] * a[:, 1] + R[i][2][:, None] * a[:, 2]
          for i in range(3)]  # (N, 6) per component: R a_k
    v = [aR[i] + (q[:, i][:, None] - b[:, i]) for i in range(3)]
    inv_l = 1.0 / np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    u = [vi * inv_l for vi in v]
    J = np.empty((q.shape[0], 6, 6))
    for i in range(3):
        J[:, :, i] = u[i]
    J[:, :, 3] = aR[1] * u[2] - aR[2] * u[1]
    J[:, :, 4] = aR[2] * u[0] - aR[0] * u[2]
    J[:, :, 5] = aR[0] * u[1] - aR[1] * u[0]
    return J


def singular_rows(geometry: HexapodGeometry, poses: ArrayLike,
                  limit: float = SINGULAR_CONDITION) -> tuple[NDArray[np.int64], Array]:
    """Rows of ``poses`` whose scaled leg-Jacobian condition number exceeds ``limit``, and
    those condition numbers (exact), in row blocks (see :func:`condition_at_most`)."""
    q = _as_poses(poses)
    ok = map_rows(lambda b: condition_at_most(geometry, leg_jacobian_fast(geometry, b), limit)[0],
                  q)
    bad = np.nonzero(~ok)[0]
    return bad, pose_condition(geometry, q[bad])


def pose_condition(geometry: HexapodGeometry, poses: ArrayLike) -> Array:
    """(N,) :func:`jacobian_condition` of the leg Jacobians at ``poses``, in row blocks
    (never the (N, 6, 6) Jacobians at once)."""
    return map_rows(lambda q: jacobian_condition(geometry, leg_jacobian(geometry, q)),
                    _as_poses(poses))


def condition_at_most(geometry: HexapodGeometry, J: Array, limit: float
                      ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Whether ``jacobian_condition(J) <= limit`` and whether ``det J`` has the home pose's
    sign, for a stack of leg Jacobians (N, 6, 6), mostly without an SVD.

    With ``M = J J0^-1 = I + E`` (``J0`` at home) and ``e = |E|_F < 1``,
    ``cond(J) <= cond(J0) (1 + e) / (1 - e)`` and ``det M > 0``: where that bound is
    below ``limit`` both answers are certain. The other rows get the exact SVD and
    determinant, so the answers are those of the exact computation.
    """
    n = J.shape[0]
    ok = np.zeros(n, dtype=bool)
    same_sign = np.zeros(n, dtype=bool)
    J0 = leg_jacobian(geometry, geometry.home_pose)[0]
    sign0 = np.sign(np.linalg.det(J0))
    try:
        J0inv = np.linalg.inv(J0)
        k0 = float(jacobian_condition(geometry, J0[None])[0])
    except np.linalg.LinAlgError:
        rest = np.ones(n, dtype=bool)
    else:
        E = J @ J0inv
        E[:, range(6), range(6)] -= 1.0
        e = np.sqrt(np.einsum("nij,nij->n", E, E))
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(e < 1.0, k0 * (1.0 + e) / (1.0 - e), np.inf)
        sure = bound <= limit * (1.0 - 1e-9)  # a margin for the bound's own rounding
        ok[sure] = True
        same_sign[sure] = True
        rest = ~sure
    if np.any(rest):
        Jr = J[rest]
        ok[rest] = jacobian_condition(geometry, Jr) <= limit
        same_sign[rest] = np.sign(np.linalg.det(Jr)) == sign0
    return ok, same_sign


def jacobian_condition(geometry: HexapodGeometry, J: Array) -> Array:
    """Condition numbers of leg Jacobians with rotations scaled by the platform size.

    The angular columns are divided by :meth:`HexapodGeometry.characteristic_length`
    so that both halves are dimensionless and comparable.
    """
    scale = np.ones(6)
    scale[3:] = 1.0 / geometry.characteristic_length()
    s = np.linalg.svd(J * scale, compute_uv=False)
    with np.errstate(divide="ignore"):
        return np.where(s[..., -1] > 0, s[..., 0] / s[..., -1], np.inf)


class FKResult:
    """Forward kinematics of a batch of readings.

    Attributes
    ----------
    poses:
        (N, 6) platform poses [m, rad].
    converged:
        (N,) whether every leg length matches within ``tol``.
    iterations:
        (N,) Newton iterations used (the first-guess step from home and any
        damped iterations are counted).
    residual:
        (N,) largest leg-length mismatch at the returned pose [m].
    condition:
        (N,) condition number of the scaled leg Jacobian at the pose
        (:func:`jacobian_condition`). Computed exactly (an SVD per pose) the
        first time it is read, unless it was given: forward kinematics itself
        only needs a certified bound to rule out singular poses.
    """

    __slots__ = ("poses", "converged", "iterations", "residual", "_condition", "_geometry")

    def __init__(
        self,
        poses: Array,
        converged: NDArray[np.bool_],
        iterations: NDArray[np.int64],
        residual: Array,
        condition: Array | None = None,
        *,
        geometry: HexapodGeometry | None = None,
    ) -> None:
        if condition is None and geometry is None:
            raise TypeError("FKResult: give the condition numbers or the geometry to compute them")
        set_ = object.__setattr__
        set_(self, "poses", poses)
        set_(self, "converged", converged)
        set_(self, "iterations", iterations)
        set_(self, "residual", residual)
        set_(self, "_condition", None if condition is None else np.asarray(condition, dtype=float))
        set_(self, "_geometry", geometry)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"FKResult is read-only (cannot set {name!r})")

    def __repr__(self) -> str:
        return (f"FKResult(poses=<{self.poses.shape[0]} poses>, converged={int(np.sum(self.converged))}"
                f"/{self.converged.size}, max residual={np.max(self.residual, initial=0.0):.3g} m)")

    @property
    def condition(self) -> Array:
        if self._condition is None:
            g = self._geometry
            assert g is not None
            object.__setattr__(self, "_condition", jacobian_condition(g, leg_jacobian(g, self.poses)))
        return self._condition  # type: ignore[return-value]

    @property
    def all_converged(self) -> bool:
        return bool(np.all(self.converged))


def _newton(
    geometry: HexapodGeometry,
    target: Array,
    R: Array,
    t: Array,
    tol: float,
    max_iter: int,
    iters: NDArray[np.int64],
    damping: float = 0.0,
) -> tuple[Array, Array, Array]:
    """Plain (or damped) Newton on (N, 3, 3) / (N, 3) arrays: the reference iteration.

    Used for the damped fallback of rows the fast iteration did not converge,
    and by tests as the plain implementation the fast one must agree with.
    Updates ``R``, ``t`` and ``iters`` in place.
    """
    n = target.shape[0]
    active = np.arange(n)
    resid = np.full(n, np.inf)
    for _ in range(max_iter):
        J, lengths = _jacobian_from(R[active], t[active], geometry)
        f = lengths - target[active]
        err = np.max(np.abs(f), axis=1)
        resid[active] = err
        done = err <= tol
        if np.all(done):
            break
        keep = ~done
        active, J, f = active[keep], J[keep], f[keep]
        if damping > 0.0:
            JT = np.swapaxes(J, 1, 2)
            A = JT @ J + damping * np.eye(6)
            step = -np.linalg.solve(A, (JT @ f[..., None]))[..., 0]
        else:
            try:
                step = -np.linalg.solve(J, f[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = -(np.linalg.pinv(J) @ f[..., None])[..., 0]
        # Limit steps so a far-off guess cannot jump through the base.
        norm = np.linalg.norm(step, axis=1)
        cap = 0.5
        big = norm > cap
        if np.any(big):
            step[big] *= (cap / norm[big])[:, None]
        t[active] += step[:, :3]
        R[active] = so3_exp(step[:, 3:]) @ R[active]
        iters[active] += 1
    else:
        J, lengths = _jacobian_from(R[active], t[active], geometry)
        resid[active] = np.max(np.abs(lengths - target[active]), axis=1)
    return R, t, resid


def forward_kinematics(
    geometry: HexapodGeometry,
    readings: ArrayLike,
    *,
    initial_poses: ArrayLike | None = None,
    tol: float = DEFAULT_FK_TOL,
    max_iter: int = 30,
    raise_on_failure: bool = True,
    singular_condition: float = SINGULAR_CONDITION,
) -> FKResult:
    """Platform poses (N, 6) [m, rad] for actuator readings (N, 6) [m].

    Parameters
    ----------
    readings:
        Actuator readings ``s_i`` [m], one row per pose.
    initial_poses:
        Starting guesses (N, 6) or (6,); default: a second-order expansion
        about the home pose. The solution found is the assembly mode reached
        from that guess.
    tol:
        Leg-length tolerance [m].
    raise_on_failure:
        Raise :class:`ConvergenceError` naming the rows that did not converge,
        or :class:`SingularityError` for rows at a singular pose; otherwise
        return them flagged in the result.
    """
    s = np.asarray(readings, dtype=float)
    if s.ndim == 1:
        s = s[None, :]
    if s.ndim != 2 or s.shape[1] != 6:
        raise InputError(f"readings: expected shape (N, 6), got {np.shape(readings)}")
    if not np.all(np.isfinite(s)):
        bad = np.where(~np.all(np.isfinite(s), axis=1))[0] + 1
        raise InputError(f"readings: non-finite values in rows {bad.tolist()[:10]}")
    n = s.shape[0]
    target = geometry.lengths_from_readings(s)
    if np.any(target <= 0):
        bad = np.where(np.any(target <= 0, axis=1))[0] + 1
        raise InputError(f"readings give a non-positive leg length in rows {bad.tolist()[:10]}")
    q0 = None
    if initial_poses is not None:
        q0 = np.broadcast_to(np.asarray(initial_poses, dtype=float), (n, 6))
    try:
        setup: FastSetup | None = fast_setup(geometry)
    except np.linalg.LinAlgError:
        setup = None  # singular home pose: the plain iteration from home
    if setup is not None:
        X, t, iters, resid, eps = forward_fast(setup, target, q0, tol, max_iter)
        R = np.transpose(X, (2, 1, 0))  # (N, 3, 3) view
        t = t.T
    else:
        start = geometry.home_pose if q0 is None else q0
        start = np.broadcast_to(start, (n, 6))
        R = np.ascontiguousarray(rpy_to_matrix(start[:, 3:]))
        t = np.array(start[:, :3], dtype=float)
        iters = np.zeros(n, dtype=np.int64)
        R, t, resid = _newton(geometry, target, R, t, tol, max_iter, iters)
        eps = np.full(n, np.inf)

    failed = np.where(~(resid <= tol))[0]
    if failed.size:
        # Damped fallback from the home pose, then a plain Newton polish.
        R = np.array(R)
        t = np.array(t)
        Rf = np.ascontiguousarray(rpy_to_matrix(np.broadcast_to(geometry.home_pose[3:], (failed.size, 3))))
        tf = np.tile(geometry.home_pose[:3], (failed.size, 1))
        it_f = np.zeros(failed.size, dtype=np.int64)
        Rf, tf, _ = _newton(geometry, target[failed], Rf, tf, tol, 200, it_f, damping=1e-6)
        Rf, tf, rf = _newton(geometry, target[failed], Rf, tf, tol, max_iter, it_f)
        better = ~(rf >= resid[failed])
        idx = failed[better]
        R[idx], t[idx], resid[idx] = Rf[better], tf[better], rf[better]
        iters[failed] += it_f
        eps[failed] = np.inf

    poses = np.concatenate([t, matrix_to_rpy(R)], axis=1)
    converged = resid <= tol
    # Condition numbers: exact where the certified bound does not clear the pose.
    if setup is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(eps < 1.0, setup.kappa0 * (1.0 + eps) / (1.0 - eps), np.inf)
        check = np.where(~(bound <= singular_condition) | ~converged)[0]
    else:
        check = np.arange(n)
    cond_checked = np.empty(0)
    if check.size:
        cond_checked = map_rows(
            lambda k: jacobian_condition(geometry, _jacobian_from(
                np.ascontiguousarray(R[k]), np.ascontiguousarray(t[k]), geometry)[0]), check)
    if check.size == n:
        full = np.empty(n)
        full[check] = cond_checked
        result = FKResult(poses, converged, iters, resid, full)
    else:
        result = FKResult(poses, converged, iters, resid, geometry=geometry)
    if raise_on_failure:
        cond_of = dict(zip(check.tolist(), cond_checked.tolist(), strict=True))
        singular = np.array([k for k in check.tolist() if cond_of[k] > singular_condition], dtype=int)
        if singular.size:
            rows = (singular + 1).tolist()
            cs = [cond_of[k] for k in singular.tolist()]
            raise SingularityError(
                f"forward kinematics: {singular.size} pose(s) at or near a singularity "
                f"(rows {rows[:10]}{'...' if len(rows) > 10 else ''}; condition numbers "
                f"{[f'{c:.3g}' for c in cs[:10]]} above {singular_condition:.0e})",
                rows=rows,
                condition=cs,
            )
        bad = np.where(~converged)[0]
        if bad.size:
            rows = (bad + 1).tolist()
            raise ConvergenceError(
                f"forward kinematics did not converge for {bad.size} reading row(s) "
                f"{rows[:10]}{'...' if len(rows) > 10 else ''}: leg-length residuals "
                f"{[f'{r:.3g} m' for r in resid[bad][:10]]} above tol {tol:g} m "
                f"(condition numbers {[f'{cond_of[k]:.3g}' for k in bad[:10].tolist()]}); "
                "check that the readings are reachable and within the stroke",
                rows=rows,
            )
    return result
