"""Identification round trips: perturb a robot, simulate, identify, recover it."""

import numpy as np
import pytest

from pincal.exceptions import PincalWarning
from pincal.identify.identifiability import analyse_identifiability
from pincal.identify.problem import build_problem, row_weights
from pincal.measurements import POSITION_ONLY, Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod, make_model
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error
from tests.conftest import random_poses


def simulate(nominal, actual, poses, noise=0.0, rng=None):
    s = inverse_kinematics(nominal, poses)
    measured = forward_kinematics(actual, s).poses
    if noise:
        measured = measured + rng.normal(0, noise, measured.shape) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    return Measurements(s, measured)


def compensated_error(calibrated, actual, poses):
    """Command the poses with the calibrated model; where does the actual robot go?"""
    s = inverse_kinematics(calibrated, poses)
    return pose_error(forward_kinematics(actual, s).poses, poses)


@pytest.fixture(scope="module")
def table5_case(seed_geometry):
    rng = np.random.default_rng(5)
    actual = load_error_set("table5").actual(seed_geometry)
    fit = random_poses(seed_geometry, 32, rng)
    fresh = random_poses(seed_geometry, 200, rng)
    return actual, simulate(seed_geometry, actual, fit), fresh


@pytest.mark.parametrize("model", ["physical", "placement"])
@pytest.mark.parametrize("method", ["linf", "ls", "l1"])
def test_noise_free_round_trip_with_table5_errors(seed_geometry, table5_case, model, method):
    actual, meas, fresh = table5_case
    before = compensated_error(seed_geometry, actual, fresh)
    assert np.abs(before[:, :3]).max() > 1e-3  # Table 5 errors are millimetres of pose error
    result = calibrate_hexapod(seed_geometry, meas, model=model, method=method)
    assert result.converged and result.rank == 42
    e = compensated_error(result.calibrated, actual, fresh)
    assert np.abs(e[:, :3]).max() < 1e-9
    assert np.abs(e[:, 3:]).max() < 1e-9
    # The geometry itself is recovered.
    assert result.calibrated.equals(actual, atol=1e-9)
    assert result.calibrated.metadata["calibration"]["model"] == model


def test_single_linearisation_is_not_exact_for_large_errors(seed_geometry, table5_case):
    actual, meas, fresh = table5_case
    one = calibrate_hexapod(seed_geometry, meas, method="ls", max_iter=1)
    e = compensated_error(one.calibrated, actual, fresh)
    assert np.abs(e[:, :3]).max() > 1e-8  # the linearisation error is visible ...
    it = calibrate_hexapod(seed_geometry, meas, method="ls")
    assert it.iterations > 1  # ... and iterating removes it (previous test)


def test_linf_minimises_the_maximum_and_ls_the_rms(seed_geometry, rng):
    actual = load_error_set("table4").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 2e-5, rng)
    linf = calibrate_hexapod(seed_geometry, meas, method="linf")
    ls = calibrate_hexapod(seed_geometry, meas, method="ls")
    w = linf.weights

    def weighted(res):
        return res.residuals_after * w

    assert np.max(np.abs(weighted(linf))) <= np.max(np.abs(weighted(ls))) * (1 + 1e-9)
    assert np.sqrt(np.mean(weighted(ls) ** 2)) <= np.sqrt(np.mean(weighted(linf) ** 2)) * (1 + 1e-9)
    assert linf.objective_after < linf.objective_before / 10


def test_proxsuite_and_highs_reach_the_same_linf_optimum(seed_geometry, rng):
    actual = load_error_set("table3").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 1e-5, rng)
    model = PhysicalModel(seed_geometry)
    r, pred = model.residuals(model.zero(), meas.readings, meas.poses)
    prob = build_problem(r, model.jacobian(model.zero(), meas.readings, pred),
                         weights=row_weights(1.4), parameter_names=model.parameter_names)
    from pincal.identify.solvers import solve

    p = solve(prob.A, prob.b, method="linf", solver="proxsuite")
    h = solve(prob.A, prob.b, method="linf", solver="highs")
    assert p.solver == "proxsuite" and h.solver == "highs"
    assert p.objective == pytest.approx(h.objective, rel=1e-8)
    full_p = calibrate_hexapod(seed_geometry, meas, solver="proxsuite")
    full_h = calibrate_hexapod(seed_geometry, meas, solver="highs")
    assert full_p.objective_after == pytest.approx(full_h.objective_after, rel=1e-8)


