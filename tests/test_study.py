"""A small study end to end: deterministic, executor-agnostic, with the paper's metrics."""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error
from pincal.study import (
    DEFAULT_POSE_SETS,
    PoseSetSpec,
    StudyConfig,
    model_verification,
    run_study,
    table7,
    verification_path,
)
from tests.conftest import random_poses

SMALL = StudyConfig(error_sets=("table4",), noise_mm=(0.0001, 0.05),
                    pose_sets=(PoseSetSpec("1", "random", 20), PoseSetSpec("3", "coordinate-exchange", 20)),
                    repeats=2, n_eval=30, seed=3)


@pytest.fixture(scope="module")
def small_rows(seed_geometry):
    return run_study(seed_geometry, SMALL, workers=1, progress=False)


def test_rows_cover_the_grid_with_paper_metrics(small_rows):
    assert len(small_rows) == SMALL.n_cases() * 2 * 2  # x models x methods
    r = small_rows[0]
    for key in ("param_reduction_pct", "pos_max_before_mm", "pos_max_after_mm", "rot_max_after_deg",
                "pos_reduction_pct", "rank", "error_set", "noise_mm", "pose_set", "model", "method"):
        assert key in r
    phys_low = [r for r in small_rows if r["model"] == "physical" and r["noise_mm"] == 0.0001]
    # With noise far below the parameter errors the physical model recovers the robot ...
    assert all(r["pos_reduction_pct"] > 99.0 and r["param_reduction_pct"] > 80.0 for r in phys_low)
    # ... and more noise means worse identification.
    phys_high = [r for r in small_rows if r["model"] == "physical" and r["noise_mm"] == 0.05]
    assert np.mean([r["pos_max_after_mm"] for r in phys_high]) > np.mean(
        [r["pos_max_after_mm"] for r in phys_low])
    assert {r["rank"] for r in small_rows if r["model"] == "seed60"} == {36}


def test_results_do_not_depend_on_workers_or_executor(seed_geometry, small_rows):
    # Any concurrent.futures executor (a dask.distributed client's would do): here a
    # process pool given by the caller.
    with ProcessPoolExecutor(max_workers=2) as pool:
        threaded = run_study(seed_geometry, SMALL, executor=pool, progress=False)
    keys = ("param_rms_error_mm", "pos_max_after_mm", "rot_max_after_deg")
    for a, b in zip(small_rows, threaded):
        assert (a["case"], a["model"], a["method"]) == (b["case"], b["model"], b["method"])
        if a["model"] == "seed60":
            # seed60 is rank deficient on a symmetric robot: which of several equally
            # well-conditioned columns QR pivoting keeps can hinge on the last bit.
            assert a["rank"] == b["rank"]
            continue
        for k in keys:
            # Identical up to floating-point reordering inside the LP solvers' vector code.
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12)


def test_process_pool_gives_identical_results(seed_geometry):
    cfg = StudyConfig(error_sets=("table3",), noise_mm=(0.01,), pose_sets=(DEFAULT_POSE_SETS[0],),
                      repeats=2, n_eval=20, seed=1, models=("physical",), methods=("ls",))
    serial = run_study(seed_geometry, cfg, workers=1, progress=False)
    parallel = run_study(seed_geometry, cfg, workers=2, progress=False)
    assert [r["pos_max_after_mm"] for r in serial] == pytest.approx(
        [r["pos_max_after_mm"] for r in parallel], rel=1e-9, abs=1e-12)


def test_model_verification_physical_predicts_seed60_does_not(seed_geometry):
    ver = model_verification(seed_geometry, load_error_set("table2"), verification_path(seed_geometry, 20))
    true = ver["true"]
    phys_err = np.abs(ver["physical"] - true).max()
    seed_err = np.abs(ver["seed60"] - true).max()
    assert phys_err < 0.01 * np.abs(true).max()
    assert seed_err > 0.5 * np.abs(true).max()


def test_table7_layout(seed_geometry):
    t7 = table7(seed_geometry, load_error_set("table2"), noise_mm=0.01, seed=0)
    for key in ("before", "linf", "ls"):
        ind = t7[key]
        assert ind.n == 24
        assert ind.position_range > 0 and ind.position_rms >= ind.position_mean
    assert t7["linf"].position_max < 0.1 * t7["before"].position_max


