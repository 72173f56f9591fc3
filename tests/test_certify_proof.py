"""The proof of the guaranteed certificate: interval and affine arithmetic, the hexapod's
curvature enclosures, the rigorous linearisation remainder, the branch and bound over the
workspace box; certificates of real calibrations (gains in revolutions, identified frames);
the consistency margin and what a refusal says.

Every enclosure is checked against the function it encloses, sampled densely; every bound
against the true pose errors of the simulated robot.
"""

import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from pincal.certificate import InstrumentModel, Polytope, SearchOptions, structured_poses
from pincal.certificate.intervals import Affine, Interval, Jet, affine_inverse, inverse
from pincal.certificate.remainder import ParameterBounds, rotation_composition_error
from pincal.design import make_design
from pincal.instruments import PoseInstrument
from pincal.mechanisms.hexapod.actuators import WithGains
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.cell_bounds import cell_enclosures, leg_enclosures, tight_basis
from pincal.mechanisms.hexapod.certification import (
    certification_problem,
    certify_calibration,
    certify_hexapod,
    physical_hessians,
    true_pose_errors,
)
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.error_tables import random_error_set
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from pincal.rotations import pose_error, rpy_to_matrix, so3_exp, so3_log

EPS = 1e-5
SEARCH = SearchOptions(samples=150, stat_samples=2000, refine=2, map_resolution=0,
                       hessian_poses=8, prove=False)


@pytest.fixture(autouse=True)
def single_threaded_blas():
    with threadpool_limits(limits=1):
        yield


def _f(x):
    return np.sqrt(1 + np.sin(x) ** 2) / (2 + np.cos(x))


def test_interval_jets_enclose_a_function_and_its_derivatives_over_boxes():
    rng = np.random.default_rng(0)
    h = 1e-4
    for _ in range(100):
        m, r = rng.uniform(-3, 3), rng.uniform(0, 0.5)
        J = Jet.variable(Interval(m, r), 1.0)
        f = ((J.sin() * J.sin() + 1.0).sqrt()) / (J.cos() + 2.0)
        xs = np.linspace(m - r, m + r, 101)
        d2 = (_f(xs + h) - 2 * _f(xs) + _f(xs - h)) / h**2
        assert np.all((f.v.lo <= _f(xs)) & (_f(xs) <= f.v.hi))
        assert np.all((f.d2.lo - 1e-4 <= d2) & (d2 <= f.d2.hi + 1e-4))
    # The enclosure of a point is the point (to rounding).
    J = Jet.variable(Interval(0.7, 0.0), 1.0)
    f = ((J.sin() * J.sin() + 1.0).sqrt()) / (J.cos() + 2.0)
    assert f.v.r < 1e-14 and f.v.m == pytest.approx(_f(0.7), rel=1e-14)


def test_affine_jets_keep_dependencies_and_stay_valid():
    rng = np.random.default_rng(1)
    hh = 1e-4

    def F(x, y):
        return np.sqrt(1 + np.sin(x) ** 2 * y**2) / (2 + np.cos(x * y))

    for _ in range(60):
        c, h = rng.uniform(-2, 2, 2), rng.uniform(0, 0.3, 2)
        X, Y = Affine.variable(c[0], h[0], 0, 2), Affine.variable(c[1], h[1], 1, 2)
        jx = Jet(X, X.constant_like(1.0), X.constant_like(0.0))
        jy = Jet(Y, Y.constant_like(0.0), Y.constant_like(0.0))
        f = ((jx.sin() * jx.sin() * jy * jy + 1.0).sqrt()) * ((jx * jy).cos() + 2.0).recip()
        xs, ys = c[0] + h[0] * rng.uniform(-1, 1, 200), c[1] + h[1] * rng.uniform(-1, 1, 200)
        d2 = (F(xs + hh, ys) - 2 * F(xs, ys) + F(xs - hh, ys)) / hh**2
        v, e2 = f.v.to_interval(), f.d2.to_interval()
        assert np.all((v.lo <= F(xs, ys)) & (F(xs, ys) <= v.hi))
        assert np.all((e2.lo - 1e-4 <= d2) & (d2 <= e2.hi + 1e-4))
    # x - x is exactly 0 in affine arithmetic (intervals would give [-2h, 2h]).
    X = Affine.variable(1.0, 0.5, 0, 1)
    assert (X - X).to_interval().r < 1e-12
    assert (Interval(1.0, 0.5) - Interval(1.0, 0.5)).r >= 1.0


