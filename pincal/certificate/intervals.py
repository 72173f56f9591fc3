"""Interval arithmetic (midpoint-radius, outward rounded) and second-order univariate jets.

What the branch-and-bound certificate needs from a mechanism is a rigorous
enclosure of the second derivatives of its pose-error map over a cell of the
workspace (:mod:`pincal.certificate.branch_bound`). A mechanism computes it by
evaluating its own formulas with these types:

:class:`Interval`
    An array of intervals ``[m - r, m + r]`` (midpoint ``m``, radius ``r >= 0``).
    Every operation returns an interval that contains the exact result for every
    choice of the operands in theirs. Rounding: the floating-point midpoint of a
    result differs from the exact one by at most a few units in the last place;
    each operation adds ``4 u |m| + tiny`` to the radius (``u`` the unit
    roundoff; ``2 k u`` times the magnitudes for sums of ``k`` products), and
    radii are rounded up by a relative ``4 u``. ``sin`` and ``cos`` add the same
    allowance for NumPy's (faithfully rounded, not correctly rounded) functions.
    This is the midpoint-radius arithmetic of Rump (BIT 39, 1999) in its simple
    form, without directed rounding modes: sound, slightly wider.

:class:`Jet`
    A value with its first and second derivative along one direction, each an
    :class:`Interval`: ``(f, f', f'')``. Evaluated with interval inputs it encloses
    the derivatives of a function over a whole box (the direction's coordinate
    has derivative 1, the others 0), which is what a Taylor or interpolation
    bound needs; evaluated at a point it gives them there.

:func:`inverse`
    An enclosure of the inverse of every matrix in an interval matrix ``A``
    (batched): with ``C ≈ mid(A)⁻¹`` and ``F = |C mid(A) − I| + |C| rad(A)``
    (entrywise), ``‖F‖∞ = φ < 1`` implies, for every ``A'`` in ``A``,
    ``|A'⁻¹ − C| ≤ K |C|`` with ``K = Σ_{n≥1} Fⁿ ≤ F + (F𝟙) φ/(1−φ) 𝟙ᵀ``
    (``A'⁻¹ = (C A')⁻¹ C`` and ``C A' = I + G`` with ``|G| ≤ F``, Neumann series).
    Matrices whose enclosure cannot be proven invertible (``φ >= 1``) are
    reported, not guessed. The test runs on the matrix with its columns scaled by
    powers of two to comparable magnitudes (exact), so that it does not depend on the
    columns' units: ``φ`` is not invariant under ``A → A D``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Interval", "Affine", "Jet", "inverse", "affine_inverse", "jet_inverse", "jet_matmul",
           "matmul", "stack", "ROUND"]

Array = NDArray[np.float64]
#: Relative rounding allowance per operation (4 units of the unit roundoff).
ROUND = 4.0 * np.finfo(float).eps / 2.0
_EPS = float(np.finfo(float).eps)
_TINY = 1e-300


def _up(r: Array) -> Array:
    """A radius rounded up."""
    return r * (1.0 + ROUND) + _TINY


class Interval:
    """Intervals ``[mid − rad, mid + rad]`` elementwise (NumPy broadcasting rules)."""

    __slots__ = ("m", "r")
    __array_priority__ = 20.0

    def __init__(self, mid: ArrayLike, rad: ArrayLike = 0.0) -> None:
        m = np.asarray(mid, dtype=float)
        r = np.asarray(rad, dtype=float)
        if r.shape != m.shape:
            shape = np.broadcast_shapes(m.shape, r.shape)
            m = np.broadcast_to(m, shape)
            r = np.broadcast_to(r, shape)
        self.m = m
        self.r = r

    # -- construction and views
    @classmethod
    def hull(cls, lo: ArrayLike, hi: ArrayLike) -> Interval:
        lo = np.asarray(lo, dtype=float)
        hi = np.asarray(hi, dtype=float)
        m = 0.5 * (lo + hi)
        return cls(m, _up(np.maximum(hi - m, m - lo) + ROUND * np.abs(m)))

    @property
    def lo(self) -> Array:
        return self.m - self.r - ROUND * np.abs(self.m)

    @property
    def hi(self) -> Array:
        return self.m + self.r + ROUND * np.abs(self.m)

    @property
    def mag(self) -> Array:
        """``max |x|`` over each interval (an upper bound)."""
        return _up(np.abs(self.m) + self.r)

    @property
    def mig(self) -> Array:
        """``min |x|`` over each interval (a lower bound, 0 if it contains 0)."""
        return np.maximum(np.abs(self.m) - self.r - ROUND * np.abs(self.m) - _TINY, 0.0)

    @property
    def shape(self) -> tuple[int, ...]:
        return self.m.shape

    def __getitem__(self, key: object) -> Interval:
        return Interval(self.m[key], self.r[key])

    def reshape(self, *shape: int) -> Interval:
        return Interval(self.m.reshape(*shape), self.r.reshape(*shape))

    def swapaxes(self, a: int, b: int) -> Interval:
        return Interval(np.swapaxes(self.m, a, b), np.swapaxes(self.r, a, b))

    def __repr__(self) -> str:
        return f"Interval(mid={self.m!r}, rad={self.r!r})"

    # -- arithmetic
    def __neg__(self) -> Interval:
        return Interval(-self.m, self.r)

    def __add__(self, other: Interval | ArrayLike) -> Interval:
        if isinstance(other, Affine):
            return NotImplemented
        o = as_interval(other)
        m = self.m + o.m
        return Interval(m, _up(self.r + o.r + ROUND * np.abs(m)))

    __radd__ = __add__

    def __sub__(self, other: Interval | ArrayLike) -> Interval:
        if isinstance(other, Affine):
            return NotImplemented
        return self + (-as_interval(other))

    def __rsub__(self, other: Interval | ArrayLike) -> Interval:
        return as_interval(other) + (-self)

    def __mul__(self, other: Interval | ArrayLike) -> Interval:
        if isinstance(other, Affine):
            return NotImplemented
        o = as_interval(other)
        m = self.m * o.m
        r = np.abs(self.m) * o.r + self.r * np.abs(o.m) + self.r * o.r
        return Interval(m, _up(r + ROUND * np.abs(m)))

    __rmul__ = __mul__

    def __truediv__(self, other: Interval | ArrayLike) -> Interval:
        return self * as_interval(other).recip()

    def recip(self) -> Interval:
        """``1/x``; the interval must not contain 0 (a ValueError otherwise)."""
        lo, hi = self.lo, self.hi
        if np.any((lo <= 0) & (hi >= 0)):
            raise ValueError("reciprocal of an interval that contains 0")
        a, b = 1.0 / hi, 1.0 / lo  # same sign: 1/x is decreasing on each half line
        return Interval.hull(np.minimum(a, b), np.maximum(a, b))

    def sqrt(self) -> Interval:
        lo = self.lo
        if np.any(lo < 0):
            raise ValueError("square root of an interval reaching below 0")
        return Interval.hull(np.sqrt(lo), np.sqrt(self.hi))

    def square(self) -> Interval:
        m = self.m * self.m
        r = 2.0 * np.abs(self.m) * self.r + self.r * self.r
        return Interval(m, _up(r + ROUND * m))

    def sin(self) -> Interval:
        # |sin x - sin m| = |cos ξ| |x - m| with |cos ξ| <= min(1, |cos m| + r).
        m = np.sin(self.m)
        slope = np.minimum(1.0, np.abs(np.cos(self.m)) + self.r)
        return Interval(m, _up(slope * self.r + 2 * ROUND * (np.abs(m) + 1e-16)))

    def cos(self) -> Interval:
        m = np.cos(self.m)
        slope = np.minimum(1.0, np.abs(np.sin(self.m)) + self.r)
        return Interval(m, _up(slope * self.r + 2 * ROUND * (np.abs(m) + 1e-16)))

    @staticmethod
    def stack(parts: Sequence[Interval], axis: int = -1) -> Interval:
        shape = np.broadcast_shapes(*[p.shape for p in parts])
        return Interval(np.stack([np.broadcast_to(p.m, shape) for p in parts], axis=axis),
                        np.stack([np.broadcast_to(p.r, shape) for p in parts], axis=axis))

    def expand(self, axis: int) -> Interval:
        return Interval(np.expand_dims(self.m, axis), np.expand_dims(self.r, axis))

    def sum(self, axis: int | tuple[int, ...]) -> Interval:
        m = np.sum(self.m, axis=axis)
        k = np.prod([self.m.shape[a] for a in np.atleast_1d(axis)])
        return Interval(m, _up(np.sum(self.r, axis=axis) * (1.0 + (k + 1) * _EPS)
                               + k * ROUND * np.sum(np.abs(self.m), axis=axis)))


def as_interval(x: Interval | ArrayLike) -> Interval:
    return x if isinstance(x, Interval) else Interval(x)


def matmul(A, B):  # noqa: ANN001, ANN201
    """Batched ``A @ B`` (the last two axes): intervals (midpoint-radius with rounding
    allowance), or affine forms when either operand is one, or the product a form type
    defines (``_matmul``: the Taylor forms of :mod:`pincal.certificate.taylor`)."""
    for x in (A, B):  # higher-order forms (pincal.certificate.taylor) bring their own
        mm = getattr(type(x), "_matmul", None)
        if mm is not None:
            return mm(A, B)
    if isinstance(A, Affine) or isinstance(B, Affine):
        return affine_matmul(A, B)
    A, B = as_interval(A), as_interval(B)
    m = A.m @ B.m
    k = A.m.shape[-1]
    r = (np.abs(A.m) @ B.r + A.r @ (np.abs(B.m) + B.r)) * (1.0 + (k + 2) * _EPS)
    r += (k + 2) * ROUND * (np.abs(A.m) @ np.abs(B.m))
    return Interval(m, _up(r))


def column_scales(M: Array) -> Array:
    """Powers of two (..., n) near the largest magnitude in each column of ``M`` (..., n, n)
    (1 for a column that is zero or not finite). Dividing the columns by them, and the
    inverse's rows, is exact in floating point: the inverses below test invertibility on
    the equilibrated matrix, so that the test does not depend on the units of the columns
    (metres against radians: a robot ten times smaller has its rotation columns ten times
    smaller, and ``‖C A − I‖∞`` -- not ``A`` -- changes with such a scaling)."""
    with np.errstate(all="ignore"):
        mx = np.max(np.abs(M), axis=-2)
        ok = np.isfinite(mx) & (mx > 0)
        return np.where(ok, np.exp2(np.round(np.log2(np.where(ok, mx, 1.0)))), 1.0)


def inverse(A: Interval) -> tuple[Interval, NDArray[np.bool_]]:
    """Enclosures of the inverses of a batch of interval matrices (..., n, n), and which
    of them are proven invertible (module docstring, on the column-equilibrated matrix:
    :func:`column_scales`); the others get NaN."""
    s = column_scales(A.m)
    G, ok = _inverse(Interval(A.m / s[..., None, :], A.r / s[..., None, :]))
    return Interval(G.m / s[..., :, None], G.r / s[..., :, None]), ok


def _inverse(A: Interval) -> tuple[Interval, NDArray[np.bool_]]:
    n = A.m.shape[-1]
    eye = np.eye(n)
    with np.errstate(all="ignore"):
        try:
            C = np.linalg.inv(A.m)
        except np.linalg.LinAlgError:
            C = np.full(A.m.shape, np.nan)
            ok_inv = np.ones(A.m.shape[:-2], dtype=bool)
            flat = A.m.reshape(-1, n, n)
            Cf = C.reshape(-1, n, n)
            for i in range(flat.shape[0]):
                try:
                    Cf[i] = np.linalg.inv(flat[i])
                except np.linalg.LinAlgError:
                    ok_inv.reshape(-1)[i] = False
        absC = np.abs(C)
        E = C @ A.m - eye
        F = np.abs(E) + (n + 2) * ROUND * (absC @ np.abs(A.m)) + absC @ A.r
        F = _up(F)
        rows = F.sum(axis=-1)
        phi = rows.max(axis=-1)
        ok = np.isfinite(phi) & (phi < 1.0)
        safe = np.where(ok, phi, 0.5)[..., None, None]
        K = F + rows[..., :, None] * (safe / (1.0 - safe))
        rad = _up((K @ absC) * (1.0 + (n + 2) * ROUND) + ROUND * absC)
    m = np.where(ok[..., None, None], C, np.nan)
    return Interval(m, np.where(ok[..., None, None], rad, np.nan)), ok


class Jet:
    """``(f, f', f'')`` along one direction, each an :class:`Interval` or an
    :class:`Affine` form (module docstring)."""

    __slots__ = ("v", "d1", "d2")

    def __init__(self, v, d1, d2) -> None:  # noqa: ANN001
        self.v, self.d1, self.d2 = v, d1, d2

    @classmethod
    def constant(cls, x: Interval | ArrayLike) -> Jet:
        x = as_interval(x)
        z = Interval(np.zeros(x.shape))
        return cls(x, z, z)

    @classmethod
    def variable(cls, x: Interval, seed: ArrayLike) -> Jet:
        """A coordinate: value ``x``, derivative ``seed`` (1 along the direction, else 0)."""
        s = np.broadcast_to(np.asarray(seed, dtype=float), x.shape)
        return cls(x, Interval(s), Interval(np.zeros(x.shape)))

    def _const(self, x: ArrayLike):  # noqa: ANN202
        return self.v.constant_like(x) if hasattr(self.v, "constant_like") else as_interval(x)

    def __getitem__(self, key: object) -> Jet:
        return Jet(self.v[key], self.d1[key], self.d2[key])

    @property
    def shape(self) -> tuple[int, ...]:
        return self.v.shape

    def __neg__(self) -> Jet:
        return Jet(-self.v, -self.d1, -self.d2)

    def __add__(self, other: Jet | Interval | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            return Jet(self.v + other, self.d1, self.d2)
        return Jet(self.v + other.v, self.d1 + other.d1, self.d2 + other.d2)

    __radd__ = __add__

    def __sub__(self, other: Jet | Interval | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            return Jet(self.v - other, self.d1, self.d2)
        return self + (-other)

    def __rsub__(self, other: Jet | Interval | ArrayLike) -> Jet:
        return (-self) + other

    def __mul__(self, other: Jet | Interval | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            return Jet(self.v * other, self.d1 * other, self.d2 * other)
        a, b = self, other
        return Jet(a.v * b.v, a.d1 * b.v + a.v * b.d1,
                   a.d2 * b.v + 2.0 * (a.d1 * b.d1) + a.v * b.d2)

    __rmul__ = __mul__

    def recip(self) -> Jet:
        iv = self.v.recip()
        i2 = iv.square()
        d1 = -(self.d1 * i2)
        # (1/f)'' = (2 f'^2 - f f'') / f^3 = 2 f'^2 / f^3 - f'' / f^2
        d2 = 2.0 * (self.d1.square() * (i2 * iv)) - self.d2 * i2
        return Jet(iv, d1, d2)

    def __truediv__(self, other: Jet | Interval | ArrayLike) -> Jet:
        if not isinstance(other, Jet):
            return self * (1.0 / np.asarray(other, dtype=float))
        return self * other.recip()

    def sqrt(self) -> Jet:
        s = self.v.sqrt()
        inv2s = (2.0 * s).recip()
        d1 = self.d1 * inv2s
        # (s^2)'' = 2 s'^2 + 2 s s'' = f''  =>  s'' = (f'' - 2 s'^2) / (2 s)
        d2 = (self.d2 - 2.0 * d1.square()) * inv2s
        return Jet(s, d1, d2)

    def sin(self) -> Jet:
        s, c = self.v.sin(), self.v.cos()
        return Jet(s, c * self.d1, c * self.d2 - s * self.d1.square())

    def cos(self) -> Jet:
        s, c = self.v.sin(), self.v.cos()
        return Jet(c, -(s * self.d1), -(s * self.d2) - c * self.d1.square())

    def sum(self, axis: int) -> Jet:
        return Jet(self.v.sum(axis), self.d1.sum(axis), self.d2.sum(axis))


def stack(items: Sequence[Jet], axis: int = -1) -> Jet:
    """Jets (of intervals, or of affine forms) stacked along a new axis."""
    first = items[0].v
    st = type(first).stack
    return Jet(st([j.v for j in items], axis), st([j.d1 for j in items], axis),
               st([j.d2 for j in items], axis))


def jet_matmul(A: Jet, B: Jet) -> Jet:
    """``A @ B`` for jets of (batched) matrices."""
    return Jet(matmul(A.v, B.v), matmul(A.d1, B.v) + matmul(A.v, B.d1),
               matmul(A.d2, B.v) + 2.0 * matmul(A.d1, B.d1) + matmul(A.v, B.d2))


def jet_inverse(A: Jet) -> tuple[Jet, NDArray[np.bool_]]:
    """The jet of ``A⁻¹``: ``G = A⁻¹``, ``G' = −G A' G``, ``G'' = 2 G A' G A' G − G A'' G``."""
    if hasattr(A.v, "_inverse"):  # higher-order forms (pincal.certificate.taylor)
        G, ok = A.v._inverse()
    else:
        G, ok = affine_inverse(A.v) if isinstance(A.v, Affine) else inverse(A.v)
    GA1 = matmul(G, A.d1)
    d1 = -matmul(GA1, G)
    d2 = 2.0 * matmul(GA1, matmul(GA1, G)) - matmul(matmul(G, A.d2), G)
    return Jet(G, d1, d2), ok


class _FormArithmetic:
    """What affine and Taylor forms derive from their coefficients and their ``+``, unary
    ``−`` and ``*``."""

    __slots__ = ()

    @property
    def n(self) -> int:
        """The number of symbols (the box's coordinates)."""
        return self.a.shape[0]  # type: ignore[attr-defined]

    @property
    def shape(self) -> tuple[int, ...]:
        return self.c.shape  # type: ignore[attr-defined]

    def __sub__(self, other: object):  # noqa: ANN204
        o = self._coerce(other)  # type: ignore[attr-defined]
        return self + (-(o if o is not None else np.asarray(other, dtype=float)))  # type: ignore[operator]

    def __rsub__(self, other: object):  # noqa: ANN204
        return (-self) + other  # type: ignore[operator]

    def square(self):  # noqa: ANN201
        return self * self  # type: ignore[operator]


class Affine(_FormArithmetic):
    """Affine forms ``x = c + Σ_j a_j ε_j + e ε*`` with ``ε_j, ε* ∈ [−1, 1]``.

    The ``n`` noise symbols ``ε_j`` are the coordinates of a box (``q_j = q0_j + h_j
    ε_j``), shared by every quantity computed from them, so first-order dependencies
    cancel exactly (the weakness of plain interval arithmetic, which treats each
    occurrence of ``q`` as independent); only second-order terms and rounding go into
    the independent error ``e >= 0``. ``a`` holds the symbols on its leading axis:
    ``a.shape == (n,) + c.shape``. Products add ``rad(x) rad(y)`` to the error; smooth
    functions use ``f(c) + f'(c)(x − c)`` with ``½ max|f''| rad²`` (over the range) as
    error; rounding is covered as in :class:`Interval`.
    """

    __slots__ = ("c", "a", "e")
    __array_priority__ = 30.0

    def __init__(self, c: ArrayLike, a: ArrayLike, e: ArrayLike) -> None:
        self.c = np.asarray(c, dtype=float)
        a = np.asarray(a, dtype=float)
        if a.shape[1:] != self.c.shape:
            extra = self.c.ndim - (a.ndim - 1)
            if extra > 0:
                a = a.reshape((a.shape[0],) + (1,) * extra + a.shape[1:])
            a = np.broadcast_to(a, (a.shape[0],) + self.c.shape)
        self.a = a
        self.e = np.broadcast_to(np.asarray(e, dtype=float), self.c.shape)

    @classmethod
    def variable(cls, c: ArrayLike, h: ArrayLike, j: int, n: int) -> Affine:
        """``c + h ε_j``."""
        c = np.asarray(c, dtype=float)
        a = np.zeros((n,) + c.shape)
        a[j] = np.broadcast_to(np.asarray(h, dtype=float), c.shape)
        return cls(c, a, np.zeros(c.shape))

    def constant_like(self, x: ArrayLike) -> Affine:
        x = np.asarray(x, dtype=float)
        return Affine(x, np.zeros((self.n,) + x.shape), np.zeros(x.shape))

    @property
    def rad(self) -> Array:
        # rounded up for the summation's own rounding (at most (n + 1) u relative)
        return (np.abs(self.a).sum(axis=0) + self.e) * (1.0 + (self.n + 2) * _EPS)

    def to_interval(self) -> Interval:
        return Interval(self.c, _up(self.rad + ROUND * np.abs(self.c)))

    @property
    def m(self) -> Array:  # the Interval view's midpoint and radius
        return self.c

    @property
    def r(self) -> Array:
        return _up(self.rad + ROUND * np.abs(self.c))

    def _a(self, shape: tuple[int, ...]) -> Array:
        """The symbol coefficients broadcast to ``(n,) + shape``."""
        a = self.a
        extra = len(shape) - (a.ndim - 1)
        if extra > 0:
            a = a.reshape((a.shape[0],) + (1,) * extra + a.shape[1:])
        return np.broadcast_to(a, (a.shape[0],) + tuple(shape))

    def _round(self, c: Array, a: Array, e: Array) -> Affine:
        return Affine(c, a, _up(e + ROUND * (np.abs(c) + np.abs(a).sum(axis=0))))

    def __getitem__(self, key: object) -> Affine:
        k = key if isinstance(key, tuple) else (key,)
        return Affine(self.c[key], self.a[(slice(None),) + k], self.e[key])

    def swapaxes(self, i: int, j: int) -> Affine:
        assert i < 0 and j < 0, "use negative axes with affine forms"
        return Affine(np.swapaxes(self.c, i, j), np.swapaxes(self.a, i, j),
                      np.swapaxes(self.e, i, j))

    def expand(self, axis: int) -> Affine:
        assert axis < 0, "use negative axes with affine forms"
        return Affine(np.expand_dims(self.c, axis), np.expand_dims(self.a, axis),
                      np.expand_dims(self.e, axis))

    def reshape(self, *shape: int) -> Affine:
        return Affine(self.c.reshape(*shape), self.a.reshape((self.n,) + shape),
                      self.e.reshape(*shape))

    @staticmethod
    def stack(parts: Sequence[Affine], axis: int = -1) -> Affine:
        assert axis < 0, "use negative axes with affine forms"
        shape = np.broadcast_shapes(*[p.shape for p in parts])
        return Affine(np.stack([np.broadcast_to(p.c, shape) for p in parts], axis=axis),
                      np.stack([p._a(shape) for p in parts], axis=axis),
                      np.stack([np.broadcast_to(p.e, shape) for p in parts], axis=axis))

    def _coerce(self, other: object) -> Affine | None:
        if isinstance(other, Affine):
            return other
        if isinstance(other, Interval):
            return Affine(other.m, np.zeros((self.n,) + other.m.shape), other.r)
        return None

    # -- arithmetic
    def __neg__(self) -> Affine:
        return Affine(-self.c, -self.a, self.e)

    def __add__(self, other: object) -> Affine:
        o = self._coerce(other)
        if o is None:
            x = np.asarray(other, dtype=float)
            c = self.c + x
            return self._round(c, self._a(c.shape), np.broadcast_to(self.e, c.shape))
        c = self.c + o.c
        return self._round(c, self._a(c.shape) + o._a(c.shape), self.e + o.e)

    __radd__ = __add__

    def __mul__(self, other: object) -> Affine:
        o = self._coerce(other)
        if o is None:
            w = np.asarray(other, dtype=float)
            c = self.c * w
            return self._round(c, self._a(c.shape) * w, self.e * np.abs(w))
        c = self.c * o.c
        a = self._a(c.shape) * o.c + o._a(c.shape) * self.c
        e = np.abs(self.c) * o.e + np.abs(o.c) * self.e + self.rad * o.rad
        return self._round(c, a, e)

    __rmul__ = __mul__

    def _smooth(self, f0: Array, f1: Array, f2max: Array) -> Affine:
        r = self.rad
        return self._round(f0, self.a * f1, np.abs(f1) * self.e + 0.5 * f2max * r * r)

    def recip(self) -> Affine:
        mig = np.abs(self.c) - self.rad
        if np.any(~(mig > 0)):
            raise ValueError("reciprocal of an affine form whose range contains 0")
        return self._smooth(1.0 / self.c, -1.0 / self.c**2, 2.0 / mig**3)

    def sqrt(self) -> Affine:
        lo = self.c - self.rad
        if np.any(~(lo > 0)):
            raise ValueError("square root of an affine form reaching 0")
        s = np.sqrt(self.c)
        return self._smooth(s, 0.5 / s, 0.25 * lo ** -1.5)

    def sin(self) -> Affine:
        r = self.rad
        s, co = np.sin(self.c), np.cos(self.c)
        out = self._smooth(s, co, np.minimum(1.0, np.abs(s) + r))
        # NumPy's sin and cos are faithful to a few units in the last place (as Interval's)
        return Affine(out.c, out.a, _up(out.e + ROUND * (np.abs(s) + np.abs(co) * r)))

    def cos(self) -> Affine:
        r = self.rad
        s, co = np.sin(self.c), np.cos(self.c)
        out = self._smooth(co, -s, np.minimum(1.0, np.abs(co) + r))
        return Affine(out.c, out.a, _up(out.e + ROUND * (np.abs(co) + np.abs(s) * r)))

    def sum(self, axis: int) -> Affine:
        assert axis < 0, "use negative axes with affine forms"
        k = self.c.shape[axis]
        c = self.c.sum(axis=axis)
        a = self.a.sum(axis=axis)
        mag = np.abs(self.c) + np.abs(self.a).sum(axis=0) + self.e
        e = self.e.sum(axis=axis) * (1.0 + (k + 1) * _EPS) + k * ROUND * mag.sum(axis=axis)
        return self._round(c, a, e)


def affine_matmul(A: Affine | Array, B: Affine | Array) -> Affine:
    """Batched ``A @ B`` (last two axes) of affine forms (or a float matrix and a form)."""
    if not isinstance(A, Affine):
        A = B.constant_like(A)  # type: ignore[union-attr]
    if not isinstance(B, Affine):
        B = A.constant_like(B)
    k = A.c.shape[-1]
    c = A.c @ B.c
    batch = c.shape[:-2]
    Aa = A._a(batch + A.c.shape[-2:])  # symbols first, batch axes aligned
    Ba = B._a(batch + B.c.shape[-2:])
    a = A.c @ Ba + Aa @ B.c
    rA, rB = A.rad, B.rad
    e = np.abs(A.c) @ B.e + A.e @ np.abs(B.c) + rA @ rB
    e = e + (k + 2) * ROUND * ((np.abs(A.c) + rA) @ (np.abs(B.c) + rB))
    return Affine(c, a, _up(e))


def affine_inverse(A: Affine) -> tuple[Affine, NDArray[np.bool_]]:
    """Affine enclosure of ``A⁻¹`` (batched square matrices) and which are proven
    invertible: ``C = mid(A)⁻¹``, ``E = C A − I`` (an affine form, small),
    ``A⁻¹ = (I + E)⁻¹ C = C − E C + R C`` with ``|R| ≤ Σ_{n≥2} Fⁿ``, ``F = mag(E)``; on
    the column-equilibrated matrix (:func:`column_scales`), the rows of the inverse
    scaled back (exact: powers of two)."""
    s = column_scales(A.c)
    cs, rs = s[..., None, :], s[..., :, None]
    G, ok = _affine_inverse(Affine(A.c / cs, A.a / cs, A.e / cs))
    return Affine(G.c / rs, G.a / rs, G.e / rs), ok


def _affine_inverse(A: Affine) -> tuple[Affine, NDArray[np.bool_]]:
    n = A.c.shape[-1]
    with np.errstate(all="ignore"):
        try:
            C = np.linalg.inv(A.c)
        except np.linalg.LinAlgError:
            C = np.stack([_safe_inv(M) for M in A.c.reshape(-1, n, n)]).reshape(A.c.shape)
        E = affine_matmul(C, A) - np.eye(n)
        F = _up(np.abs(E.c) + E.rad)
        rows = F.sum(axis=-1)
        phi = rows.max(axis=-1)
        ok = np.isfinite(phi) & (phi < 1.0)
        sf = np.where(ok, phi, 0.5)[..., None, None]
        F2 = F @ F
        B2 = F2 + F2.sum(axis=-1, keepdims=True) * (sf / (1.0 - sf))
        EC = affine_matmul(E, C)
        G = Affine(C - EC.c, -EC.a, _up(EC.e + (B2 @ np.abs(C)) * (1 + (n + 2) * ROUND)))
    bad = ~ok
    if np.any(bad):
        G = Affine(np.where(bad[..., None, None], np.nan, G.c),
                   np.where(bad[..., None, None], np.nan, G.a), np.where(bad[..., None, None], np.nan, G.e))
    return G, ok


def _safe_inv(M: Array) -> Array:
    try:
        return np.linalg.inv(M)
    except np.linalg.LinAlgError:
        return np.full(M.shape, np.nan)