def test_identifiable_set_generic_and_degenerate(seed_geometry, rng):
    actual = load_error_set("table2").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng))
    res = calibrate_hexapod(seed_geometry, meas)
    assert res.rank == 42 and not res.identifiability.dropped and not res.warnings

    home = np.tile(seed_geometry.home_pose, (32, 1))
    degenerate = simulate(seed_geometry, actual, home)
    with pytest.warns(PincalWarning, match="not identifiable") as rec:
        res = calibrate_hexapod(seed_geometry, degenerate)
    assert res.rank == 6
    dropped = res.identifiability.dropped
    assert len(dropped) == 36
    # Named in the warning, and each dropped parameter's relation is reported.
    assert dropped[0] in str(rec[0].message)
    assert all(name in res.identifiability.relations for name in dropped)
    # Dropped parameters stay exactly at nominal: never a meaningless value.
    for p in res.parameters:
        if not p.identifiable:
            assert p.value == 0.0
    # The home pose itself is still fitted exactly.
    assert res.after.position_max < 1e-9


def test_relations_name_what_trades_off(seed_geometry, rng):
    """A rigid shift of all base joints is an instrument translation: named in the report."""
    poses = random_poses(seed_geometry, 32, rng)
    model = make_model(seed_geometry, "physical", ("instrument",))
    s = inverse_kinematics(seed_geometry, poses)
    J = model.jacobian(model.zero(), s, poses)
    prob = build_problem(np.zeros((32, 6)), J, weights=row_weights(1.4),
                         parameter_names=model.parameter_names)
    ident = analyse_identifiability(prob.A, model.parameter_names)
    assert ident.rank == 42 and len(ident.dropped) == 6
    # Every null direction couples instrument parameters with base joints.
    for d in ident.null_directions:
        assert any(k.startswith("instrument.") for k in d) and any(k.startswith("b") for k in d)


def test_unknown_frames_are_identified_jointly(seed_geometry, rng):
    from pincal.error_models.frames import compose_poses

    actual = load_error_set("table3").actual(seed_geometry)
    poses = random_poses(seed_geometry, 40, rng)
    s = inverse_kinematics(seed_geometry, poses)
    inst = np.array([0.02, -0.01, 0.005, 0.01, -0.02, 0.015])  # small instrument offset
    targ = np.array([0.03, 0.01, 0.02, 0.0, 0.0, 0.0])
    base = forward_kinematics(actual, s).poses
    measured = compose_poses(compose_poses(np.broadcast_to(inst, base.shape), base),
                             np.broadcast_to(targ, base.shape))
    meas = Measurements(s, measured)
    with pytest.warns(PincalWarning, match="not identifiable"):
        res = calibrate_hexapod(seed_geometry, meas, unknown_frames=("instrument", "target"))
    assert res.rank == 42  # 54 parameters, 12 absorbed by the joints
    assert res.after.position_max < 1e-9 and res.after.orientation_max < 1e-9
    assert "measurement_frames" in res.notes


def test_position_only_measurements(seed_geometry, rng):
    actual = load_error_set("table3").actual(seed_geometry)
    poses = random_poses(seed_geometry, 40, rng)
    full = simulate(seed_geometry, actual, poses)
    pos_only = Measurements(full.readings, full.poses * [1, 1, 1, 0, 0, 0], components=POSITION_ONLY)
    with pytest.warns(PincalWarning):
        res = calibrate_hexapod(seed_geometry, pos_only)
    # Position of the platform origin alone cannot see everything (rank < 42), but fits exactly.
    assert res.rank < 42
    assert res.after.position_max < 1e-9


def test_seed60_calibration_is_the_papers_linear_fit_without_a_bad_geometry(seed_geometry, rng):
    actual = load_error_set("table2").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng))
    with pytest.warns(PincalWarning):  # 24 of 60 parameters are not identifiable
        res = calibrate_hexapod(seed_geometry, meas, model="seed60")
    assert res.rank == 36 and res.iterations == 1
    assert "left_out" in res.notes and len(res.notes["left_out"]) == 18
    # Its own linear model fits (after = the linear model's residuals) ...
    assert res.after_model == "linear model"
    np.testing.assert_allclose(res.residuals_after, res.linear_fit_residuals, rtol=0, atol=1e-15)
    assert res.linear_fit.position_max < res.before.position_max
    # ... the geometry of its δl, δa, δb does not: none is written, and it says why.
    assert res.calibrated is None
    gate = res.notes["geometry"]
    assert not gate["written"] and "worse than the nominal robot" in gate["reason"]
    assert gate["fit"]["geometry"]["weighted_max_m"] > gate["fit"]["nominal"]["weighted_max_m"]


