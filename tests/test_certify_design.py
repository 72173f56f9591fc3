"""The design criterion "bound": the certified bound predicted before measuring."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from pincal.design import _bound_exchange, _bound_from_M, _info, criterion_value, make_design
from pincal.mechanisms.hexapod.design import hexapod_design_space


@pytest.fixture(autouse=True)
def single_threaded_blas():
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def space(seed_geometry):
    sp = hexapod_design_space(seed_geometry)
    sp.calibrate_scaling(np.random.default_rng(0))
    return sp


def test_coordinate_exchange_on_the_bound_beats_random_designs(space):
    randoms = [make_design(space, "random", 24, np.random.default_rng(100 + k), "bound")
               for k in range(20)]
    ce = make_design(space, "coordinate-exchange", 24, np.random.default_rng(7), "bound")
    assert ce.value() < min(r.value() for r in randoms)
    assert ce.value() == pytest.approx(criterion_value(space, ce.poses, "bound"), rel=1e-9)
    # It starts from the D-optimal design, so it is never worse than that on its criterion.
    d_opt = make_design(space, "coordinate-exchange", 24, np.random.default_rng(7), "d")
    assert ce.value() <= d_opt.bound_value * (1 + 1e-9)


def test_the_bound_is_the_largest_predicted_standard_deviation(space):
    poses = make_design(space, "random", 20, np.random.default_rng(3)).poses
    J = space.jacobian(poses)[..., space.columns] / space.column_scale
    A = J.reshape(-1, J.shape[-1])
    cov = np.linalg.inv(A.T @ A)  # parameter covariance per unit noise
    sd = np.sqrt(np.einsum("rp,pq,rq->r", space.reference, cov, space.reference))
    assert criterion_value(space, poses, "bound") == pytest.approx(sd.max(), rel=1e-9)
    # Scale-free: the result does not depend on how the columns were scaled.
    assert sd.max() > 0 and np.isfinite(sd.max())


def test_rank_update_scoring_matches_direct_solves(space):
    rng = np.random.default_rng(4)
    poses = make_design(space, "random", 16, rng).poses
    Mi = _info(space, space.jacobian(poses))
    Mk = Mi.sum(axis=0) - Mi[3]
    cand = make_design(space, "random", 5, rng).poses
    Jc = space.jacobian(cand)[..., space.columns] / space.column_scale
    direct = _bound_from_M(Mk + _info(space, space.jacobian(cand)), space.reference)
    np.testing.assert_allclose(_bound_exchange(Mk, Jc, space.reference), direct, rtol=1e-8)
    # Too few poses: singular information matrices score as infinitely bad.
    few = make_design(space, "random", 3, rng).poses
    assert criterion_value(space, few, "bound") == np.inf


def test_plan_cli_bound_criterion(tmp_path, run_cli):
    code, out, err = run_cli("plan", "seed-hexapod", "--poses", "12", "--criterion", "bound",
                             "-o", tmp_path / "p.csv")
    assert code == 0, err
    assert "bound/noise" in out
    assert "predicted bound per unit noise" in (tmp_path / "p.csv").read_text()