def test_inverse_enclosures_contain_every_inverse():
    rng = np.random.default_rng(2)
    for _ in range(40):
        A0 = rng.normal(size=(5, 5)) + 5 * np.eye(5)
        Ar = np.abs(rng.normal(size=(5, 5))) * 0.05
        G, ok = inverse(Interval(A0, Ar))
        A1, A2 = rng.normal(size=(2, 5, 5)) * 0.05
        Ga, oka = affine_inverse(Affine(A0, np.stack([A1, A2]), Ar * 0.2))
        Gai = Ga.to_interval()
        assert ok and oka
        for _ in range(30):
            M = A0 + rng.uniform(-1, 1, (5, 5)) * Ar
            assert np.all((G.lo <= np.linalg.inv(M)) & (np.linalg.inv(M) <= G.hi))
            e = rng.uniform(-1, 1, 2)
            M = A0 + e[0] * A1 + e[1] * A2 + rng.uniform(-1, 1, (5, 5)) * Ar * 0.2
            assert np.all((Gai.lo <= np.linalg.inv(M)) & (np.linalg.inv(M) <= Gai.hi))
    # A singular box is reported, not guessed.
    _, ok = inverse(Interval(np.eye(3), np.full((3, 3), 0.5)))
    assert not ok


def test_rotation_composition_bound_holds_and_is_tight():
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(5000):
        a, b = rng.normal(size=(2, 3))
        a *= rng.uniform(0, 0.6) / np.linalg.norm(a)
        b *= rng.uniform(0, 0.6) / np.linalg.norm(b)
        err = np.linalg.norm(so3_log(so3_exp(a) @ so3_exp(b)) - a - b)
        ratios.append(err / rotation_composition_error(np.linalg.norm(a), np.linalg.norm(b)))
    assert max(ratios) <= 1.0 and max(ratios) > 0.8


@pytest.mark.parametrize("gains,order", [(False, 2), (True, 2), (False, 1)])
def test_hexapod_curvature_enclosures_contain_finite_differences(seed_geometry, gains, order):
    g = seed_geometry
    if gains:
        g = g.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    em = WithGains(PhysicalModel(g)) if gains else PhysicalModel(g)
    T = tight_basis(g, gains)
    lim = g.workspace_absolute()
    span = lim[:, 1] - lim[:, 0]
    rng = np.random.default_rng(4)
    X = rng.uniform(lim[:, 0], lim[:, 1], size=(6, 6))
    H = np.tile(span * (0.03 if order == 1 else 1 / 16), (6, 1))  # 1/8 wide: a proof's end
    X = np.clip(X, lim[:, 0] + H[0], lim[:, 1] - H[0])
    E = cell_enclosures(g, X, H, gains=gains, order=order)
    assert E.ok.all()

    def c_tight(Q):
        return em.jacobian(em.zero(), inverse_kinematics(g, Q), Q) @ T

    for n in range(len(X)):
        S = X[n] + rng.uniform(-1, 1, size=(20, 6)) * H[n]
        S[:8] = X[n] + rng.choice([-1.0, 1.0], size=(8, 6)) * H[n]  # corners too
        for k in range(6):
            hs = 1e-4 * span[k]
            e = np.zeros(6)
            e[k] = hs
            d2 = (c_tight(S + e) - 2 * c_tight(S) + c_tight(S - e)) / hs**2
            tol = 1e-5 * (np.abs(d2).max() + 1)
            assert np.all(d2 >= E.d2.lo[n, k] - tol) and np.all(d2 <= E.d2.hi[n, k] + tol)
        # ... and the leg quantities over the box.
        s = inverse_kinematics(g, S)
        assert np.all((s >= E.readings.lo[n] - 1e-12) & (s <= E.readings.hi[n] + 1e-12))
    # Small boxes give tight enclosures: the radius is a fraction of the size.
    E0 = cell_enclosures(g, X, H * 0.1, gains=gains, order=order)
    assert np.median(E0.d2.r) < 0.1 * np.median(np.abs(E0.d2.m))


