import numpy as np
import pytest

from pincal.exceptions import InputError
from pincal.instruments import (
    DistanceInstrument,
    PointsInstrument,
    PositionInstrument,
    default_targets,
    fit_pose_to_points,
    pose_from_distances,
)
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from pincal.rotations import pose_error, pose_to_transform
from tests.conftest import random_poses


def test_pose_from_points_is_exact_on_noise_free_points(seed_geometry, rng):
    poses = random_poses(seed_geometry, 100, rng)
    T = default_targets(1.4)
    R, t = pose_to_transform(poses)
    pts = np.einsum("nij,kj->nki", R, T) + t[:, None]
    np.testing.assert_allclose(pose_error(fit_pose_to_points(T, pts), poses), 0.0, rtol=0, atol=1e-13)


def test_pose_from_points_is_unbiased_on_noisy_points(rng):
    true = np.tile([0.1, -0.2, 3.0, 0.05, -0.1, 0.3], (4000, 1))
    sigma = 1e-4
    reading = PointsInstrument(default_targets(1.0), sigma).measure(true, rng)
    e = pose_error(reading.poses, true)
    sem = e.std(axis=0) / np.sqrt(len(e))
    # The mean error is within 4 standard errors of zero on every component ...
    assert np.all(np.abs(e.mean(axis=0)) < 4 * sem)
    # ... and the spread is what the noise implies (about sigma / sqrt(4) for positions).
    assert 0.3 * sigma < e[:, :3].std() < 1.0 * sigma


def test_collinear_targets_are_refused():
    with pytest.raises(InputError, match="collinear"):
        fit_pose_to_points([[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.zeros((1, 3, 3)))


def test_position_instrument_measures_the_target_only(rng):
    true = np.array([[0.0, 0.0, 3.0, 0.0, 0.0, np.pi / 2]])
    r = PositionInstrument(np.array([1.0, 0.0, 0.0]), 0.0).measure(true, rng)
    np.testing.assert_allclose(r.poses[0, :3], [0.0, 1.0, 3.0], rtol=0, atol=1e-15)
    assert r.components == (True, True, True, False, False, False)


def test_pose_from_distances_recovers_pose_and_propagates_noise(rng):
    inst = DistanceInstrument.default(1.4, 1.5, 2e-5)
    true = np.tile([0.05, 0.1, 3.1, 0.02, -0.03, 0.05], (400, 1))
    r = inst.measure(true, rng, commanded=true + 1e-3)
    e = pose_error(r.poses, true)
    predicted_sd = np.sqrt(np.diag(r.covariance[0]))
    measured_sd = e.std(axis=0)
    np.testing.assert_allclose(measured_sd, predicted_sd, rtol=0.2)
    exact = DistanceInstrument(inst.spheres_platform, inst.spheres_base, 0.0).measure(true[:1], rng)
    np.testing.assert_allclose(pose_error(exact.poses, true[:1]), 0.0, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="need all pairs"):
        pose_from_distances(inst.spheres_platform, inst.spheres_base, np.ones(4), true[0])


def test_simulation_commands_with_nominal_and_moves_the_actual_robot(seed_geometry, rng):
    actual = load_error_set("table2").actual(seed_geometry)
    poses = random_poses(seed_geometry, 10, rng)
    sim = simulate_measurements(seed_geometry, actual, poses, PointsInstrument(default_targets(1.4), 0.0), rng)
    np.testing.assert_allclose(sim.readings, inverse_kinematics(seed_geometry, poses), rtol=0, atol=0)
    np.testing.assert_allclose(pose_error(sim.true_poses, forward_kinematics(actual, sim.readings).poses),
                               0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pose_error(sim.measurements.poses, sim.true_poses), 0.0, rtol=0, atol=1e-12)
