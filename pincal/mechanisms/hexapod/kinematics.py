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
place of a per-pose SVD for the singularity check (details above
:class:`_FastSetup`). The plain iteration (:func:`_newton`) remains as the
fallback and as the reference the tests compare with.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal.exceptions import ConvergenceError, InputError, SingularityError
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.rotations import matrix_to_rpy, rpy_to_matrix, skew, so3_exp

__all__ = [
    "FKResult",
    "leg_vectors",
    "leg_lengths",
    "inverse_kinematics",
    "leg_jacobian",
    "jacobian_condition",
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
    """(N, 6) leg lengths ``l_i`` [m] at poses (N, 6) [m, rad] (eq. 4)."""
    return np.linalg.norm(leg_vectors(geometry, poses), axis=-1)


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


# --------------------------------------------------------------------------- fast path
#
# The batched forward kinematics works on component-major arrays, the pose
# index last and contiguous: rotations as ``X[j, k, n] = R[k, j]`` (X[j] is
# column j of R), translations ``t[k, n]``, leg quantities ``(6, 3, n)``. Every
# operation is then one numpy call over a contiguous (.., n) block, with no
# per-pose LAPACK call and no einsum over tiny axes. Poses are processed in
# chunks that fit in the L2 cache. Per chunk:
#
# 1. A first guess from home by the second-order Taylor expansion of the
#    forward kinematics at home (the implicit-function derivatives of the leg
#    equations; GEMMs with precomputed coefficients), instead of a plain
#    Newton step from home. It leaves ~1e-3 m of leg error, so that two
#    Newton steps reach 1e-12 m for ~80% of the poses (three for the rest).
# 2. Newton steps with the exact leg Jacobian ``J``. The 6x6 systems are
#    solved by an unrolled LU over the batch, on ``M = J J0^-1`` (J0 the
#    Jacobian at home), which is close to the identity in the workspace:
#    with ``e = |M - I|_F <= 0.45`` every pivot is above 0.18, so no pivoting
#    is needed; other rows keep the LU only if its pivots are not small, else
#    they use LAPACK with pivoting. Rotations are updated by the Cayley map
#    (an exact rotation that agrees with exp to second order, so Newton stays
#    quadratic). Converged poses leave the active set; scratch arrays are
#    reused (no allocation per step).
# 3. Singularity: ``e < 1`` gives ``cond(J) <= cond(J0) (1+e)/(1-e)``, a
#    certified bound that clears (almost) every pose without an SVD; ``e`` at
#    the final pose is bounded by its value at the last iterate plus what the
#    last (tiny) step can change it by, so converged poses need no Jacobian
#    at their final evaluation. Poses not cleared get the exact condition.

_CHUNK = 4096
#: ``|M - I|_F`` up to which the unpivoted LU of ``M = J J0^-1`` is safe: every pivot is
#: then >= (1 - 2e) / (1 - e) > 0.18 and the multipliers stay below ~5.
_SAFE_EPS = 0.45
#: Beyond that, rows whose smallest pivot is below this use LAPACK with pivoting.
_MIN_PIVOT = 1e-2
_STEP_CAP = 0.5


class _FastSetup:
    """Per-geometry constants of the fast forward kinematics."""

    __slots__ = ("a", "b3", "X0", "t0", "l_home", "J0", "P", "PT", "kappa0", "T2", "iu",
                 "_a_max", "_P_norm")

    def __init__(self, geometry: HexapodGeometry) -> None:
        self.a = np.ascontiguousarray(geometry.a_platform, dtype=float)
        self.b3 = np.ascontiguousarray(geometry.b_base, dtype=float)[:, :, None]
        R0 = rpy_to_matrix(geometry.home_pose[3:])
        self.X0 = np.ascontiguousarray(R0.T)
        self.t0 = np.array(geometry.home_pose[:3], dtype=float)
        c = self.a @ R0.T  # R0 a_i
        v = c + self.t0 - geometry.b_base
        lh = np.linalg.norm(v, axis=1)
        u = v / lh[:, None]
        J0 = np.concatenate([u, np.cross(c, u)], axis=1)
        self.l_home = lh
        self.J0 = J0
        self.kappa0 = float(jacobian_condition(geometry, J0[None])[0])
        if not (np.isfinite(self.kappa0) and self.kappa0 < 1e8):
            raise np.linalg.LinAlgError("home pose singular")
        self.P = np.linalg.inv(J0)
        self.PT = np.ascontiguousarray(self.P.T)
        # Second-order Taylor coefficients of the pose x = (dt, dw) in the length change dL:
        # l(x) = l + J0 x + 1/2 x^T H_i x  =>  x = P dL - 1/2 P [x1^T H_i x1]_i,  x1 = P dL.
        B = np.concatenate([np.broadcast_to(np.eye(3), (6, 3, 3)), -skew(c)], axis=2)  # d v_i / d x
        proj = np.eye(3) - u[:, :, None] * u[:, None, :]
        H = np.einsum("iak,iab,ibl->ikl", B, proj, B) / lh[:, None, None]
        uc = u[:, :, None] * c[:, None, :]
        H[:, 3:, 3:] += 0.5 * (uc + uc.transpose(0, 2, 1)) \
            - np.einsum("ij,ij->i", u, c)[:, None, None] * np.eye(3)
        # Constants of the bound on how a step (dt, dw) changes M = J P (eps_margin).
        self._a_max = float(np.max(np.linalg.norm(self.a, axis=1)))
        self._P_norm = float(np.linalg.norm(self.P, 2))
        G = np.einsum("ab,iac,cd->ibd", self.P, H, self.P)
        self.iu = np.triu_indices(6)
        Gf = G[:, self.iu[0], self.iu[1]] * np.where(self.iu[0] == self.iu[1], 1.0, 2.0)
        self.T2 = -0.5 * self.P @ Gf  # (6, 21)

    def eps_margin(self, dt: Array, dw: Array, l_min: Array) -> Array:
        """Upper bound of ``|M(q') - M(q)|_F`` for a step of ``|dt|``, ``|dw|`` to ``q'``.

        Per leg: ``|dv| <= |dt| + th |a|`` (``th <= |dw|`` the rotation angle),
        ``|du| <= 2 |dv| / l`` (``l`` the leg length at ``q'``), and the moment row
        ``c x u`` changes by at most ``th |a| + |a| |du|``; ``M = J P``.
        """
        A = self._a_max
        dv = dt + dw * A
        du = 2.0 * dv / l_min
        per_leg = np.hypot(du, dw * A + A * du)
        return self._P_norm * np.sqrt(6.0) * per_leg


_SETUPS: dict[bytes, _FastSetup] = {}


def _fast_setup(geometry: HexapodGeometry) -> _FastSetup:
    """:class:`_FastSetup` of ``geometry``, cached by the numbers it depends on (an
    iterated calibration, a validation and a report evaluate the same geometries again)."""
    key = b"".join(np.ascontiguousarray(v, dtype=float).tobytes()
                   for v in (geometry.a_platform, geometry.b_base, geometry.home_pose))
    setup = _SETUPS.get(key)
    if setup is None:
        setup = _FastSetup(geometry)
        if len(_SETUPS) >= 32:
            _SETUPS.pop(next(iter(_SETUPS)))
        _SETUPS[key] = setup
    return setup


class _Work:
    """Reusable scratch arrays, by name and shape (no allocation per iteration)."""

    __slots__ = ("_arrays",)

    def __init__(self) -> None:
        self._arrays: dict[str, Array] = {}

    def __call__(self, name: str, *shape: int) -> Array:
        a = self._arrays.get(name)
        if a is None or a.shape != shape:
            a = np.empty(shape)
            self._arrays[name] = a
        return a


def _rotate(X: Array, w: Array, ws: _Work | None = None) -> None:
    """``R <- cay(w) R`` in place, ``X`` (3, 3, n) holding the columns of R, ``w`` (3, n).

    ``cay(w) = I + a ([h]x + [h]x^2)``, ``h = w/2``, ``a = 2 / (1 + |h|^2)``: a rotation
    by ``2 atan(|w|/2)`` about ``w``.
    """
    ws = ws or _Work()
    n = X.shape[2]
    h = np.multiply(w, 0.5, out=ws("h", 3, n))
    hh = np.einsum("in,in->n", h, h, out=ws("hh", n))
    alpha = ws("alpha", n)
    np.add(hh, 1.0, out=alpha)
    np.divide(2.0, alpha, out=alpha)
    h0, h1, h2 = h[0], h[1], h[2]
    X0, X1, X2 = X[:, 0], X[:, 1], X[:, 2]
    hd = ws("hd", 3, n)  # h . column_j
    tmp = ws("tmp3", 3, n)
    np.multiply(h0, X0, out=hd)
    np.multiply(h1, X1, out=tmp)
    hd += tmp
    np.multiply(h2, X2, out=tmp)
    hd += tmp
    D = ws("D", 3, 3, n)
    for k, (ha, Xa, hb, Xb) in enumerate(((h1, X2, h2, X1), (h2, X0, h0, X2), (h0, X1, h1, X0))):
        Dk = D[:, k]
        np.multiply(ha, Xa, out=Dk)
        np.multiply(hb, Xb, out=tmp)
        Dk -= tmp
        np.multiply(h[k], hd, out=tmp)
        Dk += tmp
    np.multiply(hh, X, out=ws("tmp9", 3, 3, n))
    D -= ws("tmp9", 3, 3, n)
    D *= alpha
    X += D


def _lu_solve(M: Array, g: Array, ws: _Work | None = None) -> tuple[Array, Array]:
    """Solve ``M y = g`` for a batch ``M`` (6, 6, n), ``g`` (6, n) by unpivoted LU.

    Overwrites ``M`` and ``g``; returns ``y`` and the smallest pivot magnitude per row.
    Safe when ``|M - I| < 1/2`` (pivots >= (1 - 2e)/(1 - e)); the caller checks.
    """
    ws = ws or _Work()
    n = g.shape[1]
    T = ws("lu_T", 5, 5, n)
    L = ws("lu_L", 5, n)
    t1 = ws("lu_t1", 5, n)
    minpiv = np.abs(M[0, 0], out=ws("lu_minpiv", n))
    for k in range(5):
        r = 5 - k
        Lk = np.divide(M[k + 1:, k], M[k, k], out=L[:r])
        Tk = np.multiply(Lk[:, None], M[k, None, k + 1:], out=T[:r, :r])
        M[k + 1:, k + 1:] -= Tk
        np.multiply(Lk, g[k], out=t1[:r])
        g[k + 1:] -= t1[:r]
        np.minimum(minpiv, np.abs(M[k + 1, k + 1], out=t1[0]), out=minpiv)
    y = ws("lu_y", 6, n)
    np.divide(g[5], M[5, 5], out=y[5])
    acc = ws("lu_acc", n)
    for k in range(4, -1, -1):
        np.einsum("jn,jn->n", M[k, k + 1:], y[k + 1:], out=acc)
        np.subtract(g[k], acc, out=acc)
        np.divide(acc, M[k, k], out=y[k])
    return y, minpiv


def _fast_chunk(
    S: _FastSetup,
    target: Array,
    X: Array,
    t: Array,
    tol: float,
    max_iter: int,
    iters: NDArray[np.int64],
    resid: Array,
    eps: Array,
    ws: _Work | None = None,
) -> None:
    """Newton on one chunk; ``X``, ``t`` (C-contiguous), ``iters``, ``resid``, ``eps``
    updated in place.

    ``eps`` receives an upper bound of ``|J J0^-1 - I|_F`` at the final pose (inf if
    none is known): the value at the last Newton iterate plus what the last step can
    change it by (:meth:`_FastSetup.eps_margin`), so that converged poses need no
    Jacobian at their final evaluation. ``ws`` holds scratch arrays of the chunk's
    size (reused across chunks).
    """
    ws = ws or _Work()
    m0 = target.shape[1]
    # Work on X, t in place. While every pose is active the arrays are used whole; once
    # some have converged, the rest are gathered (few: Newton converges together), stepped
    # and scattered back.
    act: NDArray[np.int64] | None = None
    e_prev = np.full(m0, np.inf)  # |M - I|_F at the previous iterate
    dt_n = np.zeros(m0)  # |dt| and |dw| of the last step
    dw_n = np.zeros(m0)
    a, b3, PT, P = S.a, S.b3, S.PT, S.P
    for it in range(max_iter + 1):
        if act is None:
            Xa, ta, tg = X, t, target
        else:
            Xa, ta, tg = X[:, :, act], t[:, act], target[:, act]
        n = tg.shape[1]
        sel = slice(None) if act is None else act
        # Legs: v_i = R a_i + t - b_i, lengths, residuals.
        aR = np.dot(a, Xa.reshape(3, 3 * n), out=ws("aR", 6, 3 * n)).reshape(6, 3, n)
        v = np.add(aR, ta, out=ws("v", 6, 3, n))
        v -= b3
        lengths = np.einsum("ikn,ikn->in", v, v, out=ws("l", 6, n))
        np.sqrt(lengths, out=lengths)
        f = np.subtract(lengths, tg, out=ws("f", 6, n))
        t6 = ws("t6", 6, n)
        err = np.max(np.abs(f, out=t6), axis=0)
        resid[sel] = err
        done = err <= tol
        leave = done | ~np.isfinite(err)  # broken rows leave for the damped fallback
        if it == max_iter:
            leave[:] = True
        if np.any(done):
            idx = np.nonzero(done)[0] if act is None else act[done]
            eps[idx] = e_prev[idx] + S.eps_margin(dt_n[idx], dw_n[idx],
                                                  np.min(lengths[:, done], axis=0))
        if np.all(leave):
            return
        if np.any(leave):
            keep = ~leave
            act = np.nonzero(keep)[0] if act is None else act[keep]
            Xa, ta = np.ascontiguousarray(Xa[:, :, keep]), np.ascontiguousarray(ta[:, keep])
            aR, v, lengths, f = aR[:, :, keep], v[:, :, keep], lengths[:, keep], f[:, keep]
            n = act.size
            sel = act
            ws = _Work()  # the active set shrank: scratch arrays of the new size
            t6 = ws("t6", 6, n)
        # The leg Jacobian J = [u_i, (R a_i) x u_i] and M = J J0^-1, e = |M - I|_F.
        J = ws("J", 6, 6, n)
        u = np.divide(v, lengths[:, None], out=J[:, :3])
        for k, (p, q) in enumerate(((1, 2), (2, 0), (0, 1))):
            Jk = np.multiply(aR[:, p], u[:, q], out=J[:, 3 + k])
            Jk -= np.multiply(aR[:, q], u[:, p], out=t6)
        M = np.matmul(PT, J, out=ws("M", 6, 6, n))  # M[i] = J[i] @ P
        e2 = np.einsum("ijn,ijn->n", M, M)
        e2 -= 2.0 * np.einsum("iin->n", M)
        e2 += 6.0
        e = np.sqrt(np.maximum(e2, 0.0, out=e2), out=e2)
        e_prev[sel] = e
        g = np.negative(f, out=ws("g", 6, n))
        y, minpiv = _lu_solve(M, g, ws)
        ok = ((e <= _SAFE_EPS) | (minpiv >= _MIN_PIVOT)) & np.all(np.isfinite(y), axis=0)
        if not np.all(ok):
            bad = ~ok
            Jb = np.moveaxis(J[:, :, bad], 2, 0)
            fb = f[:, bad].T[..., None]
            try:
                sb = -np.linalg.solve(Jb, fb)[..., 0]
            except np.linalg.LinAlgError:
                sb = -(np.linalg.pinv(Jb) @ fb)[..., 0]
            y[:, bad] = S.J0 @ sb.T
        step = np.dot(P, y, out=ws("step", 6, n))
        dtn = np.sqrt(np.einsum("in,in->n", step[:3], step[:3]))
        dwn = np.sqrt(np.einsum("in,in->n", step[3:], step[3:]))
        big = dtn * dtn + dwn * dwn > _STEP_CAP**2
        if np.any(big):
            scale = _STEP_CAP / np.hypot(dtn[big], dwn[big])
            step[:, big] *= scale
            dtn[big] *= scale
            dwn[big] *= scale
        dt_n[sel] = dtn
        dw_n[sel] = dwn
        ta += step[:3]
        _rotate(Xa, step[3:], ws)
        if act is not None:
            X[:, :, act] = Xa
            t[:, act] = ta
        iters[sel] += 1


def _first_guess(S: _FastSetup, target: Array, X: Array, t: Array, ws: _Work) -> None:
    """Poses from home by the second-order expansion of forward kinematics, into X, t."""
    n = target.shape[1]
    dL = np.subtract(target, S.l_home[:, None], out=ws("dL", 6, n))
    x1 = np.dot(S.P, dL, out=ws("x1", 6, n))
    mono = np.multiply(dL[S.iu[0]], dL[S.iu[1]], out=ws("mono", 21, n))
    x2 = np.dot(S.T2, mono, out=ws("x2", 6, n))
    # Keep the quadratic term only where the expansion is in its range.
    n1 = np.einsum("in,in->n", x1, x1)
    n2 = np.einsum("in,in->n", x2, x2)
    x2 *= n2 <= 0.0625 * n1
    x = np.add(x1, x2, out=x1)
    norm = np.sqrt(np.einsum("in,in->n", x, x))
    big = norm > _STEP_CAP
    if np.any(big):
        x[:, big] *= _STEP_CAP / norm[big]
    X[...] = S.X0[:, :, None]
    _rotate(X, x[3:], ws)
    np.add(S.t0[:, None], x[:3], out=t)


def _forward_fast(
    S: _FastSetup, target: Array, q0: Array | None, tol: float, max_iter: int
) -> tuple[Array, Array, NDArray[np.int64], Array, Array]:
    """``(X (3,3,N), t (3,N), iterations, residual, eps)`` of the fast iteration."""
    n = target.shape[0]
    X = np.empty((3, 3, n))
    t = np.empty((3, n))
    iters = np.zeros(n, dtype=np.int64)
    resid = np.full(n, np.inf)
    eps = np.full(n, np.inf)
    ws = _Work()  # scratch arrays shared by the chunks (same shapes: no reallocation)
    for lo in range(0, n, _CHUNK):
        hi = min(n, lo + _CHUNK)
        m = hi - lo
        tg = ws("target", 6, m)
        np.copyto(tg, target[lo:hi].T)
        Xc, tc = ws("X", 3, 3, m), ws("t", 3, m)
        if q0 is None:
            _first_guess(S, tg, Xc, tc, ws)
            iters[lo:hi] = 1
            budget = max_iter - 1
        else:
            np.copyto(Xc, np.transpose(rpy_to_matrix(q0[lo:hi, 3:]), (2, 1, 0)))
            np.copyto(tc, q0[lo:hi, :3].T)
            budget = max_iter
        _fast_chunk(S, tg, Xc, tc, tol, budget, iters[lo:hi], resid[lo:hi], eps[lo:hi], ws)
        X[:, :, lo:hi] = Xc
        t[:, lo:hi] = tc
    return X, t, iters, resid, eps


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
        setup: _FastSetup | None = _fast_setup(geometry)
    except np.linalg.LinAlgError:
        setup = None  # singular home pose: the plain iteration from home
    if setup is not None:
        X, t, iters, resid, eps = _forward_fast(setup, target, q0, tol, max_iter)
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
        Jc, _ = _jacobian_from(np.ascontiguousarray(R[check]), np.ascontiguousarray(t[check]), geometry)
        cond_checked = jacobian_condition(geometry, Jc)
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
