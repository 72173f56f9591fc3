"""A small study end to end: deterministic, executor-agnostic, with the paper's metrics."""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.study import (
    DEFAULT_POSE_SETS,
    PoseSetSpec,
    StudyConfig,
    model_verification,
    run_study,
    table7,
    verification_path,
)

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
    code, out, err = run_cli("study", "--quick", "-o", tmp_path / "s", "--no-progress", "--workers", "1")
    assert code == 0, err
    for name in ("study.csv", "summary.csv", "table7.md", "verification.csv", "study.json",
                 "fig4_verification_position.png", "fig9_position_vs_noise.png"):
        assert (tmp_path / "s" / name).exists(), name
    assert "Maximum error" in (tmp_path / "s" / "table7.md").read_text()
