"""Rigorous enclosures over boxes of hexapod poses, for the branch-and-bound certificate.

The deployed robot's first-order pose error at a commanded pose ``q`` is
``c(q) z`` with ``c(q) = J_leg(q)⁻¹ M(q)``: ``J_leg`` has the rows ``[u_iᵀ,
((R a_i) × u_i)ᵀ]`` and leg ``i``'s row of ``M`` holds ``[1, −(Rᵀu_i)ᵀ,
u_iᵀ]`` on its own ``l0_i, a_i, b_i`` (and the reading ``s_i`` on its gain
``k_i``), ``u_i`` the unit leg vector of ``v_i = R a_i + t − b_i`` and ``R =
Rz(yaw) Ry(pitch) Rx(roll)`` (:mod:`~pincal.mechanisms.hexapod.error_models`).
:func:`cell_enclosures` evaluates exactly these formulas with second-order
jets (:mod:`pincal.certificate.intervals`) of second-order Taylor forms
(:mod:`pincal.certificate.taylor`) over a box of poses, once per pose
coordinate, which encloses ``∂²c/∂q_k²`` over the whole box -- what the
certificate's interpolation bound needs -- together with the leg quantities
over the box (``J_leg⁻¹``, leg lengths, directions, readings) that bound the
linearisation remainder.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.intervals import (
    Affine,
    Interval,
    Jet,
    affine_inverse,
    jet_inverse,
    jet_matmul,
    matmul,
    stack,
)
from pincal.certificate.taylor import Quadratic, sum_of_products
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry

__all__ = ["CellEnclosure", "cell_enclosures", "leg_enclosures"]

Array = NDArray[np.float64]


@dataclass
class CellEnclosure:
    """What holds over each box of poses (N boxes).

    ``d2`` (N, 6 coordinates k, 6 pose components, P): ``∂²c/∂q_k²`` anywhere in
    the box (P = 42, or 48 with gains: per leg ``l0, a, b``, then the gains); None from
    :func:`leg_enclosures`.
    ``ok`` (N,): ``J_leg`` is proven invertible on the whole box (else the other
    fields are meaningless). ``G`` (N, 6, 6) ``J_leg⁻¹``; ``lengths``,
    ``readings`` (N, 6); ``u`` (N, 6, 3) leg directions; ``R`` (N, 3, 3).
    """

    d2: Interval | None
    ok: NDArray[np.bool_]
    G: Interval
    lengths: Interval
    readings: Interval
    u: Interval
    R: Interval


def _mul_const(A: Jet, B: Array) -> Jet:
    """``A @ B`` for a jet of matrices and a constant matrix."""
    return Jet(matmul(A.v, B), matmul(A.d1, B), matmul(A.d2, B))


def _cross(a: Any, b: Any) -> list[Any]:
    """The three components of the cross products along the last axis (jets or affine
    forms)."""
    return [a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]]


def _norm(v: Any) -> Any:
    """Euclidean norms along the last axis (of length 3; jets or affine forms)."""
    return (v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1] + v[..., 2] * v[..., 2]).sqrt()


def leg_frames(geometry: HexapodGeometry) -> tuple[Array, Array, Array, Array]:
    """Per leg the reference directions of the tight coordinates: ``b_dir`` (6, 3) the
    home leg direction (base frame), ``a_dir`` (6, 3) the same in the platform frame at
    home, and two unit vectors perpendicular to each, ``e_a`` (6, 2, 3), ``e_b`` (6, 2, 3)."""
    from pincal.rotations import rpy_to_matrix

    b_dir = geometry.home_leg_directions()
    a_dir = b_dir @ rpy_to_matrix(geometry.home_pose[3:])  # R_h^T u_h, row-wise
    def perp(d: Array) -> Array:
        out = np.zeros((N_LEGS, 2, 3))
        for i in range(N_LEGS):
            _, _, Vt = np.linalg.svd(d[i][None])
            out[i] = Vt[1:]
        return out
    return b_dir, a_dir, perp(a_dir), perp(b_dir)


def tight_basis(geometry: HexapodGeometry, gains: bool) -> Array:
    """``T`` (P, P): physical parameters ``z = T ζ`` from the tight coordinates ``ζ``.

    Per leg ``ζ = (ζ0, α, β, a⊥ (2), b⊥ (2)[, k])``: ``l0 = ζ0 + α − β``, ``a = α a_dir +
    a⊥``, ``b = β b_dir + b⊥``. Moving ``b`` along the leg with ``l0`` (``β``), or ``a``
    (``α``), changes a leg's length only to second order in how far the leg turns from
    home: ``κ_β = −½|u − b_dir|²``, ``κ_α = ½|Rᵀu − a_dir|²``, which is what the
    measurements hardly see; written that way the enclosures keep them small."""
    b_dir, a_dir, e_a, e_b = leg_frames(geometry)
    P = 7 * N_LEGS + (N_LEGS if gains else 0)
    T = np.zeros((P, P))
    for i in range(N_LEGS):
        r0 = 7 * i  # physical rows: l0, a (3), b (3)
        c0 = 7 * i  # the tight coordinates of leg i, in the same column block
        T[r0, c0] = 1.0  # ζ0
        T[r0, c0 + 1] = 1.0
        T[r0 + 1:r0 + 4, c0 + 1] = a_dir[i]  # α
        T[r0, c0 + 2] = -1.0
        T[r0 + 4:r0 + 7, c0 + 2] = b_dir[i]  # β
        T[r0 + 1:r0 + 4, c0 + 3] = e_a[i, 0]
        T[r0 + 1:r0 + 4, c0 + 4] = e_a[i, 1]
        T[r0 + 4:r0 + 7, c0 + 5] = e_b[i, 0]
        T[r0 + 4:r0 + 7, c0 + 6] = e_b[i, 1]
    if gains:
        T[42:, 42:] = np.eye(N_LEGS)
    return T


def _rpy_matrix(roll: Any, pitch: Any, yaw: Any, st: Callable[..., Any]) -> Any:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` of enclosures (jets or affine forms), stacked
    with ``st`` into the last two axes."""
    cr, sr = roll.cos(), roll.sin()
    cp, sp = pitch.cos(), pitch.sin()
    cy, sy = yaw.cos(), yaw.sin()
    rows = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]
    return st([st(r, axis=-1) for r in rows], axis=-2)


