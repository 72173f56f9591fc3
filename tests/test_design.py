import numpy as np
import pytest

from pincal.design import criterion_value, make_design
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.kinematics import (
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
)


@pytest.fixture(scope="module")
def space(seed_geometry):
    sp = hexapod_design_space(seed_geometry, max_condition=3.0)
    sp.calibrate_scaling(np.random.default_rng(0))
    return sp


def assert_feasible(geometry, poses, max_condition):
    lim = geometry.workspace_absolute()
    assert np.all(poses >= lim[:, 0] - 1e-12) and np.all(poses <= lim[:, 1] + 1e-12)
    s = inverse_kinematics(geometry, poses)
    assert np.all(s >= geometry.stroke[0]) and np.all(s <= geometry.stroke[1])
    assert np.all(jacobian_condition(geometry, leg_jacobian(geometry, poses)) <= max_condition)


@pytest.mark.parametrize("kind", ["random", "factorial", "coordinate-exchange"])
def test_every_design_respects_workspace_stroke_and_singularity_margin(seed_geometry, space, kind):
    d = make_design(space, kind, 24, np.random.default_rng(1), "d")
    assert d.poses.shape == (24, 6)
    assert_feasible(seed_geometry, d.poses, 3.0)


def test_tight_stroke_pulls_factorial_corners_inwards(seed_geometry):
    g = seed_geometry.replace(stroke=(-0.6, 0.6))
    sp = hexapod_design_space(g)
    d = make_design(sp, "factorial", 64, np.random.default_rng(0), "d")
    assert_feasible(g, d.poses, 50.0)
    lim = g.workspace_absolute()
    on_limits = np.isclose(d.poses, lim[:, 0]) | np.isclose(d.poses, lim[:, 1])
    assert not np.all(on_limits)  # some corners had to move


@pytest.mark.parametrize("criterion", ["d", "cond"])
def test_coordinate_exchange_beats_best_of_20_random_designs(space, criterion):
    randoms = [make_design(space, "random", 32, np.random.default_rng(100 + k), criterion).value()
               for k in range(20)]
    ce = make_design(space, "coordinate-exchange", 32, np.random.default_rng(7), criterion)
    if criterion == "d":
        assert ce.value() > max(randoms)
    else:
        assert ce.value() < min(randoms)
    # The reported value is the criterion of the returned poses.
    assert ce.value() == pytest.approx(criterion_value(space, ce.poses, criterion), rel=1e-12)


def test_designs_are_reproducible_by_seed(space):
    a = make_design(space, "coordinate-exchange", 12, np.random.default_rng(3), "d")
    b = make_design(space, "coordinate-exchange", 12, np.random.default_rng(3), "d")
    np.testing.assert_array_equal(a.poses, b.poses)


def test_plan_cli(tmp_path, run_cli):
    code, out, err = run_cli("plan", "seed-hexapod", "--poses", "16", "--design", "coordinate-exchange",
                             "--criterion", "cond", "--seed", "2", "-o", tmp_path / "p.csv")
    assert code == 0, err
    assert "best of 20 random designs" in out
    text = (tmp_path / "p.csv").read_text()
    assert "x_mm" in text and text.count("\nP0") == 16
    code, _, err = run_cli("plan", "seed-hexapod", "--poses", "0", "-o", tmp_path / "q.csv")
    assert code == 2