def test_regularisation_reduces_parameter_norm(seed_geometry, rng):
    actual = load_error_set("table3").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 1e-5, rng)
    free = calibrate_hexapod(seed_geometry, meas, method="ls")
    reg = calibrate_hexapod(seed_geometry, meas, method="ls", regularization=1.0)
    assert np.linalg.norm(reg.delta) < np.linalg.norm(free.delta)


def test_result_dict_has_units_and_names(seed_geometry, rng):
    actual = load_error_set("table3").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng))
    d = calibrate_hexapod(seed_geometry, meas).to_dict()
    assert d["parameters"][0]["name"] == "l0_1" and d["parameters"][0]["unit"] == "mm"
    assert d["fit"]["after"]["units"] == {"position": "mm", "orientation": "deg"}
    assert d["rank"] == 42 and d["solver"] in ("proxsuite", "lapack", "highs", "exchange")
    import json

    json.dumps(d)  # serialisable


@pytest.mark.parametrize("strategy", ["auto", "full"])
def test_iterated_linf_converges_with_noise_and_repeated_poses(seed_geometry, strategy):
    """The minimax optimum is a face with noisy data, and repeated poses make the LP
    degenerate: the iteration must still converge, not wander along the face."""
    rng = np.random.default_rng(77)
    actual = load_error_set("table3").actual(seed_geometry)
    poses = random_poses(seed_geometry, 24, rng)
    poses = np.vstack([poses, poses[:8]])  # 8 repeated poses
    meas = simulate(seed_geometry, actual, poses, 1e-5, rng)
    res = calibrate_hexapod(seed_geometry, meas, method="linf", strategy=strategy, outliers="off")
    assert res.converged and res.iterations <= 8
    ls = calibrate_hexapod(seed_geometry, meas, method="ls", outliers="off")
    assert res.objective_after <= fit_max(ls, res.weights) * (1 + 1e-9)


def fit_max(result, weights):
    return float(np.max(np.abs(result.residuals_after * weights)))


def test_penalised_linf_fit_is_not_undone_by_the_tie_break(seed_geometry):
    """The final tie-break step is unpenalised: it must not run after a regularised fit."""
    rng = np.random.default_rng(12)
    actual = load_error_set("table3").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 1e-5, rng)
    kw = dict(method="linf", outliers="off")
    free = calibrate_hexapod(seed_geometry, meas, **kw)
    reg = calibrate_hexapod(seed_geometry, meas, regularization=1.0, **kw)
    plain = calibrate_hexapod(seed_geometry, meas, regularization=1.0, tiebreak=False, **kw)
    np.testing.assert_array_equal(reg.delta, plain.delta)
    assert np.linalg.norm(reg.delta) < 0.5 * np.linalg.norm(free.delta)  # the penalty acts


def test_one_linearisation_is_the_tie_break_point_of_that_linearisation(seed_geometry):
    """max_iter=1 (seed60, as the paper): exactly one linear problem is solved."""
    from pincal.identify.minimax import least_squares_among_minimax
    from pincal.identify.solvers import solve

    rng = np.random.default_rng(13)
    actual = load_error_set("table2").actual(seed_geometry)
    meas = simulate(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 1e-5, rng)
    res = calibrate_hexapod(seed_geometry, meas, model="physical", method="linf", max_iter=1,
                            outliers="off")
    assert res.iterations == 1
    m = PhysicalModel(seed_geometry)
    r, pred = m.residuals(m.zero(), meas.readings, meas.poses)
    prob = build_problem(r, m.jacobian(m.zero(), meas.readings, pred), weights=res.weights,
                         parameter_names=m.parameter_names)
    x = least_squares_among_minimax(prob.A, prob.b, solve(prob.A, prob.b, method="linf").x)
    # (to the tie-break QP's accuracy: calibrate solves the scaled correction to the LS point)
    np.testing.assert_allclose(res.delta, x, rtol=0, atol=1e-6 * np.abs(x).max())
