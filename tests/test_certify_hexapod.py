"""Accuracy certificates on simulated hexapods, checked against the *true* pose error:
forward kinematics of the real geometry at the readings the calibrated model commands.

The measured ratios (certificate / largest true error found) are printed with ``-s``.
"""

import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from pincal.certificate import (
    InstrumentModel,
    SearchOptions,
    certify_problem,
    certify_statistical,
    structured_poses,
)
from pincal.design import make_design
from pincal.instruments import PointsInstrument, PoseInstrument, default_targets
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.certification import (
    certification_problem,
    certify_calibration,
    physical_hessians,
    true_pose_errors,
)
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.error_tables import random_error_set
from pincal.mechanisms.hexapod.kinematics import inverse_kinematics
from pincal.mechanisms.hexapod.simulate import simulate_measurements

EPS = 1e-5  # instrument bound: 0.01 mm
# The workspace maximum by search only (the branch and bound has its own tests, on small
# workspaces, in test_certify_proof.py).
FAST = SearchOptions(samples=200, stat_samples=3000, refine=3, map_resolution=0, hessian_poses=16,
                     prove=False)


@pytest.fixture(autouse=True)
def single_threaded_blas():
    """These problems are small; threaded BLAS on busy cores is many times slower."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def design48(seed_geometry):
    space = hexapod_design_space(seed_geometry)
    return make_design(space, "random", 48, np.random.default_rng(11)).poses


def scenario(nominal, poses, seed, instrument, method="linf"):
    rng = np.random.default_rng([seed, 1])
    actual = random_error_set(1e-4, rng).actual(nominal)
    sim = simulate_measurements(nominal, actual, poses, instrument, rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(nominal, sim.measurements, method=method)
    return actual, sim, res


def fresh_poses(geometry, n, seed):
    space = hexapod_design_space(geometry)
    lim = geometry.workspace_absolute()
    rng = np.random.default_rng([seed, 2])
    Q = rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))
    return np.vstack([structured_poses(lim, space.feasible), Q[space.feasible(Q)]])


def max_components(e):
    return float(np.max(np.abs(e[:, :3]))), float(np.max(np.abs(e[:, 3:])))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_guaranteed_bound_is_never_exceeded_with_bounded_noise(seed_geometry, design48, seed):
    L = seed_geometry.characteristic_length()
    # Uniform noise on +-EPS per pose component (position) and +-EPS/L (rotation vector).
    actual, sim, res = scenario(seed_geometry, design48, seed,
                                PoseInstrument(EPS / np.sqrt(3), L, "uniform"))
    cert = certify_calibration(res, sim.measurements, instrument="pose", bound=EPS,
                               confidence=None, options=FAST)
    g = cert.guaranteed
    assert g.status == "certified", g.message
    Q = fresh_poses(res.calibrated, 3000, seed)
    assert len(Q) > 3000
    e = true_pose_errors(res.calibrated, actual, Q)
    pos, rot = max_components(e)
    bp, bo = g.bound("position"), g.bound("orientation")
    violations = int(np.sum(np.abs(e[:, :3]) > bp) + np.sum(np.abs(e[:, 3:]) > bo))
    print(f"\nseed {seed}: guaranteed position {bp * 1e3:.4f} mm vs true max {pos * 1e3:.4f} mm "
          f"(ratio {bp / pos:.2f}); orientation ratio {bo / rot:.2f}; violations {violations} "
          f"at {len(Q)} poses")
    assert violations == 0
    assert bp / pos < 12 and bo / rot < 12  # informative (issue: at most ~10x), not just valid
    # Pointwise: the LP bound at each fresh pose (plus the remainder allowance) covers it.
    sub = Q[:: max(1, len(Q) // 300)]
    vals = g.pointwise(sub)
    es = np.abs(true_pose_errors(res.calibrated, actual, sub))
    assert np.all(es <= vals)
    # And pointwise bounds are tight enough to be meaningful: not all far above the truth.
    assert np.median(vals[:, :3].max(axis=1) / es[:, :3].max(axis=1)) < 20


def test_guaranteed_bound_for_a_points_instrument(seed_geometry, design48):
    L = seed_geometry.characteristic_length()
    targets = default_targets(L)
    # Each point coordinate within +-EPS; the pose is their rigid fit.
    actual, sim, res = scenario(seed_geometry, design48, 7,
                                PointsInstrument(targets, EPS / np.sqrt(3), "uniform"))
    inst = InstrumentModel("points", targets_platform=targets)
    cert = certify_calibration(res, sim.measurements, instrument=inst, bound=EPS,
                               confidence=None, options=FAST)
    g = cert.guaranteed
    assert g.status == "certified", g.message
    Q = fresh_poses(res.calibrated, 2000, 7)
    e = true_pose_errors(res.calibrated, actual, Q)
    pos, rot = max_components(e)
    print(f"\npoints instrument: position ratio {g.bound('position') / pos:.2f}, orientation "
          f"ratio {g.bound('orientation') / rot:.2f}")
    assert pos <= g.bound("position") and rot <= g.bound("orientation")


def test_an_inconsistent_bound_is_detected_with_the_conflicting_measurements(seed_geometry,
                                                                             design48):
    L = seed_geometry.characteristic_length()
    actual, sim, res = scenario(seed_geometry, design48, 4,
                                PoseInstrument(EPS / np.sqrt(3), L, "uniform"))
    problem = certification_problem(res.calibrated, sim.measurements, rot_weight=L)
    # A bound three times too small cannot explain the data.
    g = certify_problem(problem, InstrumentModel("pose"), bound=EPS / 3, confidence=None,
                options=FAST).guaranteed
    assert g.status == "inconsistent" and not g.groups
    assert EPS / 3 < g.min_consistent_bound <= EPS * 1.001
    assert g.conflicts and all(c["measurement"] in sim.measurements.ids for c in g.conflicts)
    assert "inconsistent" in g.message
    # One corrupted measurement (a blunder of 20 EPS in x) is named among the conflicts.
    poses = np.array(sim.measurements.poses)
    poses[13, 0] += 20 * EPS
    bad = Measurements(sim.measurements.readings, poses, ids=sim.measurements.ids)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res2 = calibrate_hexapod(seed_geometry, bad, method="linf")
    g2 = certify_calibration(res2, bad, instrument="pose", bound=EPS, confidence=None,
                             options=FAST).guaranteed
    assert g2.status == "inconsistent"
    # Ranked by its weight in the L-infinity fit's dual, the blunder comes first.
    assert (g2.conflicts[0]["measurement"], g2.conflicts[0]["component"]) == (bad.ids[13], "x")
    assert g2.conflicts[0]["weight"] > 2 * g2.conflicts[1]["weight"]


def test_rank_deficient_pose_set_gives_an_unbounded_certificate_not_a_number(seed_geometry, design48):
    L = seed_geometry.characteristic_length()
    rng = np.random.default_rng(5)
    actual = random_error_set(1e-4, rng).actual(seed_geometry)
    # Twelve poses all at home: plenty of rows, but rank 6 of 42 (calibrate refuses pose
    # sets with no redundancy at all, so a rank-deficient one is the case to certify).
    home = np.tile(seed_geometry.home_pose, (12, 1))
    sim = simulate_measurements(seed_geometry, actual, home,
                                PoseInstrument(EPS / np.sqrt(3), L, "uniform"), rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(seed_geometry, sim.measurements, method="ls")
    cert = certify_calibration(res, sim.measurements, instrument="pose", bound=EPS * 10,
                               confidence=0.95, sigma=EPS, options=FAST)
    assert cert.guaranteed.status == "unbounded" and cert.guaranteed.unbounded
    assert cert.guaranteed.bound("position") == np.inf
    assert cert.statistical.status == "unbounded"
    d = cert.to_dict()
    assert d["guaranteed"]["position"] is None and d["statistical"]["orientation"] is None


@pytest.mark.slow
def test_statistical_coverage_by_monte_carlo(seed_geometry, design48):
    """Simulate, calibrate, certify, compare with the true errors; many trials.

    The simultaneous band must hold at all poses at once in at least 95 % of the
    trials. A pointwise 95 % band (k = 1.96) must not: that shows the test can fail.
    """
    L = seed_geometry.characteristic_length()
    sigma = 1e-5
    opts = SearchOptions(stat_samples=1500, refine=2, refine_iterations=8, map_resolution=0,
                         hessian_poses=4)
    lim = seed_geometry.workspace_absolute()
    space = hexapod_design_space(seed_geometry)
    S0 = structured_poses(lim, space.feasible)
    trials, covered, covered_max, pointwise = 80, 0, 0, 0
    for trial in range(trials):
        c, m, p = _coverage_trial(seed_geometry, design48, trial, sigma, L, opts, lim, S0)
        covered, covered_max, pointwise = covered + c, covered_max + m, pointwise + p
    print(f"\nstatistical 95 %: simultaneous coverage {covered}/{trials}, workspace maximum "
          f"{covered_max}/{trials}; a pointwise band would cover {pointwise}/{trials}")
    assert covered / trials >= 0.95
    assert covered_max / trials >= 0.95
    assert pointwise / trials < 0.5


def _coverage_trial(seed_geometry, design48, trial, sigma, L, opts, lim, S0):
    """One Monte-Carlo trial: (band holds everywhere, maximum holds, pointwise band holds)."""
    method = "linf" if trial % 5 == 0 else "ls"
    known = trial % 2 == 1  # alternate: sigma given / estimated from the residuals
    actual, sim, res = scenario(seed_geometry, design48, 100 + trial, PoseInstrument(sigma, L),
                                method=method)
    problem = certification_problem(res.calibrated, sim.measurements, rot_weight=L)
    cert = certify_statistical(problem, InstrumentModel("pose"), confidence=0.95,
                               sigma=sigma if known else None, options=opts)
    Q = np.vstack([S0, np.random.default_rng([trial, 3]).uniform(lim[:, 0], lim[:, 1],
                                                                   size=(400, 6))])
    e = np.abs(true_pose_errors(res.calibrated, actual, Q))
    band = cert.pointwise(Q)
    pos, rot = max_components(e)
    pointwise = bool(np.all(e <= cert.pointwise(Q, k=1.959964)))  # a pointwise 95 % band
    return (bool(np.all(e <= band)),
            bool(pos <= cert.bound("position") and rot <= cert.bound("orientation")),
            pointwise)


def test_the_remainder_allowance_covers_the_exact_nonlinear_error(seed_geometry, design48):
    """At the worst-case parameter vertex, the exact (FK) pose error differs from the
    linear prediction by less than the remainder the certificate adds."""
    L = seed_geometry.characteristic_length()
    actual, sim, res = scenario(seed_geometry, design48, 9,
                                PoseInstrument(EPS / np.sqrt(3), L, "uniform"))
    cert = certify_calibration(res, sim.measurements, instrument="pose", bound=EPS,
                               confidence=None, options=FAST)
    g = cert.guaranteed
    em = PhysicalModel(res.calibrated)
    for group, idx in (("position", slice(0, 3)), ("orientation", slice(3, 6))):
        gb = g.groups[group]
        q = gb.worst_pose[None]
        vals, sign, vert = g._evaluator.exact(q)
        comp = int(np.nanargmax(np.where(np.arange(6)[None] // 3 == (group == "orientation"),
                                         vals, -np.inf)))
        z = vert[0, comp]
        truth_geom = em.geometry(z)
        exact = true_pose_errors(res.calibrated, truth_geom, q)[0]
        linear = (em.jacobian(em.zero(), inverse_kinematics(res.calibrated, q), q)[0] @ z)
        assert np.max(np.abs(exact - linear)[idx]) <= gb.remainder
        assert gb.remainder < 0.1 * gb.bound  # and the allowance is small
    assert g.row_remainder_max < 0.1 * EPS


def test_vectorised_hessians_match_finite_differences_of_the_model(seed_geometry, rng):
    from tests.conftest import random_poses

    Q = random_poses(seed_geometry, 6, rng)
    s = inverse_kinematics(seed_geometry, Q)
    H = physical_hessians(seed_geometry, s, Q)
    em = PhysicalModel(seed_geometry)
    h = 1e-5
    for k in (0, 5, 17, 41):
        d = np.zeros(42)
        d[k] = h
        dJ = (em.jacobian(d, s, em.predict(d, s, initial=Q))
              - em.jacobian(-d, s, em.predict(-d, s, initial=Q))) / (2 * h)
        np.testing.assert_allclose(H[..., k], dJ, rtol=0, atol=1e-7)


def test_a_group_the_data_cannot_determine_is_unbounded_and_the_other_still_certified(
        seed_geometry, design48):
    """Positions of one target at the platform origin leave rotations of the platform joints
    about it undetermined: orientation is unbounded, position is still certified."""
    from pincal.instruments import PositionInstrument

    rng = np.random.default_rng(21)
    actual = random_error_set(1e-4, rng).actual(seed_geometry)
    sim = simulate_measurements(seed_geometry, actual, design48,
                                PositionInstrument(np.zeros(3), 1e-5), rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(seed_geometry, sim.measurements, method="ls")
    assert res.rank < 42
    cert = certify_calibration(res, sim.measurements, instrument="position", confidence=0.95,
                               options=FAST)
    s = cert.statistical
    assert s.status == "partial" and s.groups["orientation"].unbounded
    assert s.bound("orientation") == np.inf and np.isfinite(s.bound("position"))
    Q = fresh_poses(res.calibrated, 1000, 21)
    pos, rot = max_components(true_pose_errors(res.calibrated, actual, Q))
    assert pos <= s.bound("position")
    d = s.to_dict()
    assert d["orientation"]["bound"] is None and d["orientation"]["unbounded"]


@pytest.mark.slow
@pytest.mark.parametrize("frames", [("instrument",), ("instrument", "target")])
def test_identified_frames_bound_the_robots_pose_error_as_the_instrument_sees_it(seed_geometry,
                                                                               design48, frames):
    """With the instrument frame identified, the pose error is bounded as the instrument,
    at the calibrated instrument_T_base, sees the robot (the default) or in calibrate's base
    frame (the base joints' best fit to the nominal ones, ``error_frame="base"``): both hold
    for the true robot expressed in their frame, the identifiable count is calibrate's, and
    the first is far tighter (the second includes how uncertain calibrate's frame is)."""
    from pincal.mechanisms.hexapod.certification import gauge_fixed

    L = seed_geometry.characteristic_length()
    rng = np.random.default_rng([22, 1])
    eps = 3e-7  # a very accurate instrument: in the base frame the remainder is large
    actual = random_error_set(1e-4, rng).actual(seed_geometry).replace(
        instrument_T_base=np.array([1.5, -0.5, 0.2, 0.3, -0.2, 1.2]),
        output_T_target=np.array([0.2, -0.1, 0.3, 0.1, 0.05, -0.2]) if "target" in frames
        else None)
    sim = simulate_measurements(seed_geometry, actual, design48,
                                PoseInstrument(eps / np.sqrt(3), L, "uniform"), rng)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = calibrate_hexapod(seed_geometry, sim.measurements, method="ls",
                                unknown_frames=frames)
    Q = fresh_poses(res.calibrated, 1500, 22)
    bounds = {}
    for frame in ("instrument", "base"):
        cert = certify_calibration(res, sim.measurements, nominal=seed_geometry,
                                   instrument="pose", bound=eps, confidence=0.95, options=FAST,
                                   error_frame=frame)
        g, s = cert.guaranteed, cert.statistical
        # calibrate's count: 42 of 48 (54 of 60 with the target); 6 gauge equations a frame
        assert g.identifiable == (res.rank, len(res.parameters), 6 * len(frames))
        assert g.status == "certified", g.message
        assert s.status == "certified"
        truth = gauge_fixed(actual, seed_geometry, frames, calibrated=res.calibrated,
                            error_frame=frame)
        e = np.abs(true_pose_errors(res.calibrated, truth, Q))
        pos, rot = max_components(e)
        assert pos <= g.bound("position") and rot <= g.bound("orientation")
        assert pos <= s.bound("position") and rot <= s.bound("orientation")
        bounds[frame] = (g.bound("position"), s.bound("position"), pos)
        print(f"\n{frame}: guaranteed {g.bound('position') * 1e3:.4f} mm, statistical "
              f"{s.bound('position') * 1e3:.4f} mm, true {pos * 1e3:.4f} mm")
    # the same calibration, seen by its instrument: bounds several times tighter
    assert bounds["base"][0] > 3 * bounds["instrument"][0]
    assert bounds["base"][1] > 3 * bounds["instrument"][1]


def test_positions_only_with_the_target_identified_keep_calibrates_platform_frame():
    """With positions only the target's orientation is not measured: holding the target
    frame would leave the platform frame free to turn about the target (UNBOUNDED, as the
    first version of the instrument frame did). The platform frame is then calibrate's
    (its joints' best fit), the base frame the instrument's; the statistical band is
    finite and covers the true robot expressed in those frames."""
    import pincal
    from pincal.mechanisms import mechanism_of
    from pincal.mechanisms.hexapod.certification import gauge_fixed, held_frames, instrument_model

    nominal = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(nominal, errors="table4").replace(
        instrument_T_base=np.array([2.1, -1.4, 0.35, 0.02, -0.03, 1.6]),
        output_T_target=np.array([0.045, -0.03, 0.055, 0, 0, 0]))
    poses = pincal.plan(nominal, 60, design="random", seed=1).poses
    meas = pincal.simulate(nominal, actual, poses, instrument="position", noise=1e-6, seed=3)
    assert meas.position_only
    frames = ("instrument", "target")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = pincal.calibrate(nominal, meas, method="ls", unknown_frames=frames)
    assert held_frames(frames, "instrument", True) == ("instrument",)
    assert held_frames(frames, "instrument", False) == frames
    prob = mechanism_of(cal.calibrated).certification_problem(cal, cal.fit_measurements)
    cert = certify_problem(prob, instrument_model("position", cal.calibrated), bound=None,
                           confidence=0.95, options=FAST)
    s = cert.statistical
    assert s.status == "certified", s.message
    truth = gauge_fixed(actual, nominal, frames, calibrated=cal.calibrated, position_only=True)
    Q = fresh_poses(cal.calibrated, 500, 9)
    e = np.abs(true_pose_errors(cal.calibrated, truth, Q))
    pos, rot = max_components(e)
    assert pos <= s.bound("position") and rot <= s.bound("orientation")
