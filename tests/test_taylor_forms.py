"""Second-order Taylor forms (pincal.certificate.taylor): every result encloses the exact
function sampled densely over its box, second-order dependencies cancel, and the hexapod's
curvature enclosures built on them are sound and several times tighter than the affine
ones on the cells a proof ends with."""

import numpy as np
import pytest

from pincal.certificate.intervals import Affine, Interval, Jet, affine_inverse, matmul
from pincal.certificate.taylor import Quadratic, quadratic_inverse, sum_of_products
from pincal.mechanisms.hexapod.cell_bounds import cell_enclosures

FD_STEP = 1e-4
FD_TOL = 1e-4  # finite-difference second derivatives at FD_STEP are this accurate here


def _F(x, y):
    return np.sqrt(1 + np.sin(x) ** 2 * y**2) / (2 + np.cos(x * y))


def _jets(form, c, h):
    X, Y = form.variable(c[0], h[0], 0, 2), form.variable(c[1], h[1], 1, 2)
    jx = Jet(X, X.constant_like(1.0), X.constant_like(0.0))
    jy = Jet(Y, Y.constant_like(0.0), Y.constant_like(0.0))
    return ((jx.sin() * jx.sin() * jy * jy + 1.0).sqrt()) * ((jx * jy).cos() + 2.0).recip()


def test_taylor_jets_enclose_a_function_and_its_second_derivative_over_boxes():
    rng = np.random.default_rng(11)
    ratios = []
    for _ in range(60):
        c, h = rng.uniform(-2, 2, 2), rng.uniform(0, 0.3, 2)
        f = _jets(Quadratic, c, h)
        xs, ys = c[0] + h[0] * rng.uniform(-1, 1, 300), c[1] + h[1] * rng.uniform(-1, 1, 300)
        xs[:4], ys[:4] = c[0] + h[0] * np.array([-1, -1, 1, 1]), c[1] + h[1] * np.array([-1, 1, -1, 1])
        d2 = (_F(xs + FD_STEP, ys) - 2 * _F(xs, ys) + _F(xs - FD_STEP, ys)) / FD_STEP**2
        v, e2 = f.v.to_interval(), f.d2.to_interval()
        assert np.all((v.lo <= _F(xs, ys)) & (_F(xs, ys) <= v.hi))
        assert np.all((e2.lo - FD_TOL <= d2) & (d2 <= e2.hi + FD_TOL))
        ratios.append(float(e2.r / _jets(Affine, c, h).d2.to_interval().r))
    # Tighter than the affine forms (their second-order terms are kept signed).
    assert np.median(ratios) < 0.6


def test_second_order_terms_cancel_exactly():
    X = Quadratic.variable(1.5, 0.25, 0, 2)
    Y = Quadratic.variable(-0.5, 0.125, 1, 2)
    sq = X * X  # c² + 2 c h ε + h² ε²: no error term but rounding
    assert sq.e < 1e-14 and sq.q[0] == pytest.approx(0.0625, rel=1e-15)
    # its range: the upper end exact, the lower one loose by the linear and quadratic
    # terms taken apart (by h²); the affine square is h² looser still there
    rng = sq.to_interval()
    assert rng.hi == pytest.approx(1.75**2, rel=1e-13)
    assert 1.25**2 - 0.0625 - 1e-13 <= rng.lo <= 1.25**2
    XA1 = Affine.variable(1.5, 0.25, 0, 2)
    ra = (XA1 * XA1).to_interval()
    assert ra.lo < rng.lo - 0.06 and ra.hi >= rng.hi - 1e-12
    assert (X * Y - Y * X).to_interval().r < 1e-14
    assert ((X + Y) * (X + Y) - X * X - 2.0 * (X * Y) - Y * Y).to_interval().r < 1e-13
    # the affine product of the same forms leaves h_x h_y in its error
    XA, YA = Affine.variable(1.5, 0.25, 0, 2), Affine.variable(-0.5, 0.125, 1, 2)
    assert (XA * YA - YA * XA).to_interval().r >= 2 * 0.25 * 0.125


def _random_form(rng, shape, n, scale):
    npq = n * (n + 1) // 2
    return Quadratic(rng.normal(size=shape), rng.normal(size=(n,) + shape) * scale,
                     rng.normal(size=(npq,) + shape) * scale**2, np.abs(rng.normal(size=shape)) * scale**3)


def _sample(form, eps, err):
    i, j = np.triu_indices(form.n)
    val = form.c + np.tensordot(eps, form.a, axes=1)
    val = val + np.tensordot(eps[i] * eps[j], form.q, axes=1)
    return val + err * form.e


