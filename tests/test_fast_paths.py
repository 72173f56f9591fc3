"""The fast paths give the plain paths' results.

* L∞ by exchange (constraint generation + dual simplex) = the full LP optimum,
  on random and adversarial instances (rank-deficient, duplicated rows,
  outliers, consistent systems, near-duplicate rows of dense trajectories);
* batched forward kinematics = the reference Newton iteration, across chunk
  boundaries and with its LAPACK fallback forced;
* the vectorised placement Jacobian = the per-parameter loop.

No timing is asserted here; tools/bench.py measures speed.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.optimize import linprog

import pincal.identify.solvers as S
from pincal.exceptions import PincalWarning, UsageError
from pincal.identify.exchange import ExchangeError, chebyshev_exchange
from pincal.identify.solvers import EXCHANGE_MIN_ROWS, solve


def linf_dual_value(A, b):
    """max b.l s.t. A^T l = 0, |l|_1 <= 1: the L∞ optimum by strong duality (HiGHS)."""
    m = len(b)
    res = linprog(np.concatenate([-b, b]), A_eq=np.hstack([A.T, -A.T]), b_eq=np.zeros(A.shape[1]),
                  A_ub=np.ones((1, 2 * m)), b_ub=[1.0], bounds=(0, None), method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    assert res.status == 0
    return -res.fun


def assert_same_optimum(A, b, sol, *, rel=1e-8, dual=True):
    """``sol`` is optimal: its objective is its true max residual, equals the full LP's
    (HiGHS) and the dual value, to ``rel`` plus the rounding floor of the data."""
    floor = 1e-11 * float(np.max(np.abs(b)))
    assert sol.objective == np.max(np.abs(b - A @ sol.x))  # recomputed over every row
    full = solve(A, b, method="linf", solver="highs", strategy="full")
    assert full.strategy == "full"
    np.testing.assert_allclose(sol.objective, full.objective, rtol=rel, atol=floor)
    if not dual:
        return
    A_s, b_s, _, beta = S.scale_problem(A, b)  # HiGHS is accurate on the scaled dual only
    np.testing.assert_allclose(sol.objective, linf_dual_value(A_s, b_s) * beta, rtol=rel, atol=floor)


def exchange(A, b, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", PincalWarning)  # a silent fallback would hide a failure
        sol = solve(A, b, method="linf", strategy="exchange", **kw)
    assert sol.strategy == "exchange" and sol.solver == "exchange" and sol.optimal
    # The dual value is a lower bound up to rounding (its dual residual is ~1e-14).
    assert sol.info["lower_bound"] <= sol.objective * (1 + 1e-10) + 1e-300
    return sol


@pytest.mark.parametrize("seed", range(4))
def test_exchange_equals_full_lp_on_random_problems(seed):
    rng = np.random.default_rng(seed)
    m, P = int(rng.integers(300, 3000)), int(rng.integers(3, 45))
    A = rng.normal(size=(m, P)) * 10.0 ** rng.uniform(-3, 1, P)  # m and rad columns
    b = A @ rng.normal(size=P) * 1e-3 + rng.normal(0, 1e-4, m)
    assert_same_optimum(A, b, exchange(A, b))


@pytest.mark.parametrize("seed", range(3))
def test_exchange_warm_start_gives_the_same_optimum_in_fewer_steps(seed):
    """An iterated fit re-solves a nearby LP: starting from the previous reference must
    not change the optimum, and a stale or invalid reference must be ignored."""
    rng = np.random.default_rng(seed)
    m, P = 1200, 30
    A = rng.normal(size=(m, P)) * 10.0 ** rng.uniform(-2, 1, P)
    b = A @ rng.normal(size=P) * 1e-3 + rng.normal(0, 1e-4, m)
    first = exchange(A, b)
    assert first.reference is not None and len(first.reference[0]) == P + 1
    A2 = A * (1 + 1e-4 * rng.normal(size=A.shape))  # the next linearisation
    b2 = b + 1e-6 * rng.normal(size=m)
    cold = exchange(A2, b2)
    warm = exchange(A2, b2, warm_start=first.reference)
    assert warm.info["warm_start"] and not cold.info["warm_start"]
    assert_same_optimum(A2, b2, warm, dual=False)
    np.testing.assert_allclose(warm.objective, cold.objective, rtol=1e-9)
    assert warm.iterations < cold.iterations / 3
    # Wrong length, out-of-range rows, repeated rows; the optimal reference with one sign
    # flipped (a multiplier turns negative) or all of them (dual feasible, negative level):
    ref, sgn = cold.reference
    one_flipped = sgn.copy()
    one_flipped[0] *= -1
    for bad in [(ref[:-1], sgn[:-1]), (ref + m, sgn), (np.full_like(ref, ref[0]), sgn),
                (ref, one_flipped), (ref, -sgn)]:
        sol = exchange(A2, b2, warm_start=bad)
        assert not sol.info["warm_start"]
        np.testing.assert_allclose(sol.objective, cold.objective, rtol=1e-9)


def test_exchange_warm_start_from_a_nearly_singular_reference_is_refused():
    """A column that became a copy of another (to 1e-12): the old reference is nearly
    singular now; the warm start must not skip the rank reduction the cold start does."""
    for seed in range(40):
        rng = np.random.default_rng(seed)
        A = rng.standard_normal((40, 3))
        b = rng.standard_normal(40)
        A2 = A.copy()
        A2[:, 2] = A2[:, 1] + 1e-12 * rng.standard_normal(40)
        A1 = A2.copy()
        A1[:, 2] = A2[:, 1] + 1e-3 * rng.standard_normal(40)
        prev = chebyshev_exchange(A1, b)
        cold = chebyshev_exchange(A2, b)
        warm = chebyshev_exchange(A2, b, warm_start=(prev.reference, prev.signs))
        assert not warm.info["warm_start"]
        assert warm.certified and warm.rank == cold.rank == 2
        np.testing.assert_allclose(warm.upper, cold.upper, rtol=1e-9)


def test_exchange_on_rank_deficient_problems(rng):
    A = rng.normal(size=(1500, 20))
    b = rng.normal(size=1500)
    for M in (np.hstack([A, A[:, :3]]),                          # duplicated columns
              np.hstack([A, np.zeros((1500, 2))]),               # zero columns
              rng.normal(size=(1500, 6)) @ rng.normal(size=(6, 20))):  # rank 6 of 20
        sol = exchange(M, b)
        assert sol.info["rank"] == np.linalg.matrix_rank(M)
        assert_same_optimum(M, b, sol)


def test_exchange_on_duplicated_and_shuffled_rows(rng):
    A = rng.normal(size=(1200, 15))
    b = rng.normal(size=1200)
    base = exchange(A, b).objective
    Ad, bd = np.repeat(A, 4, axis=0), np.repeat(b, 4)
    perm = rng.permutation(len(bd))
    for M, v in ((Ad, bd), (Ad[perm], bd[perm])):
        sol = exchange(M, v)
        assert_same_optimum(M, v, sol)
        np.testing.assert_allclose(sol.objective, base, rtol=1e-12, atol=0)


def test_exchange_with_outliers(rng):
    A = rng.normal(size=(2000, 12))
    b = A @ rng.normal(size=12) + rng.normal(0, 1e-3, 2000)
    rows = rng.choice(2000, 7, replace=False)
    b[rows] += rng.choice([-1, 1], 7) * rng.uniform(1e2, 1e4, 7)
    sol = exchange(A, b)
    assert_same_optimum(A, b, sol)
    # The minimax fit is pinned by the outliers: they are among its largest residuals.
    r = np.abs(b - A @ sol.x)
    assert r[rows].max() == pytest.approx(sol.objective, rel=1e-12)


def test_exchange_on_degenerate_problems(rng):
    # Integer data: many ties at the optimum (degenerate vertices, Bland's rule).
    A = rng.integers(-2, 3, size=(2000, 10)).astype(float)
    b = rng.integers(-3, 4, size=2000).astype(float)
    assert_same_optimum(A, b, exchange(A, b))
    # Consistent system: optimum 0 to rounding.
    A = rng.normal(size=(1500, 20))
    sol = exchange(A, A @ rng.normal(size=20))
    assert sol.objective < 1e-12
    # All-zero right-hand side, fewer rows than parameters, exactly P + 1 rows.
    assert exchange(A, np.zeros(1500)).objective == 0.0
    assert exchange(A[:15], rng.normal(size=15)).objective < 1e-12
    b = rng.normal(size=21)
    assert_same_optimum(A[:21], b, exchange(A[:21], b))


def test_exchange_on_ill_conditioned_polynomial_fits():
    t = np.linspace(-1, 1, 5000)
    V = np.vander(t, 12)
    sol = exchange(V, np.abs(t))
    # (HiGHS's simplex on the dual of this ill-conditioned LP stops ~2e-7 short; the primal
    # LP and the alternation property check the optimum instead.)
    assert_same_optimum(V, np.abs(t), sol, dual=False)
    # Chebyshev alternation: an optimal fit with P unknowns touches the maximum >= P + 1 times.
    r = np.abs(t) - V @ sol.x
    extreme = np.abs(r) >= sol.objective * (1 - 1e-9)
    assert np.count_nonzero(np.diff(np.sign(r[extreme])) != 0) >= 12


def test_exchange_on_dense_trajectory_calibration_data(seed_geometry):
    """Neighbouring poses of a tracker trajectory give near-duplicate rows."""
    from pincal.identify.problem import build_problem, row_weights
    from pincal.mechanisms.hexapod.error_models import PhysicalModel
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
    from pincal.rotations import pose_error

    rng = np.random.default_rng(7)
    s_ = np.linspace(0, 1, 600)[:, None]
    lim = seed_geometry.workspace
    poses = seed_geometry.home_pose + 0.8 * lim[:, 1] * np.sin(2 * np.pi * s_ * rng.uniform(0.5, 2, 6)
                                                               + rng.uniform(0, 6, 6))
    m = PhysicalModel(seed_geometry)
    actual = m.geometry(rng.normal(0, 1e-3, 42))
    s = inverse_kinematics(seed_geometry, poses)
    meas = forward_kinematics(actual, s).poses + rng.normal(0, 1e-5, (600, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    pred = forward_kinematics(seed_geometry, s).poses
    prob = build_problem(pose_error(meas, pred), m.jacobian(m.zero(), s, pred),
                         weights=row_weights(1.4), parameter_names=m.parameter_names)
    sol = exchange(prob.A, prob.b)
    assert sol.info["working_set"] < prob.A.shape[0]
    assert_same_optimum(prob.A, prob.b, sol)
    # proxsuite's full LP (interior point + vertex polish) is only ~1e-6 accurate on such
    # near-duplicate rows; the exchange is never worse than it.
    prox = solve(prob.A, prob.b, method="linf", solver="proxsuite", strategy="full")
    assert sol.objective <= prox.objective * (1 + 1e-12)


def test_exchange_certificate_brackets_the_optimum(rng):
    A = rng.normal(size=(3000, 25))
    b = rng.normal(size=3000)
    A_s, b_s, _, _ = S.scale_problem(A, b)
    res = chebyshev_exchange(A_s, b_s)
    y = linf_dual_value(A_s, b_s)
    assert res.lower <= y * (1 + 1e-10) and res.upper >= y * (1 - 1e-10)
    assert res.gap <= 1e-10
    assert res.info["dual_residual"] < 1e-12
    # The reference holds P + 1 distinct rows, levelled: |r| equal on all of them.
    assert len(set(res.reference.tolist())) == 26
    np.testing.assert_allclose(np.abs(b_s - A_s @ res.x)[res.reference], res.upper, rtol=1e-9, atol=0)


def test_auto_strategy_and_what_ran_is_recorded(rng):
    P = 10
    small = rng.normal(size=(EXCHANGE_MIN_ROWS - 1, P)), rng.normal(size=EXCHANGE_MIN_ROWS - 1)
    big = rng.normal(size=(EXCHANGE_MIN_ROWS, P)), rng.normal(size=EXCHANGE_MIN_ROWS)
    assert solve(*small, method="linf").strategy == "full"
    sol = solve(*big, method="linf")
    assert sol.strategy == "exchange" and sol.solver == "exchange"
    assert {"rounds", "working_set", "lower_bound", "upper_bound", "gap"} <= set(sol.info)
    # Penalised fits and L1 never use it; asking for it explicitly is an error.
    assert solve(*big, method="l1", solver="highs").strategy == "full"
    assert solve(*big, method="linf", penalty=np.ones(P)).strategy == "full"
    with pytest.raises(UsageError, match="strategy"):
        solve(*big, method="l1", strategy="exchange")
    with pytest.raises(UsageError, match="valid strategies"):
        solve(*big, method="linf", strategy="simplex")


@pytest.mark.parametrize("backend", ["proxsuite", "highs"])
def test_exchange_failure_falls_back_to_constraint_generation(rng, monkeypatch, backend):
    A = rng.normal(size=(2500, 12))
    b = rng.normal(size=2500)

    def broken(*args, **kw):  # noqa: ARG001
        raise ExchangeError("simulated trouble")

    monkeypatch.setattr(S, "chebyshev_exchange", broken)
    with pytest.warns(PincalWarning, match="exchange algorithm failed"):
        sol = solve(A, b, method="linf", solver=backend, strategy="exchange")
    assert sol.solver == backend and sol.fallback_from == "exchange" and sol.strategy == "exchange"
    assert sol.info["working_set"] < 2500
    assert_same_optimum(A, b, sol)


def test_proxsuite_refuses_lps_it_would_crash_on(rng):
    """proxsuite 0.8 dense aborts the process above ~28,000 inequality rows: pincal must
    hand such LPs to HiGHS instead of calling it."""
    A = rng.normal(size=(S._PROXSUITE_MAX_CONSTRAINTS // 2 + 1, 4))
    b = rng.normal(size=A.shape[0])
    with pytest.warns(PincalWarning, match="solved with highs instead"):
        sol = solve(A, b, method="linf", solver="proxsuite", strategy="full")
    assert sol.solver == "highs" and sol.fallback_from == "proxsuite"


# --------------------------------------------------------------------------- forward kinematics

import pincal.mechanisms.hexapod.batched_fk as B  # noqa: E402
import pincal.mechanisms.hexapod.kinematics as K  # noqa: E402
from pincal.mechanisms.hexapod.kinematics import (  # noqa: E402
    forward_kinematics,
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
    leg_lengths,
)
from pincal.rotations import pose_error, rpy_to_matrix  # noqa: E402
from tests.conftest import random_poses  # noqa: E402


def reference_fk(geometry, readings):
    """The plain iteration: Newton from home on (N, 3, 3) arrays, LAPACK per pose."""
    target = geometry.lengths_from_readings(readings)
    n = len(target)
    R = np.ascontiguousarray(rpy_to_matrix(np.tile(geometry.home_pose[3:], (n, 1))))
    t = np.tile(geometry.home_pose[:3], (n, 1))
    R, t, resid = K._newton(geometry, target, R, t, 1e-12, 30, np.zeros(n, dtype=np.int64))
    from pincal.rotations import matrix_to_rpy
    return np.concatenate([t, matrix_to_rpy(R)], axis=1), resid


def assert_fk_exact(geometry, readings, fk, poses_true=None):
    assert fk.all_converged and fk.residual.max() <= 1e-12
    # Independently: the leg lengths at the returned poses match the readings to 1e-12 m.
    lengths = leg_lengths(geometry, fk.poses)
    np.testing.assert_allclose(lengths, geometry.lengths_from_readings(readings), rtol=0, atol=1e-12)
    if poses_true is not None:
        np.testing.assert_allclose(pose_error(fk.poses, poses_true), 0.0, rtol=0, atol=1e-10)


def test_fast_fk_equals_the_reference_newton(seed_geometry, rng):
    poses = random_poses(seed_geometry, 3000, rng)
    s = inverse_kinematics(seed_geometry, poses)
    fk = forward_kinematics(seed_geometry, s)
    ref, resid = reference_fk(seed_geometry, s)
    assert resid.max() <= 1e-12
    assert_fk_exact(seed_geometry, s, fk, poses)
    np.testing.assert_allclose(pose_error(fk.poses, ref), 0.0, rtol=0, atol=1e-11)
    # The first guess (second-order expansion about home) saves Newton steps.
    assert fk.iterations.max() <= 4 and fk.iterations.mean() < 3.5


@pytest.mark.parametrize("chunk", [1, 7, 64])
def test_fast_fk_across_chunk_boundaries(seed_geometry, rng, monkeypatch, chunk):
    poses = random_poses(seed_geometry, 150, rng)
    s = inverse_kinematics(seed_geometry, poses)
    whole = forward_kinematics(seed_geometry, s)
    monkeypatch.setattr(B, "_CHUNK", chunk)
    fk = forward_kinematics(seed_geometry, s)
    assert_fk_exact(seed_geometry, s, fk, poses)
    np.testing.assert_allclose(fk.poses, whole.poses, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(fk.iterations, whole.iterations)


def test_fast_fk_with_its_lapack_fallback_forced(seed_geometry, rng, monkeypatch):
    poses = random_poses(seed_geometry, 200, rng)
    s = inverse_kinematics(seed_geometry, poses)
    monkeypatch.setattr(B, "_SAFE_EPS", -1.0)  # every unpivoted LU is rejected
    monkeypatch.setattr(B, "_MIN_PIVOT", np.inf)
    assert_fk_exact(seed_geometry, s, forward_kinematics(seed_geometry, s), poses)


def test_fk_without_the_fast_setup_uses_the_plain_iteration(seed_geometry, rng, monkeypatch):
    poses = random_poses(seed_geometry, 100, rng)
    s = inverse_kinematics(seed_geometry, poses)

    def singular(*args, **kw):  # noqa: ARG001
        raise np.linalg.LinAlgError("simulated")

    monkeypatch.setattr(B, "FastSetup", singular)
    monkeypatch.setattr(B, "_SETUPS", {})  # no cached setup either
    fk = forward_kinematics(seed_geometry, s)
    assert_fk_exact(seed_geometry, s, fk, poses)
    assert fk.iterations.min() >= 3  # plain Newton from home


def test_fast_fk_on_perturbed_geometries_and_warm_starts(seed_geometry, rng):
    from pincal.mechanisms.hexapod.error_models import PhysicalModel

    g = PhysicalModel(seed_geometry).geometry(rng.normal(0, 5e-3, 42))
    poses = random_poses(seed_geometry, 500, rng)
    s = inverse_kinematics(g, poses)
    assert_fk_exact(g, s, forward_kinematics(g, s), poses)
    warm = forward_kinematics(g, s, initial_poses=poses + rng.normal(0, 1e-4, poses.shape))
    assert_fk_exact(g, s, warm, poses)
    assert warm.iterations.max() <= 3
    one = forward_kinematics(g, s[0], initial_poses=poses[0])  # (6,) readings and guess
    assert one.poses.shape == (1, 6) and one.iterations[0] <= 1


def test_fk_condition_numbers_are_exact_and_the_bound_is_valid(seed_geometry, rng):
    poses = random_poses(seed_geometry, 400, rng)
    s = inverse_kinematics(seed_geometry, poses)
    fk = forward_kinematics(seed_geometry, s)
    exact = jacobian_condition(seed_geometry, leg_jacobian(seed_geometry, fk.poses))
    np.testing.assert_allclose(fk.condition, exact, rtol=1e-12, atol=0)
    # The certificate used instead of an SVD per pose: cond <= cond0 (1 + e) / (1 - e).
    setup = B.FastSetup(seed_geometry)
    J = leg_jacobian(seed_geometry, fk.poses)
    e = np.linalg.norm(J @ setup.P - np.eye(6), axis=(1, 2))
    assert e.max() < 1
    assert np.all(setup.kappa0 * (1 + e) / (1 - e) >= exact)
    # What the iteration carries to the final pose (last iterate + step margin) bounds e there.
    target = seed_geometry.lengths_from_readings(s)
    X, t, _, resid, eps_iter = B.forward_fast(setup, target, None, 1e-12, 30)
    R = np.transpose(X, (2, 1, 0))
    Jf, _ = K._jacobian_from(np.ascontiguousarray(R), np.ascontiguousarray(t.T), seed_geometry)
    e_final = np.linalg.norm(Jf @ setup.P - np.eye(6), axis=(1, 2))
    assert np.all(np.isfinite(eps_iter)) and np.all(eps_iter >= e_final)
    assert np.all(eps_iter - e_final < 1e-3)  # and the margin is small
    with pytest.raises(AttributeError):
        fk.poses = None
    assert "converged=400/400" in repr(fk)


def test_fk_of_no_readings(seed_geometry):
    fk = forward_kinematics(seed_geometry, np.zeros((0, 6)))
    assert fk.poses.shape == (0, 6) and fk.all_converged and fk.condition.shape == (0,)


# --------------------------------------------------------------------------- placement Jacobian

def loop_jacobian_at(model, chain, q):
    """The per-parameter loop the vectorised assembly replaced (plain reference)."""
    pin_model, data = chain.model, chain.data
    _, Jc = chain.closure_jacobian(q)
    P = len(model.select)
    oMi = data.oMi
    dc = np.zeros((3 * len(chain.constraint_models), P))
    for c, (cm, cd) in enumerate(zip(chain.constraint_models, chain.constraint_datas, strict=True)):
        x1, x2, R1 = cd.oMc1.translation, cd.oMc2.translation, cd.oMc1.rotation
        j1, j2 = cm.joint1_id, cm.joint2_id
        dx = np.zeros((3, P))
        for k in range(P):
            kind, j, ax = model._kind[k], int(model._elem[k]), model._axis[k]
            if kind == 2:
                if j != c:
                    continue
                side = model._side[k]
                v = oMi[j1 if side == 1 else j2].rotation[:, ax]
                dx[:, k] = v if side == 2 else -v
                continue
            in1, in2 = j in set(pin_model.supports[j1]), j in set(pin_model.supports[j2])
            if in1 == in2:
                continue
            parent = pin_model.parents[j]
            if kind == 0:
                disp = oMi[parent].rotation[:, ax]
            else:
                oMF = oMi[parent] * pin_model.jointPlacements[j]
                disp = np.cross(oMF.rotation[:, ax], (x2 if in2 else x1) - oMF.translation)
            dx[:, k] = disp if in2 else -disp
        dc[3 * c:3 * c + 3] = R1.T @ dx
    passive = chain.passive_v_forward
    dv = -np.linalg.solve(Jc[:, passive], dc)
    pos = {int(v): i for i, v in enumerate(passive)}
    twist = dv[[pos[int(v)] for v in chain.idx_v_output]]
    R_out = oMi[chain.output_joint_id].rotation
    return np.vstack([R_out @ twist[:3], R_out @ twist[3:]])


def test_vectorised_placement_jacobian_equals_the_loop(seed_geometry, rng):
    from pincal.error_models.placement import PlacementModel, all_placement_parameters
    from pincal.mechanisms.hexapod.placement import HexapodPlacementModel

    hp = HexapodPlacementModel(seed_geometry)
    s = inverse_kinematics(seed_geometry, random_poses(seed_geometry, 5, rng))
    for sel in (hp.select, all_placement_parameters(hp.chain, offsets=False)):  # incl. rotations
        m = PlacementModel(hp.chain, sel)
        delta = rng.normal(0, 1e-4, m.n_params)
        chain = m.perturbed_chain(delta)
        for q in m.configurations(delta, s):
            fast = m.jacobian_at(chain, q)
            np.testing.assert_allclose(fast, loop_jacobian_at(m, chain, q), rtol=0, atol=1e-13)
            assert np.abs(fast).max() > 0.1


# --------------------------------------------------------------------------- physical Jacobian, calibration

def test_physical_jacobian_equals_the_solve_with_42_right_hand_sides(seed_geometry, rng, monkeypatch):
    import pincal.mechanisms.hexapod.error_models as EM
    from pincal.mechanisms.hexapod.error_models import PhysicalModel

    m = PhysicalModel(seed_geometry)
    delta = rng.normal(0, 1e-3, 42)
    poses = random_poses(seed_geometry, 300, rng)
    s = inverse_kinematics(m.geometry(delta), poses)
    g = m.geometry(delta)
    R, aR, u, _ = m._legs(g, poses)
    J_leg = np.concatenate([u, np.cross(aR, u)], axis=-1)
    M = np.zeros((300, 6, 6, 7))
    legs = np.arange(6)
    M[:, legs, legs, 0] = 1.0
    M[:, legs, legs, 1:4] = -np.einsum("nki,nij->nkj", u, R)
    M[:, legs, legs, 4:7] = u
    plain = np.linalg.solve(J_leg, M.reshape(300, 6, 42))
    np.testing.assert_allclose(m.jacobian(delta, s, poses), plain, rtol=0, atol=1e-14)
    monkeypatch.setattr(EM, "_JAC_CHUNK", 7)  # chunked temporaries give the same result
    np.testing.assert_allclose(m.jacobian(delta, s, poses), plain, rtol=0, atol=1e-14)


@pytest.mark.parametrize("model", ["physical", "seed60"])
def test_calibration_with_exchange_steps_equals_full_lp_steps(seed_geometry, model):
    from pincal.measurements import Measurements
    from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
    from pincal.mechanisms.hexapod.error_tables import load_error_set

    rng = np.random.default_rng(11)
    actual = load_error_set("table4").actual(seed_geometry)
    poses = random_poses(seed_geometry, 32, rng)
    s = inverse_kinematics(seed_geometry, poses)
    meas = forward_kinematics(actual, s).poses + rng.normal(0, 1e-5, (32, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        # Plain LP steps on both sides (the full strategy would otherwise add the
        # least-squares tie-break, which gives up 1e-6 of the objective at each step).
        fast = calibrate_hexapod(seed_geometry, Measurements(s, meas), model=model, tiebreak=False)
        full = calibrate_hexapod(seed_geometry, Measurements(s, meas), model=model, solver="highs",
                                 strategy="full", tiebreak=False)
    assert {r.solver for r in fast.history} == {"exchange"}
    # (HiGHS at 1e-10 tolerances sometimes ends "Not Set" on these near-degenerate LPs and
    # hands over to proxsuite.)
    assert {r.solver for r in full.history} <= {"highs", "proxsuite"}
    np.testing.assert_allclose(fast.objective_after, full.objective_after, rtol=1e-8, atol=0)
    np.testing.assert_allclose([r.objective for r in fast.history[:2]],
                               [r.objective for r in full.history[:2]], rtol=1e-8, atol=0)


def _calibration_lp(seed, geometry):
    """A first-step L∞ problem of a calibration, as varied as the field gives them: few
    or many poses (random or along a path, some duplicated), physical or seed60, noise
    from 1e-8 to 1e-4, geometric errors from 1e-5 to 1e-2."""
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.identify.problem import build_problem, row_weights
    from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model

    rng = np.random.default_rng(1000 + seed)
    n = int(rng.choice([8, 12, 24, 32, 64, 200]))
    model = PhysicalModel(geometry) if seed % 3 else Seed60Model(geometry)
    if seed % 2:
        sp = np.linspace(0, 1, n, endpoint=False)[:, None]
        poses = geometry.home_pose + 0.9 * geometry.workspace[:, 1] * np.sin(
            2 * np.pi * rng.uniform(1, 3, 6) * sp + rng.uniform(0, 6, 6))
    else:
        poses = random_poses(geometry, n, rng)
    if seed % 7 == 0:
        poses = np.repeat(poses[:max(2, n // 4)], 4, axis=0)  # repeated poses: equal rows of A
    s = inverse_kinematics(geometry, poses)
    actual = PhysicalModel(geometry).geometry(rng.normal(0, 10 ** rng.uniform(-5, -2), 42))
    noise = 10 ** rng.uniform(-8, -4)
    meas = forward_kinematics(actual, s).poses + rng.normal(0, noise, (len(s), 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    pred = forward_kinematics(geometry, s).poses
    prob = build_problem(pose_error(meas, pred), model.jacobian(model.zero(), s, pred),
                         weights=row_weights(1.4), parameter_names=model.parameter_names)
    A = prob.A[:, analyse_identifiability(prob.A, model.parameter_names).identifiable_index]
    return A, prob.b


def test_exchange_equals_full_lp_on_many_calibration_problems(seed_geometry):
    """Also the least-squares-residual form main's calibrate solves (b orthogonal to A)."""
    from pincal.exceptions import SolverError

    pure = total = 0
    for seed in range(16):
        A, b0 = _calibration_lp(seed, seed_geometry)
        for b in (b0, b0 - A @ np.linalg.lstsq(A, b0, rcond=None)[0]):
            total += 1
            with warnings.catch_warnings(record=True) as rec:
                warnings.simplefilter("always", PincalWarning)
                sol = solve(A, b, method="linf", strategy="exchange")
            pure += sol.solver == "exchange" and not rec
            try:
                ref = solve(A, b, method="linf", solver="highs", strategy="full").objective
            except SolverError:  # both LP backends fail on a few of these; the dual decides
                A_s, b_s, _, beta = S.scale_problem(A, b)
                ref = linf_dual_value(A_s, b_s) * beta
            np.testing.assert_allclose(sol.objective, ref, rtol=1e-8, atol=0)
    assert pure >= 0.9 * total  # fallbacks (constraint generation) stay rare


def test_placement_jacobian_after_predict_reuses_the_configurations(seed_geometry, rng):
    from pincal.mechanisms.hexapod.placement import HexapodPlacementModel

    m = HexapodPlacementModel(seed_geometry)
    delta = rng.normal(0, 1e-4, m.n_params)
    s = inverse_kinematics(seed_geometry, random_poses(seed_geometry, 6, rng))
    poses = m.predict(delta, s)
    warm = m.jacobian(delta, s, poses)
    assert m._last_configurations is not None
    m._last_configurations = None
    cold = m.jacobian(delta, s, poses)
    np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-12)
    # Other poses or parameters are not served from the cache.
    other = m.predict(delta, s)
    assert np.array_equal(other, poses)
    shifted = m.jacobian(delta, s, poses + 1e-9)
    np.testing.assert_allclose(shifted, cold, rtol=0, atol=1e-6)
    m2 = HexapodPlacementModel(seed_geometry)
    np.testing.assert_allclose(m2.jacobian(delta * 2, s, m2.predict(delta * 2, s)),
                               m.jacobian(delta * 2, s, m.predict(delta * 2, s)), rtol=0, atol=1e-12)