def cell_enclosures(geometry: HexapodGeometry, centres: Array, halfwidths: Array, *,
                    gains: bool = False, order: int = 2) -> CellEnclosure:
    """Enclosures over the boxes ``centres ± halfwidths`` (N, 6) [m, rad] (module
    docstring), computed with Taylor forms in the box's six coordinates: ``order`` 2,
    second-order forms (:class:`~pincal.certificate.taylor.Quadratic`: first- and
    second-order dependencies cancel exactly; ``d2``'s radius is 1/7 of the affine one
    on the study's cells, at about 3.5 times the cost), or 1, affine forms. A zero
    half-width gives the values at that pose. ``d2`` is in the tight coordinates of
    :func:`tight_basis`. A box too large for the enclosures (a leg length's range
    reaching zero) is returned with ``ok`` False, to be split, not as an error."""
    if order not in (1, 2):
        raise ValueError(f"order must be 1 (affine) or 2 (second-order Taylor forms), not {order!r}")
    form = Quadratic if order == 2 else Affine
    return _guarded(functools.partial(_cell_enclosures, form=form), geometry, centres,
                    halfwidths, gains)


def leg_enclosures(geometry: HexapodGeometry, centres: Array, halfwidths: Array) -> CellEnclosure:
    """The leg quantities of :func:`cell_enclosures` alone (no curvature, ``d2`` None):
    the same formulas on affine forms without derivatives (those of ``order=1``), many
    times cheaper (8x for one pose, ~50x for a thousand boxes against the affine
    enclosures), for the remainder at poses and over small boxes."""
    return _guarded(_leg_enclosures, geometry, centres, halfwidths, False)


