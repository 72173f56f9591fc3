"""The fast path of the hexapod's batched forward kinematics.

:func:`pincal.mechanisms.hexapod.kinematics.forward_kinematics` calls
:func:`forward_fast` with the per-geometry constants of :func:`fast_setup`
and falls back to its plain Newton iteration where this path does not
converge; the tests compare the two.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.rotations import rpy_to_matrix, skew

__all__ = ["FastSetup", "fast_setup", "forward_fast"]

Array = NDArray[np.float64]


def _scaled_condition(geometry: HexapodGeometry, J: Array) -> float:
    """Condition number of one leg Jacobian with the angular columns divided by the
    platform radius (as :func:`~pincal.mechanisms.hexapod.kinematics.jacobian_condition`)."""
    scale = np.ones(6)
    scale[3:] = 1.0 / geometry.characteristic_length()
    s = np.linalg.svd(J * scale, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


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


class FastSetup:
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
        self.kappa0 = _scaled_condition(geometry, J0)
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


_SETUPS: dict[bytes, FastSetup] = {}


def fast_setup(geometry: HexapodGeometry) -> FastSetup:
    """:class:`FastSetup` of ``geometry``, cached by the numbers it depends on (an
    iterated calibration, a validation and a report evaluate the same geometries again)."""
    key = b"".join(np.ascontiguousarray(v, dtype=float).tobytes()
                   for v in (geometry.a_platform, geometry.b_base, geometry.home_pose))
    setup = _SETUPS.get(key)
    if setup is None:
        setup = FastSetup(geometry)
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
    S: FastSetup,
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
    change it by (:meth:`FastSetup.eps_margin`), so that converged poses need no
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


def _first_guess(S: FastSetup, target: Array, X: Array, t: Array, ws: _Work) -> None:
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


def forward_fast(
    S: FastSetup, target: Array, q0: Array | None, tol: float, max_iter: int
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