def test_study_cli_quick(tmp_path, run_cli):
    code, out, err = run_cli("study", "--quick", "--evaluate", "paper", "-o", tmp_path / "s",
                             "--no-progress", "--workers", "1")
    assert code == 0, err
    assert "after evaluated: paper" in out
    for name in ("study.csv", "summary.csv", "table7.md", "verification.csv", "study.json",
                 "fig4_verification_position.png", "fig9_position_vs_noise.png",
                 "fig9_position_vs_noise_seed60.png", "fig10_orientation_vs_noise_seed60.png"):
        assert (tmp_path / "s" / name).exists(), name
    t7 = (tmp_path / "s" / "table7.md").read_text()
    assert "Maximum error" in t7
    _replaced_only_while_all_is_pincals(tmp_path / "s", "study_folder")
    assert "## physical model" in t7 and "## seed60 model" in t7 and "After: paper" in t7


# ---------------------------------------------------------------------- evaluations
def test_rows_carry_every_evaluation_and_the_chosen_one_is_plain(seed_geometry, small_rows):
    from pincal.study import EVALUATIONS

    for r in small_rows:
        assert r["evaluate"] == "robot"
        for ev in EVALUATIONS:
            for col in (f"pos_max_before_{ev}_mm", f"pos_max_after_{ev}_mm",
                        f"rot_max_before_{ev}_deg", f"rot_max_after_{ev}_deg"):
                assert np.isfinite(r[col]) and r[col] >= 0, col
        assert r["pos_max_after_mm"] == r["pos_max_after_robot_mm"]
    cfg = StudyConfig(**{**SMALL.to_dict(), "pose_sets": SMALL.pose_sets, "evaluate": "paper",
                         "noise_mm": (0.0001,), "models": ("physical",), "repeats": 1})
    paper = run_study(seed_geometry, cfg, workers=1, progress=False)
    assert all(r["pos_max_after_mm"] == r["pos_max_after_paper_mm"] for r in paper)
    assert all(r["pos_reduction_pct"] == pytest.approx(
        100 * (1 - r["pos_max_after_paper_mm"] / r["pos_max_before_paper_mm"])) for r in paper)


def test_the_three_evaluations_mean_what_they_say(seed_geometry):
    """paper = J (dp_true - dp) with the model's Jacobian; robot = true robot through the
    calibrated geometry; linear = true robot at the linearly corrected pose. For the exact
    (physical) model all three agree to first order; for seed60 they do not."""
    from pincal.instruments import PoseInstrument
    from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
    from pincal.mechanisms.hexapod.simulate import simulate_measurements
    from pincal.study import evaluate_after

    errors = load_error_set("table4")
    actual = errors.actual(seed_geometry)
    rng = np.random.default_rng(4)
    fit = random_poses(seed_geometry, 32, rng)
    ev = random_poses(seed_geometry, 40, rng)
    sim = simulate_measurements(seed_geometry, actual, fit, PoseInstrument(1e-7, 1.4), rng)
    for model, true in (("physical", errors.physical_delta(seed_geometry)),
                        ("seed60", errors.seed60_delta(seed_geometry))):
        res = calibrate_hexapod(seed_geometry, sim.measurements, model=model, method="ls",
                                outliers="off", geometry_check=False)
        out = evaluate_after(model, seed_geometry, actual, res.delta, true, ev)
        em = (PhysicalModel if model == "physical" else Seed60Model)(seed_geometry)
        s = inverse_kinematics(seed_geometry, ev)
        J = em.jacobian(em.zero(), s, ev)
        np.testing.assert_allclose(out["paper"][0], np.einsum("nkp,p->nk", J, true), atol=1e-15)
        np.testing.assert_allclose(out["paper"][1], np.einsum("nkp,p->nk", J, true - res.delta),
                                   atol=1e-15)
        true_before = pose_error(forward_kinematics(actual, s).poses, ev)
        np.testing.assert_allclose(out["robot"][0], true_before, atol=1e-11)
        np.testing.assert_allclose(out["linear"][0], true_before, atol=1e-11)
        g = em.geometry(res.delta)
        np.testing.assert_allclose(out["robot"][1], pose_error(
            forward_kinematics(actual, inverse_kinematics(g, ev)).poses, ev), atol=1e-11)
        after = {k: np.abs(v[1][:, :3]).max() for k, v in out.items()}
        before = np.abs(true_before[:, :3]).max()
        if model == "physical":  # exact model, tiny noise: every evaluation ~ 0
            assert max(after.values()) < 1e-3 * before
        else:
            # seed60's linear correction removes most of the error; its geometry does not.
            assert after["linear"] < 0.5 * before < after["robot"]


