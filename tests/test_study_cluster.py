"""`pincal study --scheduler`: the cases on a Dask cluster give the local pool's results.

The cluster is a LocalCluster listening on 127.0.0.1 only (TCP, no dashboard), so the
test needs no network beyond the loopback interface."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("distributed")

from pincal.exceptions import UsageError  # noqa: E402
from pincal.study import PoseSetSpec, StudyConfig, dask_executor, run_study  # noqa: E402

TINY = StudyConfig(error_sets=("table4",), noise_mm=(0.01,),
                   pose_sets=(PoseSetSpec("1", "random", 20),), repeats=2, n_eval=20, seed=4)


@pytest.fixture(scope="module")
def scheduler():
    import logging

    from distributed import LocalCluster

    logging.getLogger("distributed").setLevel(logging.ERROR)
    # One worker thread: BLAS thread limits are per process, so cases must not share a
    # process concurrently (pincal's default pool uses processes for the same reason).
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                      host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


def _assert_same_rows(a_rows, b_rows):
    assert len(a_rows) == len(b_rows) > 0
    for a, b in zip(a_rows, b_rows):
        assert (a["case"], a["model"], a["method"]) == (b["case"], b["model"], b["method"])
        for k, v in a.items():
            if k == "time_s":
                continue
            if isinstance(v, float):
                assert math.isclose(v, b[k], rel_tol=1e-9, abs_tol=1e-12), (k, v, b[k])
            else:
                assert v == b[k], k


def test_cluster_results_equal_the_local_pool(seed_geometry, scheduler):
    local = run_study(seed_geometry, TINY, workers=2, progress=False)
    with dask_executor(scheduler) as ex:
        remote = run_study(seed_geometry, TINY, executor=ex, progress=False)
    _assert_same_rows(local, remote)


def test_study_command_on_a_cluster_writes_the_whole_folder(tmp_path, run_cli, scheduler):
    code, out, err = run_cli("study", "--quick", "--noise-mm", "0.01", "--scheduler", scheduler,
                             "-o", tmp_path / "s")
    assert code == 0, err
    assert "4/4 cases" in err  # the progress bar runs on the cluster's results too
    meta = json.loads((tmp_path / "s" / "study.json").read_text())
    assert meta["scheduler"] == scheduler and meta["runs"] == 16
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_unreachable_scheduler_is_a_usage_error():
    with pytest.raises(UsageError, match="cannot reach a Dask scheduler"):
        with dask_executor("tcp://127.0.0.1:9", timeout=1):
            pass
