"""The certificate core: the polytope's support function, consistency, rank deficiency,
Scheffé factors, the points instrument's error map and the remainder bound."""

import numpy as np
import pytest
from scipy.optimize import linprog

from pincal.certificate import InstrumentModel, Polytope, box_remainder, scheffe_factor
from pincal.instruments import default_targets, fit_pose_to_points
from pincal.rotations import pose_error, pose_to_transform


def highs_max(A, b, eps, c):
    """max c.z s.t. |b - A z| <= eps, by HiGHS on the problem scaled to unit bounds."""
    s = 1.0 / np.max(eps)
    A_ub = np.vstack([A, -A]) * s
    b_ub = np.concatenate([b + eps, eps - b]) * s
    res = linprog(-c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * A.shape[1], method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    assert res.status == 0
    return -res.fun, res.x


def random_problem(rng, m=80, P=9, eps=1e-3):
    A = rng.normal(size=(m, P)) * rng.uniform(0.1, 3.0, size=P)  # uneven column scales
    z_true = rng.normal(size=P) * 1e-3
    b = A @ z_true + rng.uniform(-eps, eps, size=m)
    return A, b, np.full(m, eps), z_true


def test_support_matches_highs_and_brackets_the_optimum():
    rng = np.random.default_rng(1)
    A, b, eps, z_true = random_problem(rng)
    poly = Polytope(A, b, eps)
    assert poly.consistency.consistent and poly.rank == A.shape[1]
    C = rng.normal(size=(40, A.shape[1]))
    res = poly.support(C)
    assert np.all(res.exact)
    for k in range(len(C)):
        ref, _ = highs_max(A, b, eps, C[k])
        assert res.upper[k] == pytest.approx(ref, rel=1e-7)
        assert res.lower[k] <= res.upper[k] + 1e-12
        # The returned vertex is feasible and attains the value.
        assert np.max(np.abs(b - A @ res.vertex[k]) - eps) <= 1e-9 * eps[0]
        assert C[k] @ res.vertex[k] == pytest.approx(res.upper[k], rel=1e-8)
    # The truth is in the polytope, so no direction's value can be below c.z_true.
    assert np.all(res.upper >= C @ z_true - 1e-12)


def test_support_with_duplicate_rows_and_a_degenerate_vertex():
    rng = np.random.default_rng(2)
    A, b, eps, _ = random_problem(rng, m=40, P=6)
    A = np.vstack([A, A[:10]])  # repeated measurements
    b = np.concatenate([b, b[:10]])
    eps = np.full(len(b), eps[0])
    poly = Polytope(A, b, eps)
    C = rng.normal(size=(25, 6))
    res = poly.support(C)
    for k in range(len(C)):
        ref, _ = highs_max(A, b, eps, C[k])
        assert res.upper[k] == pytest.approx(ref, rel=1e-7)


def test_early_stop_gives_an_upper_bound_below_the_threshold():
    rng = np.random.default_rng(3)
    A, b, eps, _ = random_problem(rng)
    poly = Polytope(A, b, eps)
    C = rng.normal(size=(30, A.shape[1]))
    exact = np.array([highs_max(A, b, eps, c)[0] for c in C])
    thr = exact + 0.5 * np.abs(exact)  # every direction is provably below this
    res = Polytope(A, b, eps).support(C, stop_below=thr)
    assert np.all(res.upper >= exact - 1e-9 * np.abs(exact))  # still valid bounds
    assert np.all((res.upper <= thr) | res.exact)
    assert np.any(~res.exact)  # the early stop was used
    assert poly.support(C).upper == pytest.approx(exact, rel=1e-7)


def test_an_inconsistent_bound_names_the_corrupted_row():
    rng = np.random.default_rng(4)
    A, b, eps, _ = random_problem(rng, m=60, P=5)
    assert Polytope(A, b, eps).consistency.consistent
    b = b.copy()
    b[17] += 8 * eps[0]  # one measurement far outside the instrument bound
    cons = Polytope(A, b, eps).consistency
    assert not cons.consistent and cons.scale > 1.0
    assert 17 in [c["row"] for c in cons.conflicts]
    # scale * eps is the smallest consistent bound: just above it, the set is not empty.
    assert Polytope(A, b, eps * cons.scale * (1 + 1e-6)).consistency.consistent
    assert not Polytope(A, b, eps * cons.scale * (1 - 1e-4)).consistency.consistent


def test_unidentifiable_directions_are_unbounded_unless_they_do_not_matter():
    rng = np.random.default_rng(5)
    A, b, eps, _ = random_problem(rng, m=50, P=6)
    A = np.column_stack([A, np.zeros(len(b))])  # a parameter the data cannot see
    poly = Polytope(A, b, eps)
    assert poly.rank == 6
    c_ok = np.concatenate([rng.normal(size=6), [0.0]])
    c_bad = np.concatenate([rng.normal(size=6), [1.0]])
    res = poly.support(np.vstack([c_ok, c_bad]))
    ref, _ = highs_max(A[:, :6], b, eps, c_ok[:6])
    assert res.upper[0] == pytest.approx(ref, rel=1e-7)
    assert res.upper[1] == np.inf and not res.exact[1]


def test_scheffe_factors_are_chi2_and_f_quantiles():
    from scipy import stats

    assert scheffe_factor(0.95, 42, None) == pytest.approx(np.sqrt(stats.chi2.ppf(0.95, 42)))
    assert scheffe_factor(0.9, 10, 50) == pytest.approx(np.sqrt(10 * stats.f.ppf(0.9, 10, 50)))
    assert scheffe_factor(0.95, 1, None) == pytest.approx(1.959964, rel=1e-6)  # pointwise
    with pytest.raises(Exception, match="probability"):
        scheffe_factor(1.5, 3, None)


def test_points_instrument_error_map_is_the_linearised_rigid_fit():
    rng = np.random.default_rng(6)
    targets = default_targets(1.4)
    pose = np.array([0.1, -0.2, 3.0, 0.05, -0.08, 0.1])
    R, t = pose_to_transform(pose)
    pts = targets @ R.T + t
    eta = rng.uniform(-1e-6, 1e-6, size=pts.shape)
    fitted = fit_pose_to_points(targets, (pts + eta)[None])[0]
    G = InstrumentModel("points", targets_platform=targets).pose_error_map(pose[None])[0]
    np.testing.assert_allclose(pose_error(fitted[None], pose[None])[0], G @ eta.ravel(),
                               rtol=0, atol=1e-11)
    # The row bound is the largest |G_i eta| over the box |eta| <= eps, attained at a corner.
    inst = InstrumentModel("points", targets_platform=targets)
    rows = inst.row_bounds(1e-6, pose[None], (True,) * 6, np.ones(6), 1.0)
    np.testing.assert_allclose(rows, 1e-6 * np.abs(G).sum(axis=1))


def test_box_remainder_bounds_quadratic_forms_over_the_polytope():
    rng = np.random.default_rng(7)
    A, b, eps, _ = random_problem(rng, m=60, P=5)
    poly = Polytope(A, b, eps)
    H = rng.normal(size=(3, 5, 5))
    W, exact = poly.box()
    assert np.all(exact)
    bound = box_remainder(H, poly.V, poly.col, W)
    Z = poly.support(rng.normal(size=(200, 5))).vertex  # points of the polytope (vertices)
    quad = 0.5 * np.abs(np.einsum("kp,ipq,kq->ki", Z, 0.5 * (H + np.swapaxes(H, 1, 2)), Z))
    assert np.all(quad <= bound[None, :] * (1 + 1e-9))