def test_win_rates_pair_the_methods_of_each_trial():
    from pincal.study import explanation_statements, markdown_win_rates, win_rates

    def row(case, model, method, pos):
        r = {"case": case, "model": model, "method": method, "noise_mm": 0.001,
             "error_set": "II", "instrument": "points", "noise_distribution": "gaussian"}
        for ev in ("robot", "paper", "linear"):
            r[f"pos_max_after_{ev}_mm"] = pos[ev]
        return r

    rows = []
    for case in range(4):  # L∞ smaller on robot in cases 0-2; paper never; linear ties count no win
        rows.append(row(case, "physical", "linf", {"robot": 1.0, "paper": 2.0, "linear": 1.0}))
        rows.append(row(case, "physical", "ls", {"robot": 1.5 if case < 3 else 0.5, "paper": 1.0,
                                                 "linear": 1.0}))
    rows.append(row(9, "physical", "linf", {"robot": 0.0, "paper": 0.0, "linear": 0.0}))  # unpaired
    cells = {c["evaluate"]: c for c in win_rates(rows)}
    assert (cells["robot"]["linf_wins"], cells["robot"]["trials"]) == (3, 4)
    assert cells["robot"]["win_rate"] == 0.75
    assert (cells["paper"]["linf_wins"], cells["linear"]["linf_wins"]) == (0, 0)
    assert cells["robot"]["median_linf_mm"] == 1.0 and cells["robot"]["median_ls_mm"] == 1.5
    table = markdown_win_rates(list(cells.values()))
    assert "| physical | robot | 3/4 |" in table
    text = " ".join(explanation_statements(list(cells.values())))
    assert "physical, robot evaluation, noise 0.001 mm: L∞ gives the smaller maximum error in 3 " \
           "of 4 trials (75 %)" in text


def test_explanation_study_runs_every_cell(seed_geometry):
    from pincal.study import explanation_study, model_error_statements, win_rates

    rows = explanation_study(seed_geometry, trials=2, noise_mm=(0.001,), instruments=("pose",),
                             distributions=("uniform",), n_eval=20, workers=1,
                             pose_set=PoseSetSpec("3", "random", 24))
    assert len(rows) == 2 * 2 * 2  # trials x models x methods
    assert {r["instrument"] for r in rows} == {"pose"}
    cells = win_rates(rows)
    assert len(cells) == 2 * 3 and all(c["trials"] == 2 for c in cells)
    text = " ".join(model_error_statements(rows))
    assert "seed60, noise 0.001 mm: least-squares fit leaves a median RMS residual" in text


# ---------------------------------------------------------------------- pose sets
def test_paper_pose_sets_follow_the_published_rule(seed_geometry):
    from pincal.design import criterion_value
    from pincal.mechanisms.hexapod.design import hexapod_design_space
    from pincal.study import paper_pose_sets

    specs = (PoseSetSpec("1", "random", 32), PoseSetSpec("2", "factorial", 24))
    sets = paper_pose_sets(seed_geometry, specs, seed=0)
    assert sets["1"].shape == (32, 6) and sets["2"].shape == (24, 6)
    space = hexapod_design_space(seed_geometry, model="seed60")
    assert np.all(space.feasible(sets["1"])) and np.all(space.feasible(sets["2"]))
    # Set 2: corners of the workspace box (pulled in where infeasible), distinct.
    lim = seed_geometry.workspace_absolute()
    centre = lim.mean(axis=1)
    rel = (sets["2"] - centre) / (lim[:, 1] - centre)
    assert np.all(np.abs(rel) > 0.5) and len(np.unique(np.sign(rel), axis=0)) == 24
    # Chosen by the paper's criterion: a lower condition number of the seed60 Jacobian than
    # pincal's D-optimal factorial set of the same size.
    from pincal.study import design_pose_sets

    pincal_set = design_pose_sets(seed_geometry, StudyConfig(pose_sets=specs[1:]))["2"]
    space.calibrate_scaling(np.random.default_rng(0))
    assert criterion_value(space, sets["2"], "cond") < criterion_value(space, pincal_set, "cond")