def test_taylor_products_and_inverses_contain_every_sample():
    rng = np.random.default_rng(12)
    for _ in range(30):
        A = _random_form(rng, (4, 4), 3, 0.05)
        A = Quadratic(A.c + 5 * np.eye(4), A.a, A.q, A.e)
        B = _random_form(rng, (4, 2), 3, 0.1)
        P = matmul(A, B).to_interval()
        G, ok = quadratic_inverse(A)
        Gi = G.to_interval()
        assert ok
        for _ in range(40):
            eps = rng.uniform(-1, 1, 3)
            eps[: rng.integers(0, 4)] = np.sign(eps[0]) or 1.0  # corners too
            Am = _sample(A, eps, rng.uniform(-1, 1, (4, 4)))
            Bm = _sample(B, eps, rng.uniform(-1, 1, (4, 2)))
            assert np.all((P.lo <= Am @ Bm) & (Am @ Bm <= P.hi))
            Ainv = np.linalg.inv(Am)
            assert np.all((Gi.lo <= Ainv) & (Ainv <= Gi.hi))
    # A matrix box that may be singular is reported, not guessed.
    S = Quadratic(np.eye(3), np.full((1, 3, 3), 0.5), np.zeros((1, 3, 3)), np.zeros((3, 3)))
    _, ok = quadratic_inverse(S)
    assert not ok.any()
    # With no second-order part it is no looser than the affine inverse (same first order).
    A0 = rng.normal(size=(5, 5)) + 5 * np.eye(5)
    A1 = rng.normal(size=(2, 5, 5)) * 0.05
    Ga, _ = affine_inverse(Affine(A0, A1, np.zeros((5, 5))))
    Gq, _ = quadratic_inverse(Quadratic(A0, A1, np.zeros((3, 5, 5)), np.zeros((5, 5))))
    assert np.all(Gq.to_interval().r <= Ga.to_interval().r * (1 + 1e-9))


def test_a_sum_of_products_formed_at_once_is_the_sum_of_the_products():
    rng = np.random.default_rng(15)
    for _ in range(30):
        X, Y, Z, W = (_random_form(rng, (3, 2), 2, 0.4) for _ in range(4))
        S = sum_of_products([(X, Y, 1.0), (Z, W, -2.0)])
        ref = X * Y + (-2.0) * (Z * W)
        np.testing.assert_allclose(S.c, ref.c, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(S.q, ref.q, rtol=1e-12, atol=1e-15)
        assert np.all(S.e <= ref.e * (1 + 1e-9) + 1e-15)  # no looser than one by one
        Si = S.to_interval()
        for _ in range(200):
            eps = rng.choice([-1.0, 1.0, rng.uniform(-1, 1)], size=2)
            v = (_sample(X, eps, rng.choice([-1.0, 1.0], (3, 2))) * _sample(Y, eps, rng.choice([-1.0, 1.0], (3, 2)))
                 - 2.0 * _sample(Z, eps, rng.choice([-1.0, 1.0], (3, 2))) * _sample(W, eps, rng.choice([-1.0, 1.0], (3, 2))))
            assert np.all((Si.lo <= v) & (v <= Si.hi))


def test_magnitude_sums_are_rounded_up_for_their_own_summation():
    """Found in review: Σ|a_j| in round-to-nearest can lose (n − 1) units in the last
    place; six terms of just under half an ulp each were lost entirely, and the range
    missed the value at ε = 1 (affine forms too)."""
    from fractions import Fraction

    t = 2.0**-53 - 2.0**-63
    a = np.array([1.0, t, t, t, t, t])
    exact = Fraction(1) + 5 * Fraction(t)
    q = Quadratic(0.0, a, np.zeros(21), 0.0).to_interval()
    assert Fraction(float(q.hi)) >= exact and Fraction(float(-q.lo)) >= exact
    f = Affine(0.0, a, 0.0).to_interval()
    assert Fraction(float(f.hi)) >= exact


def test_taylor_forms_of_intervals_and_constants():
    X = Quadratic.variable(np.array([0.5, 2.0]), 0.1, 0, 1)
    Y = X * Interval(np.array([1.0, -1.0]), 0.25) + 3.0
    r = Y.to_interval()
    t = np.linspace(-1, 1, 21)
    x = np.array([0.5, 2.0]) + 0.1 * t[:, None, None]
    w = np.array([1.0, -1.0]) + 0.25 * t[None, :, None]
    v = (x * w + 3.0).reshape(-1, 2)
    assert np.all((r.lo <= v) & (v <= r.hi))
    with pytest.raises(ValueError, match="contains 0"):
        Quadratic.variable(0.05, 0.1, 0, 1).recip()
    with pytest.raises(ValueError, match="reaching 0"):
        Quadratic.variable(0.05, 0.1, 0, 1).sqrt()


@pytest.fixture(scope="module")
def ends_of_a_proof(seed_geometry):
    """Boxes of 1/8 of the workspace per coordinate, the size the proof ends with."""
    g = seed_geometry
    lim = g.workspace_absolute()
    span = lim[:, 1] - lim[:, 0]
    rng = np.random.default_rng(13)
    X = rng.uniform(lim[:, 0] + span / 8, lim[:, 1] - span / 8, size=(6, 6))
    return g, X, np.tile(span / 16, (6, 1)), span


def test_second_order_enclosures_are_several_times_tighter(ends_of_a_proof):
    """At the proof's final cell size the affine forms' error terms are several times the
    curvature's own spread; the second-order forms' radius is a fraction of theirs (1/7 on
    the study's case 2)."""
    g, X, H, _ = ends_of_a_proof
    q2 = cell_enclosures(g, X, H, order=2)
    q1 = cell_enclosures(g, X, H, order=1)
    ratio = np.median(q2.d2.r / q1.d2.r)
    assert ratio < 0.35, ratio
    # and the leg quantities the remainder uses are no looser
    assert np.median(q2.G.r / q1.G.r) < 0.8
    with pytest.raises(ValueError, match="order must be 1"):
        cell_enclosures(g, X, H, order=3)