def test_leg_enclosures_contain_the_leg_quantities_and_match_the_full_ones(seed_geometry):
    """The remainder's cheap enclosures (no derivatives) hold every sampled leg length,
    direction, rotation and inverse leg Jacobian over the box, and are exactly those of
    the curvature enclosures (the same formulas)."""
    g = seed_geometry
    lim = g.workspace_absolute()
    span = lim[:, 1] - lim[:, 0]
    rng = np.random.default_rng(8)
    X = rng.uniform(lim[:, 0], lim[:, 1], size=(5, 6))
    H = np.tile(span * 0.05, (5, 1))
    E = leg_enclosures(g, X, H)
    assert E.ok.all() and E.d2 is None
    rev = g.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    for geo, gains, width in ((g, False, 1.0), (g, False, 0.0), (rev, True, 1.0), (g, False, 6.0)):
        a_all = leg_enclosures(geo, X, H * width)
        b_all = cell_enclosures(geo, X, H * width, gains=gains, order=1)
        np.testing.assert_array_equal(a_all.ok, b_all.ok)  # (6x: some boxes not ok)
        for name in ("G", "lengths", "readings", "u", "R"):
            a, b = getattr(a_all, name), getattr(b_all, name)
            ok = a_all.ok
            np.testing.assert_allclose(a.m[ok], b.m[ok], rtol=1e-12, atol=0, err_msg=name)
            np.testing.assert_allclose(a.r[ok], b.r[ok], rtol=1e-9, atol=1e-300, err_msg=name)
    for n in range(len(X)):
        S = X[n] + rng.uniform(-1, 1, size=(50, 6)) * H[n]
        R = rpy_to_matrix(S[:, 3:])
        aR = np.einsum("nij,kj->nki", R, g.a_platform)
        v = aR + S[:, None, :3] - g.b_base
        lengths = np.linalg.norm(v, axis=-1)
        u = v / lengths[..., None]
        G = np.linalg.inv(np.concatenate([u, np.cross(aR, u)], axis=-1))
        for iv, x in ((E.lengths, lengths), (E.u, u), (E.R, R), (E.G, G),
                      (E.readings, inverse_kinematics(g, S))):
            assert np.all((x >= iv.lo[n] - 1e-12) & (x <= iv.hi[n] + 1e-12))


def test_physical_hessians_with_gains_match_finite_differences(seed_geometry):
    g = seed_geometry.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    rng = np.random.default_rng(5)
    lim = g.workspace_absolute()
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(4, 6))
    s = inverse_kinematics(g, Q)
    H = physical_hessians(g, s, Q, gains=True)
    em = WithGains(PhysicalModel(g))
    for k, h in ((0, 1e-5), (17, 1e-5), (44, 1e-5 / np.max(np.abs(s)))):
        d = np.zeros(48)
        d[k] = h
        dJ = (em.jacobian(d, s, em.predict(d, s, initial=Q))
              - em.jacobian(-d, s, em.predict(-d, s, initial=Q))) / (2 * h)
        np.testing.assert_allclose(H[..., k], dJ, rtol=1e-4, atol=1e-6 * np.abs(dJ).max())


@pytest.fixture(scope="module")
def small_case(seed_geometry):
    """The seed robot calibrated from 48 poses over its workspace with bounded noise, and
    certified over a quarter of it (a fast proof)."""
    g = seed_geometry
    rng = np.random.default_rng(7)
    L = g.characteristic_length()
    with threadpool_limits(limits=1):
        poses = make_design(hexapod_design_space(g), "random", 48, rng).poses
        actual = random_error_set(1e-3, rng).actual(g)
        sim = simulate_measurements(g, actual, poses, PoseInstrument(EPS / np.sqrt(3), L, "uniform"),
                                    rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = calibrate_hexapod(g, sim.measurements, method="linf")
    small = res.calibrated.replace(workspace=g.workspace * 0.25)
    return small, actual, sim, res


@pytest.mark.slow
def test_branch_and_bound_proves_a_bound_above_every_pose(small_case):
    """The proven bound is above the pointwise certificate at every pose (random, corners,
    edges) and above the true error; it is within the tolerance of the attained one."""
    g, actual, sim, res = small_case
    opts = SearchOptions(samples=100, map_resolution=0, tolerance=0.15, prove_time=60)
    cert = certify_hexapod(g, sim.measurements, instrument="pose", bound=EPS, confidence=None,
                           options=opts)
    G = cert.guaranteed
    assert G.status == "certified", G.message
    assert "whole workspace box" in G.search["guarantee"]
    assert "proven over the whole workspace box" in str(cert)
    lim = g.workspace_absolute()
    rng = np.random.default_rng(8)
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(600, 6))
    edges = np.repeat(lim.mean(axis=1)[None], 60, axis=0)
    for k in range(60):  # points on edges of the box: all coordinates but one at a bound
        edges[k] = lim[np.arange(6), rng.integers(0, 2, 6)]
        j = k % 6
        edges[k, j] = rng.uniform(*lim[j])
    Q = np.vstack([structured_poses(lim, hexapod_design_space(g).feasible), Q, edges])
    pw = G.pointwise(Q)
    for group, idx in (("position", slice(0, 3)), ("orientation", slice(3, 6))):
        gb = G.groups[group]
        assert gb.proven and gb.proof_complete
        assert np.max(pw[:, idx]) <= gb.bound
        # complete: within the tolerance of the attained value, remainder included on
        # both sides (the proof's target is the certificate's value at a pose)
        assert gb.attained <= gb.bound <= 1.15 * gb.attained * (1 + 1e-9)
    e = np.abs(true_pose_errors(g, actual, Q))
    assert np.all(e <= pw)
    assert np.max(e[:, :3]) <= G.bound("position") and np.max(e[:, 3:]) <= G.bound("orientation")
    pf = G.search["proof"]
    assert pf["cells_evaluated"] > 1 and pf["stopped_by"] == "target reached"
    for group in ("position", "orientation"):
        assert pf["attained_si"][group] <= G.groups[group].attained * (1 + 1e-9)