def test_evenly_distributed_poses_are_feasible_and_spread(seed_geometry):
    from scipy.stats import qmc

    from pincal.design import evenly_distributed, sample_feasible
    from pincal.mechanisms.hexapod.design import hexapod_design_space

    space = hexapod_design_space(seed_geometry)
    a = evenly_distributed(space, 24, np.random.default_rng(1))
    b = evenly_distributed(space, 24, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (24, 6) and np.all(space.feasible(a))
    lo, hi = space.bounds[:, 0], space.bounds[:, 1]
    disc = qmc.discrepancy((a - lo) / (hi - lo))
    rand = [qmc.discrepancy((sample_feasible(space, 24, np.random.default_rng(k)) - lo) / (hi - lo))
            for k in range(10)]
    assert disc < np.median(rand)


def test_table7_both_ways_and_both_models(seed_geometry):
    t = {}
    for model in ("physical", "seed60"):
        for ev in ("robot", "paper", "linear"):
            t[model, ev] = table7(seed_geometry, "table2", noise_mm=0.01, seed=0, model=model,
                                  evaluate=ev)
            assert t[model, ev]["linf"].n == 24 and t[model, ev]["model"] == model
    # The physical model: every evaluation agrees the robot is fixed to the noise level.
    for ev in ("robot", "paper", "linear"):
        assert t["physical", ev]["ls"].position_max < 0.05 * t["physical", "robot"]["before"].position_max
    # seed60: the linear correction removes most of the error, as the paper's Table 7 reports;
    # the geometry of its dl, da, db does not.
    before = t["seed60", "linear"]["before"].position_max
    assert t["seed60", "linear"]["linf"].position_max < 0.3 * before
    assert t["seed60", "robot"]["linf"].position_max > before
    # Every model and evaluation saw the same poses.
    assert all(np.array_equal(v["verify_poses"], t["physical", "robot"]["verify_poses"])
               for v in t.values())


def test_study_cli_explain(tmp_path, run_cli):
    code, out, err = run_cli("study", "--quick", "--explain", "-o", tmp_path / "x", "--no-progress",
                             "--workers", "1", "--trials", "2")
    assert code == 0, err
    md = (tmp_path / "x" / "explanation.md").read_text()
    assert "| seed60 | linear |" in md and "least-squares fit leaves" in md
    for name in ("explanation.csv", "win_rates.csv", "explanation.json"):
        assert (tmp_path / "x" / name).exists()
    _replaced_only_while_all_is_pincals(tmp_path / "x", "explain_folder")


def _replaced_only_while_all_is_pincals(folder, kind):
    """--force would replace the folder the study just wrote, but not with a file of the
    user's in it, nor as the other kind of study folder."""
    import pincal.cli.study as study_cli
    from pincal.exceptions import UsageError
    from pincal.io.folders import check_folder_target

    assert check_folder_target(folder, force=True, kind=getattr(study_cli, kind)()) == folder
    other = "explain_folder" if kind == "study_folder" else "study_folder"
    with pytest.raises(UsageError, match="not a pincal result"):
        check_folder_target(folder, force=True, kind=getattr(study_cli, other)())
    (folder / "thesis.tex").write_text("mine")
    with pytest.raises(UsageError, match="1 entry pincal does not write into a study.*thesis.tex"):
        check_folder_target(folder, force=True, kind=getattr(study_cli, kind)())


def test_table7_trials_repeat_the_noise_not_the_poses(seed_geometry):
    from pincal.study import markdown_table7_trials, table7_trials

    a = table7(seed_geometry, "table2", model="seed60", evaluate="linear", noise_seed=0)
    b = table7(seed_geometry, "table2", model="seed60", evaluate="linear", noise_seed=1)
    np.testing.assert_array_equal(a["verify_poses"], b["verify_poses"])
    assert not np.array_equal(a["per_pose"]["before"], b["per_pose"]["before"])
    rows = table7_trials(seed_geometry, trials=2, cases=(("seed60", "linear"),))
    assert rows[0]["trials"] == 2 and 0 <= rows[0]["position_linf_wins"] <= 2
    # The paper's model used as a linear correction removes most of Table 2's error.
    assert 70 < rows[0]["position_median_reduction_ls_pct"] < 99
    assert "| seed60 | linear | " in markdown_table7_trials(rows)
