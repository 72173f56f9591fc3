"""Second-order Taylor forms: affine forms that keep their quadratic terms.

An :class:`~pincal.certificate.intervals.Affine` form ``c + Σ_j a_j ε_j + e ε*``
puts every second-order term of a computation into its independent error ``e``,
with the crude bound ``rad(x) rad(y)`` for a product. Over a box, those terms
cancel in the exact result but add up in ``e``: enclosing the second derivatives
of the hexapod's pose-error map over a cell of the branch and bound, the error
part was measured at 6-8 times the true spread of the derivative (its inverse leg
Jacobian multiplies it).

:class:`Quadratic` is ``x = c + Σ_j a_j ε_j + Σ_{i<=j} q_ij ε_i ε_j + e ε*`` with
the box's symbols ``ε_j ∈ [−1, 1]`` (``q_j = q0_j + h_j ε_j``): products keep the
product of the linear parts as signed quadratic terms, and only third- and
fourth-order terms (and rounding) go into ``e``. Smooth functions use their
second-order expansion at the centre with a bound of the third derivative over the
range. Sound for the same reasons as the affine forms (every operation returns a
form containing the exact result for every value of the symbols), and with the
same rounding allowance (module :mod:`~pincal.certificate.intervals`), plus, for
products, ``2 ROUND`` times the product of the operands' magnitudes (which covers
the rounding of coefficients that cancel), and sums of magnitudes rounded up for
their own summation.

The quadratic part's range: ``q_jj ε_j² ∈ [min(0, q_jj), max(0, q_jj)]`` and
``|q_ij ε_i ε_j| <= |q_ij|`` for ``i < j``, which :meth:`Quadratic.to_interval`
uses; inside products its magnitude ``Σ |q_ij|`` is used.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal.certificate.intervals import ROUND, Interval, _FormArithmetic, _up, column_scales

_EPS = float(np.finfo(float).eps)  # twice the unit roundoff


def _summed(x: Array, k: int) -> Array:
    """A sum of ``k`` non-negative floating-point terms, rounded up for the rounding of the
    summation itself (at most ``(k − 1) u`` relative)."""
    return x * (1.0 + (k + 1) * _EPS)

__all__ = ["Quadratic", "quadratic_matmul", "quadratic_inverse", "sum_of_products"]

Array = NDArray[np.float64]


@lru_cache(maxsize=8)
def _pairs(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
    """Index pairs ``i <= j`` of ``n`` symbols (packed order) and which are diagonal."""
    i, j = np.triu_indices(n)
    return i, j, i == j


def _align(x: Array, ndim: int) -> Array:
    """Coefficients ``(k,) + s`` with singleton axes after the leading one, so that they
    broadcast like a value of ``ndim`` axes."""
    extra = ndim - (x.ndim - 1)
    return x.reshape((x.shape[0],) + (1,) * extra + x.shape[1:]) if extra > 0 else x


def _lead(x: Array, k: int, shape: tuple[int, ...]) -> Array:
    """Coefficients ``(k,) + s`` broadcast to ``(k,) + shape`` (new axes after the
    leading one, as for the value's own broadcasting)."""
    extra = len(shape) - (x.ndim - 1)
    if extra > 0:
        x = x.reshape((x.shape[0],) + (1,) * extra + x.shape[1:])
    return np.broadcast_to(x, (x.shape[0],) + tuple(shape))


class Quadratic(_FormArithmetic):
    """Second-order forms ``c + Σ a_j ε_j + Σ_{i<=j} q_ij ε_i ε_j + e ε*`` (module
    docstring); ``a`` has the symbols on its leading axis (``(n,) + shape``), ``q`` the
    ``n (n + 1) / 2`` pairs ``i <= j`` (numpy's ``triu_indices`` order)."""

    __slots__ = ("c", "a", "q", "e", "const", "_lin", "_qmag")
    __array_priority__ = 40.0

    def __init__(self, c: ArrayLike, a: ArrayLike, q: ArrayLike, e: ArrayLike,
                 const: bool = False) -> None:
        self.c = np.asarray(c, dtype=float)
        shape = self.c.shape
        self.a = _lead(np.asarray(a, dtype=float), np.shape(a)[0], shape)
        self.q = _lead(np.asarray(q, dtype=float), np.shape(q)[0], shape)
        self.e = np.broadcast_to(np.asarray(e, dtype=float), shape)
        self.const = const  # a and q are zero (an interval): cheaper arithmetic
        self._lin: Array | None = None
        self._qmag: Array | None = None

    # -- construction
    @classmethod
    def variable(cls, c: ArrayLike, h: ArrayLike, j: int, n: int) -> Quadratic:
        """``c + h ε_j``."""
        c = np.asarray(c, dtype=float)
        a = np.zeros((n,) + c.shape)
        a[j] = np.broadcast_to(np.asarray(h, dtype=float), c.shape)
        return cls(c, a, np.zeros((n * (n + 1) // 2,) + c.shape), np.zeros(c.shape))

    def constant_like(self, x: ArrayLike) -> Quadratic:
        x = np.asarray(x, dtype=float)
        return Quadratic(x, np.zeros((self.n,) + (1,) * x.ndim),
                         np.zeros((self.q.shape[0],) + (1,) * x.ndim), np.zeros(x.shape),
                         const=True)

    def _coerce(self, other: object) -> Quadratic | None:
        if isinstance(other, Quadratic):
            return other
        if isinstance(other, Interval):
            nd = other.m.ndim
            return Quadratic(other.m, np.zeros((self.n,) + (1,) * nd),
                             np.zeros((self.q.shape[0],) + (1,) * nd), other.r, const=True)
        return None

    # -- views
    @property
    def lin(self) -> Array:
        """``Σ |a_j|``: the linear part's largest magnitude."""
        if self._lin is None:
            self._lin = (np.zeros(self.c.shape) if self.const
                         else _summed(np.abs(self.a).sum(axis=0), self.n))
        return self._lin

    @property
    def qmag(self) -> Array:
        """``Σ |q_ij|``: the quadratic part's largest magnitude."""
        if self._qmag is None:
            self._qmag = (np.zeros(self.c.shape) if self.const
                          else _summed(np.abs(self.q).sum(axis=0), self.q.shape[0]))
        return self._qmag

    @property
    def rad(self) -> Array:
        """The largest deviation from ``c`` (for products and smooth functions)."""
        return self.lin + self.qmag + self.e

    def to_interval(self) -> Interval:
        """The range, with the diagonal quadratic terms centred (``ε² ∈ [0, 1]``)."""
        _, _, diag = _pairs(self.n)
        qd = self.q[diag]
        half = 0.5 * np.abs(qd).sum(axis=0)
        centre = self.c + 0.5 * qd.sum(axis=0)
        r = (self.lin + _summed(half, self.n)
             + _summed(np.abs(self.q[~diag]).sum(axis=0), self.q.shape[0]) + self.e)
        # the centre's sum of n + 1 terms: its rounding is at most (n + 1) u of their sizes
        return Interval(centre, _summed(_up(r + ROUND * (np.abs(centre) + np.abs(self.c))
                                            + (self.n + 1) * _EPS * (np.abs(self.c) + half)), 4))

    def _round(self, c: Array, a: Array, q: Array, e: Array) -> Quadratic:
        out = Quadratic(c, a, q, e)
        out.e = _up(e + ROUND * (np.abs(c) + out.lin + out.qmag))
        return out

    def _shifted(self, c: Array, e: Array) -> Quadratic:
        """The same linear and quadratic parts (exactly) with a new centre ``c`` and error
        ``e`` (the rounding of ``c`` is added)."""
        s = c.shape
        out = Quadratic(c, _lead(self.a, self.n, s), _lead(self.q, self.q.shape[0], s),
                        _up(e + ROUND * np.abs(c)), const=self.const)
        if self._lin is not None and self._lin.shape == s:
            out._lin, out._qmag = self._lin, self._qmag
        return out

    def _scaled(self, w: Array, we: Array) -> Quadratic:
        """``self · [w − we, w + we]`` (an interval factor, elementwise)."""
        nd = max(self.c.ndim, w.ndim)
        c = self.c * w
        r = self.rad
        e = (self.e * np.abs(w) + (np.abs(self.c) + r) * we
             + 2.0 * ROUND * (np.abs(self.c) + r) * (np.abs(w) + we))
        return Quadratic(c, _align(self.a, nd) * w, _align(self.q, nd) * w, _up(e),
                         const=self.const)

    def __getitem__(self, key: object) -> Quadratic:
        k = key if isinstance(key, tuple) else (key,)
        # basic indexing only: advanced indices would move axes before the symbols'
        assert all(isinstance(x, (int, slice, type(Ellipsis))) or x is None for x in k), \
            "index Taylor forms with integers, slices and ... only"
        lead = (slice(None),) + k
        return Quadratic(self.c[key], self.a[lead], self.q[lead], self.e[key])

    def swapaxes(self, i: int, j: int) -> Quadratic:
        assert i < 0 and j < 0, "use negative axes with Taylor forms"
        return Quadratic(np.swapaxes(self.c, i, j), np.swapaxes(self.a, i, j),
                         np.swapaxes(self.q, i, j), np.swapaxes(self.e, i, j))

    def expand(self, axis: int) -> Quadratic:
        assert axis < 0, "use negative axes with Taylor forms"
        return Quadratic(np.expand_dims(self.c, axis), np.expand_dims(self.a, axis),
                         np.expand_dims(self.q, axis), np.expand_dims(self.e, axis))

    def reshape(self, *shape: int) -> Quadratic:
        return Quadratic(self.c.reshape(*shape), self.a.reshape((self.n,) + shape),
                         self.q.reshape((self.q.shape[0],) + shape), self.e.reshape(*shape))

    @staticmethod
    def stack(parts: Sequence[Quadratic], axis: int = -1) -> Quadratic:
        assert axis < 0, "use negative axes with Taylor forms"
        shape = np.broadcast_shapes(*[p.shape for p in parts])
        n, npq = parts[0].n, parts[0].q.shape[0]
        return Quadratic(np.stack([np.broadcast_to(p.c, shape) for p in parts], axis=axis),
                         np.stack([_lead(p.a, n, shape) for p in parts], axis=axis),
                         np.stack([_lead(p.q, npq, shape) for p in parts], axis=axis),
                         np.stack([np.broadcast_to(p.e, shape) for p in parts], axis=axis))

    # -- arithmetic
    def __neg__(self) -> Quadratic:
        out = Quadratic(-self.c, -self.a, -self.q, self.e, const=self.const)
        out._lin, out._qmag = self._lin, self._qmag
        return out

    def __add__(self, other: object) -> Quadratic:
        o = self._coerce(other)
        if o is None:
            c = self.c + np.asarray(other, dtype=float)
            return self._shifted(c, np.broadcast_to(self.e, c.shape))
        if o.const or self.const:
            x, y = (self, o) if o.const else (o, self)
            c = x.c + y.c
            return x._shifted(c, np.broadcast_to(x.e + y.e, c.shape))
        c = self.c + o.c
        s = c.shape
        return self._round(c, _lead(self.a, self.n, s) + _lead(o.a, o.n, s),
                           _lead(self.q, self.q.shape[0], s) + _lead(o.q, o.q.shape[0], s),
                           self.e + o.e)

    __radd__ = __add__

    def __mul__(self, other: object) -> Quadratic:
        o = self._coerce(other)
        if o is None:
            w = np.asarray(other, dtype=float)
            return self._scaled(w, np.zeros(w.shape))
        if o.const:
            return self._scaled(o.c, o.e)
        if self.const:
            return o._scaled(self.c, self.e)
        return sum_of_products([(self, o, 1.0)])

    __rmul__ = __mul__

    def _smooth(self, f0: Array, f1: Array, f2: Array, f3max: Array) -> Quadratic:
        """``f(x)`` from ``f, f', f''`` at ``c`` and ``|f'''| <= f3max`` over the range:
        ``f0 + f1 (x − c) + ½ f2 (x − c)² + R``, ``|R| <= f3max rad³ / 6``, with
        ``x − c = l + q + ξ`` and ``(x − c)² = l² + 2 l (q + ξ) + (q + ξ)²``."""
        L, Qm, r = self.lin, self.qmag, self.rad
        I, J, diag = _pairs(self.n)
        quad = self.a[I] * self.a[J] * 2.0
        quad[diag] *= 0.5
        a = self.a * f1
        q = self.q * f1 + 0.5 * f2 * quad
        tail = Qm + self.e
        e = (np.abs(f1) * self.e + 0.5 * np.abs(f2) * (2.0 * L * tail + tail * tail)
             + f3max * r ** 3 / 6.0 + ROUND * (np.abs(f1) * r + np.abs(f2) * r * r))
        return self._round(f0, a, q, e)

    def recip(self) -> Quadratic:
        mig = np.abs(self.c) - self.rad
        if np.any(~(mig > 0)):
            raise ValueError("reciprocal of a Taylor form whose range contains 0")
        ic = 1.0 / self.c
        return self._smooth(ic, -ic * ic, 2.0 * ic ** 3, 6.0 / mig ** 4)

    def sqrt(self) -> Quadratic:
        lo = self.c - self.rad
        if np.any(~(lo > 0)):
            raise ValueError("square root of a Taylor form reaching 0")
        s = np.sqrt(self.c)
        return self._smooth(s, 0.5 / s, -0.25 / (s * self.c), 0.375 * lo ** -2.5)

    def sin(self) -> Quadratic:
        s, co = np.sin(self.c), np.cos(self.c)
        out = self._smooth(s, co, -s, np.minimum(1.0, np.abs(co) + self.rad))
        return out._widened(ROUND * (np.abs(s) + np.abs(co) * self.rad))

    def cos(self) -> Quadratic:
        s, co = np.sin(self.c), np.cos(self.c)
        out = self._smooth(co, -s, -co, np.minimum(1.0, np.abs(s) + self.rad))
        return out._widened(ROUND * (np.abs(co) + np.abs(s) * self.rad))

    def _widened(self, extra: Array) -> Quadratic:
        """The same form with ``extra`` more error (NumPy's sin and cos are faithful to a
        few units in the last place, not correctly rounded: the allowance of
        :class:`~pincal.certificate.intervals.Interval`'s sin and cos)."""
        out = Quadratic(self.c, self.a, self.q, _up(self.e + extra), const=self.const)
        out._lin, out._qmag = self._lin, self._qmag
        return out

    def sum(self, axis: int) -> Quadratic:
        assert axis < 0, "use negative axes with Taylor forms"
        k = self.c.shape[axis]
        mag = np.abs(self.c) + self.lin + self.qmag + self.e
        return self._round(self.c.sum(axis=axis), self.a.sum(axis=axis), self.q.sum(axis=axis),
                           _summed(self.e.sum(axis=axis), k) + k * ROUND * mag.sum(axis=axis))

    # -- linear algebra (dispatched to by intervals.matmul and intervals.jet_inverse)
    @staticmethod
    def _matmul(A: object, B: object) -> Quadratic:
        return quadratic_matmul(A, B)  # type: ignore[arg-type]

    def _inverse(self) -> tuple[Quadratic, NDArray[np.bool_]]:
        return quadratic_inverse(self)


def quadratic_matmul(A: Quadratic | Array, B: Quadratic | Array) -> Quadratic:
    """Batched ``A @ B`` (last two axes) of Taylor forms (or a float matrix and a form):
    the products of the linear parts become quadratic terms; the rest, as for the
    elementwise product, summed over the inner index."""
    if not isinstance(B, Quadratic):
        if isinstance(A, Quadratic) and not A.const:
            return _const_matmul(B, A, left=False)
        B = A.constant_like(B)  # type: ignore[union-attr]  # both constant
    if not isinstance(A, Quadratic) or A.const:
        return _const_matmul(A, B, left=True)  # type: ignore[arg-type]
    if B.const:
        return _const_matmul(B, A, left=False)
    k = A.c.shape[-1]
    c = A.c @ B.c
    batch = c.shape[:-2]
    n = A.n
    I, J, diag = _pairs(n)
    Aa, Ba = _lead(A.a, n, batch + A.c.shape[-2:]), _lead(B.a, n, batch + B.c.shape[-2:])
    Aq = _lead(A.q, len(I), batch + A.c.shape[-2:])
    Bq = _lead(B.q, len(I), batch + B.c.shape[-2:])
    a = A.c @ Ba + Aa @ B.c
    quad = Aa[I] @ Ba[J]
    quad += Aa[J] @ Ba[I]
    quad[diag] *= 0.5
    q = A.c @ Bq + Aq @ B.c + quad
    LA, LB = A.lin, B.lin
    rA, rB = LA + A.qmag + A.e, LB + B.qmag + B.e
    absA, absB = np.abs(A.c), np.abs(B.c)
    e = absA @ B.e + A.e @ absB + rA @ rB - LA @ LB
    # the last term covers the rounding of every coefficient (each is at most that large)
    e = np.maximum(e, 0.0) + (k + 3) * ROUND * ((absA + rA) @ (absB + rB))
    return Quadratic(c, a, q, _up(e))


def sum_of_products(terms: Sequence[tuple[Quadratic, Quadratic, float]]) -> Quadratic:
    """``Σ w x y`` over ``(x, y, w)`` (elementwise products of Taylor forms, ``w`` a float),
    formed in one pass: the same bound as summing the products one by one, without the
    intermediate forms (the hexapod's curvature is three such products of large arrays).
    The products keep ``x``'s and ``y``'s linear parts' product as quadratic terms; the
    rest, ``(l+q+ξ)(l'+q'+ξ') − l l'``, is at most ``rad rad' − lin lin'``."""
    c = sum(w * x.c * y.c for x, y, w in terms)
    nd = c.ndim
    I, J, diag = _pairs(terms[0][0].n)
    a = q = quad = e = rnd = None
    for x, y, w in terms:  # (the first term's arrays are the accumulators)
        xa, ya = _align(x.a, nd), _align(y.a, nd)
        wxa = xa if w == 1.0 else w * xa
        wya = ya if w == 1.0 else w * ya
        ta = wxa * y.c
        ta += wya * x.c
        tquad = wxa[I] * ya[J]
        tquad += wxa[J] * ya[I]
        tq = _align(x.q, nd) * (w * y.c)
        tq += _align(y.q, nd) * (w * x.c)
        rx, ry = x.rad, y.rad
        te = abs(w) * (np.abs(x.c) * y.e + np.abs(y.c) * x.e + rx * ry - x.lin * y.lin)
        trnd = abs(w) * (np.abs(x.c) + rx) * (np.abs(y.c) + ry)
        if a is None:
            a, q, quad, e, rnd = ta, tq, tquad, te, trnd
        else:
            a += ta
            q += tq
            quad += tquad
            e += te
            rnd += trnd
    quad[diag] *= 0.5  # x_i y_i was counted twice on the diagonal
    q += quad
    # every coefficient is a sum of at most 4 products per term, and the terms' products
    # together are at most ``rnd``: rounded by at most (4 T + 1) u rnd <= 2 T ROUND rnd
    return Quadratic(c, a, q, _up(np.maximum(e, 0.0) + 2 * len(terms) * ROUND * rnd))


def _const_matmul(K: Quadratic | Array, X: Quadratic, *, left: bool) -> Quadratic:
    """``K @ X`` (``left``) or ``X @ K`` for a constant ``K`` (a float matrix, or an
    interval one as a constant form): the coefficients are mapped linearly."""
    if isinstance(K, Quadratic):
        Kc, Ke = K.c, K.e
    else:
        Kc = np.asarray(K, dtype=float)
        Ke = np.zeros(Kc.shape)
    absK = np.abs(Kc)
    rX = X.rad
    k = Kc.shape[-1] if left else Kc.shape[-2]
    if left:
        c = Kc @ X.c
        nd = c.ndim
        a, q = Kc @ _align(X.a, nd), Kc @ _align(X.q, nd)
        e = absK @ X.e + Ke @ (np.abs(X.c) + rX) + (k + 3) * ROUND * ((absK + Ke) @ (np.abs(X.c) + rX))
    else:
        c = X.c @ Kc
        nd = c.ndim
        a, q = _align(X.a, nd) @ Kc, _align(X.q, nd) @ Kc
        e = X.e @ absK + (np.abs(X.c) + rX) @ Ke + (k + 3) * ROUND * ((np.abs(X.c) + rX) @ (absK + Ke))
    return Quadratic(c, a, q, _up(e), const=X.const)


def quadratic_inverse(A: Quadratic) -> tuple[Quadratic, NDArray[np.bool_]]:
    """Taylor form of ``A⁻¹`` (batched square matrices) and which are proven
    invertible: ``C = mid(A)⁻¹``, ``E = C A − I``, ``A⁻¹ = (I + E)⁻¹ C = C − E C + E² C
    − E³ (I + E)⁻¹ C`` with ``|E³ (I + E)⁻¹| <= Σ_{n>=3} Fⁿ <= F³ + F⁴ + F⁵ + (F⁵ 𝟙) φ/(1 − φ) 𝟙ᵀ``,
    ``F = mag(E)``, ``φ = ‖F‖∞ < 1``; on the column-equilibrated matrix
    (:func:`~pincal.certificate.intervals.column_scales`), as the affine inverse."""
    s = column_scales(A.c)
    cs, rs = s[..., None, :], s[..., :, None]
    n = A.c.shape[-1]
    As = Quadratic(A.c / cs, A.a / cs, A.q / cs, A.e / cs)
    with np.errstate(all="ignore"):
        try:
            C = np.linalg.inv(As.c)
        except np.linalg.LinAlgError:
            C = np.full(As.c.shape, np.nan)
            flat, Cf = As.c.reshape(-1, n, n), C.reshape(-1, n, n)
            for i in range(flat.shape[0]):
                try:
                    Cf[i] = np.linalg.inv(flat[i])
                except np.linalg.LinAlgError:
                    pass
        E = quadratic_matmul(C, As) - np.eye(n)
        F = _up(np.abs(E.c) + E.rad)
        phi = _summed(F.sum(axis=-1), n).max(axis=-1)
        ok = np.isfinite(phi) & (phi < 1.0)
        sf = np.where(ok, phi, 0.5)[..., None, None]
        # Σ_{n>=3} Fⁿ = F³ + F⁴ + F⁵ + Σ_{m>=1} F⁵ Fᵐ, the last at most (F⁵ 𝟙) φ/(1 − φ) 𝟙ᵀ
        # (every entry of Fᵐ is at most φᵐ); three explicit terms, since the geometric
        # tail spreads each row's sum over all its columns
        F3 = F @ F @ F
        F4 = F3 @ F
        F5 = F4 @ F
        B3 = F3 + F4 + F5 + F5.sum(axis=-1, keepdims=True) * (sf / (1.0 - sf))
        E2 = quadratic_matmul(E, E)
        G = quadratic_matmul(E2, C) - quadratic_matmul(E, C) + C
        G = Quadratic(G.c, G.a, G.q, _up(G.e + (B3 @ np.abs(C)) * (1 + (n + 2) * ROUND)))
    bad = ~ok
    if np.any(bad):
        m = bad[..., None, None]
        G = Quadratic(np.where(m, np.nan, G.c), np.where(m, np.nan, G.a),
                      np.where(m, np.nan, G.q), np.where(m, np.nan, G.e))
    return Quadratic(G.c / rs, G.a / rs, G.q / rs, G.e / rs), ok