def test_the_proofs_attained_value_is_the_certificates_at_that_pose(small_case, monkeypatch):
    """The proof compares its cells with the value attained at its best pose; that value
    must be the certificate's there (exact LPs, their remainder), not one from corner LPs
    stopped early: their larger linear bounds gave a larger remainder, so a proof could
    reach its target with the reported gap above 1 + tolerance (1.201 in the study)."""
    import pincal.certificate.branch_bound as bbm

    g, _, sim, _ = small_case
    seen = {}
    original = bbm.prove_maximum

    def spy(poly, problem, options=None, **kw):
        seen.update(poly=poly, problem=problem, remainder=kw["remainder"])
        return original(poly, problem, options, **kw)

    monkeypatch.setattr(bbm, "prove_maximum", spy)
    opts = SearchOptions(samples=100, map_resolution=0, prove_cells=300)
    cert = certify_hexapod(g, sim.measurements, instrument="pose", bound=EPS, confidence=None,
                           options=opts)
    pf = cert.guaranteed.search["proof"]
    for group in ("position", "orientation"):
        assert 0 < pf["attained_si"][group] <= cert.guaranteed.groups[group].attained * (1 + 1e-9)
    # Corner LPs stopped early (a threshold above every value), then the point's value.
    poly, problem, remainder = seen["poly"], seen["problem"], seen["remainder"]
    bb = bbm._BranchAndBound(poly, problem, bbm.BranchAndBoundOptions(), remainder)
    lim = np.asarray(problem.bounds)
    bb.threshold = np.full(6, 1.0)
    key = np.array([[bbm._RES // 3, bbm._RES // 2, bbm._RES // 5, bbm._RES // 2, bbm._RES // 4,
                     bbm._RES // 2]], dtype=np.int64)
    k = int(bb.eval_points(key)[0])
    q = bb.points[k][None]
    C = problem.directions(q)
    full = poly.support(np.stack([C, -C], axis=2).reshape(-1, C.shape[-1]))
    up = full.upper.reshape(6, 2).max(axis=1)
    assert np.any(bb.f_up[k] > 1.01 * up)  # the stopped LPs' bounds are looser
    lo = full.lower.reshape(6, 2).max(axis=1)
    rem = remainder(q, np.zeros_like(q), up[None])[0]
    for idx in ([0, 1, 2], [3, 4, 5]):
        assert bb.point_value(k, idx) == pytest.approx(float(np.max(lo[idx] + rem[idx])), rel=1e-9)
    assert np.all(bb.f_up[k] >= up) and np.all(bb.f_lo[k] <= up)  # still bounds
    assert np.all((lim[:, 0] <= q[0]) & (q[0] <= lim[:, 1]))



def test_rigorous_remainder_covers_the_exact_errors_at_the_polytopes_vertices(small_case):
    """At vertices of the consistent set, the exact (forward kinematics) pose error and
    measured rows differ from the linear model by less than the remainder bounds."""
    g, actual, sim, res = small_case
    pr = certification_problem(g, sim.measurements)
    inst = InstrumentModel("pose")
    rows = inst.row_bounds(EPS, pr.measured_poses, pr.components, pr.weights, pr.rot_weight)
    poly = Polytope(pr.A, pr.b, rows)
    pb = ParameterBounds(poly)
    rho_rows = pr.row_remainder(pb, np.zeros(len(sim.measurements)))
    em = PhysicalModel(g)
    s = sim.measurements.readings
    x0 = forward_kinematics(g, s).poses
    J = em.jacobian(em.zero(), s, x0)
    lim = g.workspace_absolute()
    rng = np.random.default_rng(9)
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(20, 6))
    lin = np.max(np.abs(np.einsum("nip,kp->nik", pr.directions(Q), poly.support(
        rng.normal(size=(30, 42))).vertex)), axis=2)
    rho_q = pr.cell_remainder(Q, np.zeros_like(Q), lin * 1.5 + 1e-9, pb)
    worst_rows = worst_q = 0.0
    for z in poly.support(rng.normal(size=(30, 42))).vertex:
        truth = em.geometry(z)
        nl_rows = ((pose_error(forward_kinematics(truth, s, initial_poses=x0).poses, x0) - J @ z)
                   * pr.weights)[:, np.asarray(pr.components)].reshape(-1)
        worst_rows = max(worst_rows, float(np.max(np.abs(nl_rows) / rho_rows)))
        exact = true_pose_errors(g, truth, Q)
        nl_q = exact - np.einsum("nip,p->ni", pr.directions(Q), z)
        worst_q = max(worst_q, float(np.max(np.abs(nl_q) / rho_q)))
    assert worst_rows <= 1.0 and worst_q <= 1.0
    assert np.max(rho_rows / rows) < 0.1  # and small: the certificate stays informative


def test_the_remainder_over_cells_from_local_anchors_is_smaller_and_covers(small_case,
                                                                          monkeypatch):
    """Over small cells the remainder starts from an anchor pose near the cell (shared by
    the cells around it): never larger than from the fixed anchors, smaller on most cells,
    and still above the exact nonlinear error sampled over each cell."""
    from pincal.mechanisms.hexapod import certification as hc

    g, actual, sim, res = small_case
    pr = certification_problem(g, sim.measurements)
    rows = InstrumentModel("pose").row_bounds(EPS, pr.measured_poses, pr.components,
                                              pr.weights, pr.rot_weight)
    poly = Polytope(pr.A, pr.b, rows)
    lim = g.workspace_absolute()
    span = lim[:, 1] - lim[:, 0]
    rng = np.random.default_rng(10)
    C = rng.uniform(lim[:, 0] + span / 8, lim[:, 1] - span / 8, size=(12, 6))
    H = np.tile(span / 16, (12, 1))
    Z = poly.support(rng.normal(size=(30, 42))).vertex
    S = C[:, None] + rng.choice([-1.0, 1.0, 0.0], size=(12, 8, 6)) * H[:, None]
    dirs = pr.directions(S.reshape(-1, 6))
    lin = np.max(np.abs(np.einsum("nip,kp->nik", dirs, Z)), axis=2).reshape(12, 8, 6)
    lin = lin.max(axis=1) * 1.5 + 1e-9
    local = pr.cell_remainder(C, H, lin, ParameterBounds(poly))
    # The leg vectors' bound over each cell holds at every sampled pose and vertex (the
    # remainder's other terms would hide a wrong one).
    rem = pr.cell_remainder.__self__
    E = rem.legs(C, H)
    Nperp = rem.perp_bounds(ParameterBounds(poly), C, H, E.u, E.R)
    Sf = S.reshape(-1, 6)
    Rs = rpy_to_matrix(Sf[:, 3:])
    v = np.einsum("nij,kj->nki", Rs, g.a_platform) + Sf[:, None, :3] - g.b_base
    Fp = rem._perp_functionals(Rs, v / np.linalg.norm(v, axis=-1, keepdims=True))
    exact = np.linalg.norm(np.einsum("nlcp,kp->nklc", Fp, Z), axis=-1).max(axis=1)
    assert np.all(exact.reshape(12, 8, 6) <= Nperp[:, None] * (1 + 1e-9))
    assert np.max(exact.reshape(12, 8, 6).max(axis=1) / Nperp) > 0.3  # and not vacuous
    monkeypatch.setattr(hc._Remainder, "_local_anchors",
                        lambda self, b, c0, h: (np.full((len(c0), 6), np.inf),
                                                np.zeros((len(c0), 6, 3)),
                                                np.zeros((len(c0), 3, 3))))
    fixed = pr.cell_remainder(C, H, lin, ParameterBounds(poly))
    assert np.all(local <= fixed * (1 + 1e-12))
    assert np.median(local / fixed) < 0.9
    em = PhysicalModel(g)
    worst = 0.0
    for z in Z:
        exact = true_pose_errors(g, em.geometry(z), S.reshape(-1, 6))
        nl = np.abs(exact - np.einsum("nip,p->ni", dirs, z)).reshape(12, 8, 6)
        worst = max(worst, float(np.max(nl / local[:, None])))
    assert worst <= 1.0


def test_the_curvatures_centre_norm_is_bounded_by_the_smaller_box(small_case):
    """``‖mid‖_P`` without LPs: the smaller of the box in the mechanism's basis and the
    principal box of the polytope -- never below the LP value, never above either box."""
    import pincal.certificate.branch_bound as bbm

    g, actual, sim, res = small_case
    pr = certification_problem(g, sim.measurements)
    rows = InstrumentModel("pose").row_bounds(EPS, pr.measured_poses, pr.components,
                                              pr.weights, pr.rot_weight)
    poly = Polytope(pr.A, pr.b, rows)
    bb = bbm._BranchAndBound(poly, pr, bbm.BranchAndBoundOptions(), None)
    lim = g.workspace_absolute()
    rng = np.random.default_rng(12)
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(4, 6))
    mid = pr.cell_curvature(Q, np.zeros_like(Q)).mid  # (4, 6, 6, Pb) curvatures at poses
    got = bb._mid_norm(mid)
    box = np.abs(mid) @ bb.Z
    flat = mid.reshape(-1, mid.shape[-1]) @ bb.basis
    r = poly.support(np.vstack([flat, -flat]))
    exact = np.maximum(r.upper[: len(flat)], r.upper[len(flat):]).reshape(got.shape)
    assert np.all(got >= exact * (1 - 1e-9)) and np.all(got <= box * (1 + 1e-12))
    assert np.mean(got < 0.99 * box) > 0.6  # the principal box is mostly the smaller (97 % here)


def test_a_bound_near_the_smallest_consistent_one_warns_with_both_numbers(small_case):
    g, actual, sim, res = small_case
    pr = certification_problem(g, sim.measurements)
    probe = Polytope(pr.A, pr.b, InstrumentModel("pose").row_bounds(
        EPS, pr.measured_poses, pr.components, pr.weights, pr.rot_weight))
    smallest = EPS * probe.consistency.scale
    from pincal.certificate import certify_problem

    for eps, warned in ((1.5 * smallest, True), (2.5 * smallest, False)):
        G = certify_problem(pr, InstrumentModel("pose"), bound=eps, confidence=None,
                            options=SearchOptions(samples=50, map_resolution=0, prove=False)
                            ).guaranteed
        assert G.min_consistent_bound == pytest.approx(smallest, rel=1e-6)
        text = " ".join(G.warnings)
        assert bool(G.warnings) == warned, text
        if warned:
            assert f"{eps * 1e3:.4g} mm" in text and f"{smallest * 1e3:.4g} mm" in text
            assert "factor 2" in text


def test_a_refusal_says_what_would_make_it_certifiable(seed_geometry):
    """A small robot measured coarsely: the consistent parameters spread too far for a
    linear certificate; it says by how much the instrument falls short and which
    combination of parameters the poses do not separate."""
    g = seed_geometry.replace(a_platform=seed_geometry.a_platform * 0.05,
                              b_base=seed_geometry.b_base * 0.05,
                              home_pose=seed_geometry.home_pose * np.array([1, 1, 0.05, 1, 1, 1]),
                              leg_offsets=seed_geometry.leg_offsets * 0.05,
                              stroke=(-0.045, 0.045),
                              workspace=seed_geometry.workspace * np.array([[0.05], [0.05], [0.05],
                                                                           [1], [1], [1]]))
    rng = np.random.default_rng(10)
    L = g.characteristic_length()
    eps = 3e-5
    poses = make_design(hexapod_design_space(g), "random", 48, rng).poses
    actual = random_error_set(1e-3, rng).actual(g)
    sim = simulate_measurements(g, actual, poses, PoseInstrument(eps / np.sqrt(3), L, "uniform"), rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(g, sim.measurements, method="ls")
    G = certify_calibration(res, sim.measurements, instrument="pose", bound=eps, confidence=None,
                            options=SEARCH).guaranteed
    assert G.status == "nonlinear"
    assert any("times more accurate" in a for a in G.advice)
    assert any("least determined parameter combination" in a for a in G.advice)
    assert "times more accurate" in G.message
    assert G.message.count("times the instrument bound") == 1  # said once, with the row


def test_gains_in_revolutions_give_finite_bounds_that_hold(seed_geometry):
    """Issue 13: readings in motor revolutions, 5 mm/rev gains identified by calibrate: the
    certificate re-linearises with the gains (48 parameters), is finite, and the true
    errors at fresh poses stay below it under bounded noise."""
    nominal = seed_geometry.replace(reading_unit="rev", gains=np.full(6, 0.005),
                                    stroke=(-180.0, 180.0))
    rng = np.random.default_rng(11)
    actual = random_error_set(1e-3, rng).actual(nominal)
    actual = actual.replace(gains=nominal.gain_values * (1 + 0.02 * rng.uniform(-1, 1, 6)))
    L = nominal.characteristic_length()
    poses = make_design(hexapod_design_space(nominal), "random", 48, rng).poses
    sim = simulate_measurements(nominal, actual, poses, PoseInstrument(EPS / np.sqrt(3), L, "uniform"),
                                rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(nominal, sim.measurements, method="linf", gains=True)
    cert = certify_calibration(res, sim.measurements, instrument="pose", bound=EPS,
                               confidence=0.95, options=SEARCH)
    G, S = cert.guaranteed, cert.statistical
    assert G.status == "certified" and S.status == "certified", G.message
    assert G.n_parameters == 48 and G.identifiable == (48, 48, 0)
    assert 0 < G.bound("position") < 1e-3 and np.isfinite(S.bound("position"))
    lim = nominal.workspace_absolute()
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(2000, 6))
    Q = np.vstack([structured_poses(lim, hexapod_design_space(nominal).feasible),
                   Q[hexapod_design_space(nominal).feasible(Q)]])
    e = np.abs(true_pose_errors(res.calibrated, actual, Q))
    assert np.max(e[:, :3]) <= G.bound("position") and np.max(e[:, 3:]) <= G.bound("orientation")
    # Without the gains in the model the identified gain errors would be ignored: the
    # certificate of the same calibration re-linearised without them is a different (and
    # here invalid) statement -- the 42-parameter problem has different rows.
    assert certification_problem(res.calibrated, sim.measurements, gains=True).A.shape[1] == 48


@pytest.mark.parametrize("frames", [(), ("instrument", "target")])
def test_the_consistent_set_is_built_in_the_instrument_frame(seed_geometry, frames):
    """The instrument's error bound holds per component in its own frame: the certificate's
    rows must be the instrument's, not the fit's base-frame rows (a box rotated by the
    instrument's rotation reaches sqrt(3) times further per component). At the true
    geometry the rows' right-hand sides are the noise itself, so each is within the bound."""
    rng = np.random.default_rng(5)
    I = np.array([1.5, -2.0, 0.4, 0.5, -0.4, 0.9])  # a tracker turned about every axis
    truth = seed_geometry.replace(instrument_T_base=I)
    L = seed_geometry.characteristic_length()
    poses = make_design(hexapod_design_space(seed_geometry), "random", 30, rng).poses
    sim = simulate_measurements(truth, truth, poses, PoseInstrument(EPS / np.sqrt(3), L, "uniform"),
                                rng)
    problem = certification_problem(truth, sim.measurements, rot_weight=L,
                                    identified_frames=frames,
                                    nominal=truth if frames else None)
    pos = np.isin(problem.row_component, [0, 1, 2])
    assert np.max(np.abs(problem.b[pos])) <= EPS * (1 + 1e-9)
    assert np.max(np.abs(problem.b[~pos])) <= EPS * (1 + 1e-9)  # rows weighted by L
    # The same noise seen in the base frame exceeds the bound per component.
    from pincal.error_models.frames import to_base_frame

    noise = pose_error(sim.measurements.poses, _observed(truth, sim))
    assert np.max(np.abs(to_base_frame(noise, I)[:, :3])) > 1.2 * EPS


def _observed(g, sim):
    from pincal.error_models.frames import observed_poses

    return observed_poses(sim.true_poses, g.instrument_T_base, g.output_T_target)


def test_invertibility_proofs_do_not_depend_on_the_robots_size(seed_geometry):
    """A robot 30 times smaller (same shape, the workspace's translations scaled with it)
    has the same leg Jacobians up to the units of their rotation columns; the proof that
    they are invertible over a box must not depend on that (it did: the small robot's boxes
    of a quarter of the workspace were all refused, the seed robot's all accepted). The
    enclosures of the inverses contain every sampled inverse, for both."""
    g = seed_geometry
    f = 1.0 / 32
    small = g.replace(a_platform=g.a_platform * f, b_base=g.b_base * f,
                      home_pose=g.home_pose * np.array([f, f, f, 1, 1, 1]),
                      leg_offsets=g.leg_offsets * f, stroke=(g.stroke[0] * f, g.stroke[1] * f),
                      workspace=g.workspace * np.array([[f], [f], [f], [1], [1], [1]]))
    rng = np.random.default_rng(12)
    for robot in (g, small):
        lim = robot.workspace_absolute()
        span = lim[:, 1] - lim[:, 0]
        h = np.tile(span / 8, (8, 1))
        C = lim[:, 0] + h + rng.uniform(0, 1, (8, 6)) * (span - 2 * h)
        E = cell_enclosures(robot, C, h)
        assert E.ok.all()
        for n in range(len(C)):
            Q = C[n] + rng.uniform(-1, 1, size=(50, 6)) * h[n]
            R = rpy_to_matrix(Q[:, 3:])
            aR = np.einsum("nij,kj->nki", R, robot.a_platform)
            v = aR + Q[:, None, :3] - robot.b_base
            u = v / np.linalg.norm(v, axis=-1, keepdims=True)
            G = np.linalg.inv(np.concatenate([u, np.cross(aR, u)], axis=-1))
            assert np.all((E.G.lo[n] <= G) & (G <= E.G.hi[n]))
    # Column scaling by powers of two leaves an interval inverse's verdict unchanged.
    A0 = rng.normal(size=(6, 6)) + 4 * np.eye(6)
    D = np.diag(2.0 ** np.array([0, 0, 0, -6, -6, -6]))
    A = Interval(A0, np.full((6, 6), 0.02))
    G1, ok1 = inverse(A)
    G2, ok2 = inverse(Interval(A0 @ D, np.full((6, 6), 0.02) @ D))
    assert ok1 and ok2
    np.testing.assert_allclose(G2.m, np.linalg.inv(D) @ G1.m, rtol=1e-12)


def test_a_certificate_without_the_proof_says_so(small_case):
    """prove=False printed "guaranteed: certified; position <= ..." like a proven one."""
    g, actual, sim, res = small_case
    cert = certify_hexapod(g, sim.measurements, instrument="pose", bound=EPS, confidence=None,
                           options=SEARCH)
    assert cert.guaranteed.status == "certified"
    assert "proven at the searched poses only, not between them" in str(cert)
    assert "whole workspace box" not in str(cert)


def test_a_proof_without_a_commandable_corner_writes_its_certificate(small_case, tmp_path):
    """With every corner of the box outside the stroke and a one-cell budget the proof
    attains nothing: its record says so (None), the certificate is still written (it had
    failed on a non-finite number) and keeps the search's attained value."""
    import itertools
    import json

    import pincal

    g, _, sim, _ = small_case
    corners = np.array(list(itertools.product(*g.workspace_absolute())))
    m = 0.98 * np.min(np.max(np.abs(inverse_kinematics(g, corners)), axis=1))
    narrow = g.replace(stroke=(-m, m))
    cert = certify_hexapod(narrow, sim.measurements, instrument="pose", bound=EPS,
                           confidence=None,
                           options=SearchOptions(samples=100, map_resolution=0, prove_cells=1))
    G = cert.guaranteed
    assert G.status == "certified"
    pf = G.search["proof"]
    assert pf["attained_si"] == {"position": None, "orientation": None}
    assert pf["attained_pose_si"] == {"position": None, "orientation": None}
    for gb in G.groups.values():
        assert 0 < gb.attained <= gb.bound
    pincal.write_certificate(cert, tmp_path)
    record = json.loads((tmp_path / "certificate.json").read_text())
    assert "proof" in json.dumps(record)


def test_a_box_too_large_for_the_enclosures_is_split_not_an_error(small_case):
    """A box whose leg lengths' affine range reaches zero made the enclosures raise, and
    certify crashed on a workspace 1.6 times the seed robot's; such a box is now marked not
    ok (to be split), the other boxes of the batch unchanged."""
    _, _, sim, res = small_case
    g = res.calibrated.replace(workspace=res.calibrated.workspace * 1.6)
    lim = g.workspace_absolute()
    c0, h = lim.mean(axis=1), 0.5 * (lim[:, 1] - lim[:, 0])
    boxes_c, boxes_h = np.array([c0, c0]), np.array([h, 0.01 * h])
    for enclose in (cell_enclosures, leg_enclosures):
        E = enclose(g, boxes_c, boxes_h)
        alone = enclose(g, boxes_c[1:], boxes_h[1:])
        assert not E.ok[0] and E.ok[1]
        np.testing.assert_array_equal(E.G.m[1], alone.G.m[0])
        np.testing.assert_array_equal(E.lengths.r[1], alone.lengths.r[0])
    cert = certify_hexapod(g, sim.measurements, instrument="pose", bound=EPS, confidence=None,
                           options=SearchOptions(samples=100, map_resolution=0, prove_cells=3))
    assert cert.guaranteed.status == "certified"