def _guarded(f: Callable[..., CellEnclosure], geometry: HexapodGeometry, centres: Array,
             halfwidths: Array, gains: bool) -> CellEnclosure:
    """``f`` over all boxes; if some box makes it fail (the affine range of a leg length
    reaching zero, which only very large boxes do), box by box, the failing ones replaced
    by the values at their centre and marked not ``ok`` (their fields then mean nothing,
    as for a leg Jacobian not proven invertible)."""
    c0 = np.atleast_2d(np.asarray(centres, dtype=float))
    h = np.atleast_2d(np.asarray(halfwidths, dtype=float))
    try:
        return f(geometry, c0, h, gains=gains)
    except ValueError:
        pass
    parts, bad = [], np.zeros(len(c0), dtype=bool)
    for i in range(len(c0)):
        try:
            parts.append(f(geometry, c0[i:i + 1], h[i:i + 1], gains=gains))
        except ValueError:
            bad[i] = True
            parts.append(f(geometry, c0[i:i + 1], np.zeros_like(h[i:i + 1]), gains=gains))

    def cat(name: str) -> Interval | None:
        xs = [getattr(p, name) for p in parts]
        if xs[0] is None:
            return None
        return Interval(np.concatenate([x.m for x in xs]), np.concatenate([x.r for x in xs]))

    ok = np.concatenate([p.ok for p in parts]) & ~bad
    return CellEnclosure(d2=cat("d2"), ok=ok, G=cat("G"), lengths=cat("lengths"),  # type: ignore[arg-type]
                         readings=cat("readings"), u=cat("u"), R=cat("R"))  # type: ignore[arg-type]


def _cell_enclosures(geometry: HexapodGeometry, centres: Array, halfwidths: Array, *,
                     gains: bool = False, form: Any = Affine) -> CellEnclosure:
    """:func:`cell_enclosures` without the guard (``form``: the enclosures' type)."""
    c0 = np.atleast_2d(np.asarray(centres, dtype=float))
    h = np.atleast_2d(np.asarray(halfwidths, dtype=float))
    n = c0.shape[0]
    eye = np.eye(6)
    # Coordinate j as an affine form in the 6 box symbols, with its jet along each of
    # the 6 directions k (axis 1): derivative 1 along k = j, else 0.
    # Values have a direction axis of length 1 (shared); derivatives broadcast over 6.
    q = []
    for j in range(6):
        x = form.variable(c0[:, j:j + 1], h[:, j:j + 1], j, 6)
        q.append(Jet(x, x.constant_like(np.broadcast_to(eye[j], (n, 6))),
                     x.constant_like(np.zeros((n, 1)))))
    t = stack(q[:3], axis=-1)  # (N, 6, 3)
    R = _rpy_matrix(q[3], q[4], q[5], stack)  # (N, 6, 3, 3)
    aR = _t(_mul_const(R, geometry.a_platform.T))  # (N, 6, legs, 3)
    v = aR + _expand(t, -2) - geometry.b_base
    lengths = _norm(v)
    u = v * _expand(lengths.recip(), -1)
    J_leg = stack([u[..., 0], u[..., 1], u[..., 2]] + _cross(aR, u), axis=-1)
    G, ok = jet_inverse(J_leg)  # (N, 6, 6 pose, legs)
    ok = np.all(ok.reshape(n, -1), axis=1)
    # Coefficients of each leg's parameters in the tight coordinates (tight_basis).
    b_dir, a_dir, e_a, e_b = leg_frames(geometry)
    RTu = _t(jet_matmul(_t(R), _t(u)))  # (N, 6, legs, 3): R^T u_i
    da = RTu - a_dir
    db = u - b_dir

    def dot(x: Jet, d: Array) -> Jet:
        return x[..., 0] * d[:, 0] + x[..., 1] * d[:, 1] + x[..., 2] * d[:, 2]

    def sq(x: Jet) -> Jet:
        return x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1] + x[..., 2] * x[..., 2]

    lv = lengths.v
    one = Jet(lv.constant_like(np.ones(lv.shape)), lv.constant_like(np.zeros(lv.shape)),
              lv.constant_like(np.zeros(lv.shape)))
    parts = [one, 0.5 * sq(da), -0.5 * sq(db), -dot(da, e_a[:, 0]), -dot(da, e_a[:, 1]),
             dot(db, e_b[:, 0]), dot(db, e_b[:, 1])]
    readings = (lengths - geometry.leg_offsets) * (1.0 / geometry.gain_values)
    if gains:
        parts.append(readings)
    m = stack(parts, axis=-1)  # (N, 6, legs, npl)
    # c = G m per leg; only its second derivative is needed: (G m)'' = G'' m + 2 G' m' + G m''.
    Ge, me = _expand(G, -1), _expand(m, -3)  # (N, 6, 6 pose, legs, 1), (N, 6, 1, legs, npl)
    terms = [(Ge.d2, me.v, 1.0), (Ge.d1, me.d1, 2.0), (Ge.v, me.d2, 1.0)]
    if form is Quadratic:
        c2 = sum_of_products(terms)  # the same bound, without the intermediate forms
    else:
        c2 = Ge.d2 * me.v + 2.0 * (Ge.d1 * me.d1) + Ge.v * me.d2
    def flat(x: Interval, lead: int) -> Interval:
        geo = Interval(x.m[..., :7].reshape(lead, 6, 7 * N_LEGS) if lead == n else
                       x.m[..., :7].reshape(n, 6, 6, 7 * N_LEGS),
                       x.r[..., :7].reshape(lead, 6, 7 * N_LEGS) if lead == n else
                       x.r[..., :7].reshape(n, 6, 6, 7 * N_LEGS))
        if gains:
            geo = Interval(np.concatenate([geo.m, x.m[..., 7]], axis=-1),
                           np.concatenate([geo.r, x.r[..., 7]], axis=-1))
        return geo

    geo = flat(c2.to_interval(), 0)
    return CellEnclosure(d2=geo, ok=ok, G=G.v[:, 0].to_interval(),
                         lengths=lengths.v[:, 0].to_interval(),
                         readings=readings.v[:, 0].to_interval(), u=u.v[:, 0].to_interval(),
                         R=R.v[:, 0].to_interval())


def _leg_enclosures(geometry: HexapodGeometry, centres: Array, halfwidths: Array,
                    gains: bool = False) -> CellEnclosure:
    """:func:`leg_enclosures` without the guard (``gains`` unused: the readings are
    enclosed either way). The leg part of :func:`_cell_enclosures` on plain affine forms:
    through the jets (with no direction) it costs 5 times more per pose."""
    c0 = np.atleast_2d(np.asarray(centres, dtype=float))
    h = np.atleast_2d(np.asarray(halfwidths, dtype=float))
    n = c0.shape[0]
    q = [Affine.variable(c0[:, j], h[:, j], j, 6) for j in range(6)]
    t = Affine.stack(q[:3], axis=-1)  # (N, 3)
    R = _rpy_matrix(q[3], q[4], q[5], Affine.stack)  # (N, 3, 3)
    aR = matmul(R, geometry.a_platform.T).swapaxes(-1, -2)  # (N, legs, 3)
    v = aR + t.expand(-2) - geometry.b_base
    lengths = _norm(v)
    u = v * lengths.recip().expand(-1)

    J_leg = Affine.stack([u[..., 0], u[..., 1], u[..., 2]] + _cross(aR, u), axis=-1)
    G, ok = affine_inverse(J_leg)
    ok = np.all(ok.reshape(n, -1), axis=1)
    readings = (lengths - geometry.leg_offsets) * (1.0 / geometry.gain_values)
    return CellEnclosure(d2=None, ok=ok, G=G.to_interval(), lengths=lengths.to_interval(),
                         readings=readings.to_interval(), u=u.to_interval(),
                         R=R.to_interval())


def _t(j: Jet) -> Jet:
    return Jet(j.v.swapaxes(-1, -2), j.d1.swapaxes(-1, -2), j.d2.swapaxes(-1, -2))


def _expand(j: Jet, axis: int) -> Jet:
    return Jet(j.v.expand(axis), j.d1.expand(axis), j.d2.expand(axis))
