import numpy as np
import pytest

from pincal.exceptions import ConvergenceError, InputError, SingularityError
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import (
    forward_kinematics,
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
    leg_lengths,
)
from pincal.rotations import matrix_to_rpy, pose_error, rpy_to_matrix, so3_exp
from tests.conftest import random_poses


def test_home_leg_vectors_match_paper_table1(seed_geometry):
    # Table 1 lists l_i = a_i + t_home - b_i in mm.
    table1_l = np.array([
        [-654.6, -2916.5, 3091.2], [-2198.5, -2025.2, 3091.2], [2853.1, 891.3, 3091.2],
        [2853.1, -891.3, 3091.2], [-2198.5, 2025.2, 3091.2], [-654.6, 2916.5, 3091.2],
    ])
    np.testing.assert_allclose(seed_geometry.home_leg_vectors() * 1e3, table1_l, rtol=0, atol=1e-9)
    np.testing.assert_allclose(inverse_kinematics(seed_geometry, seed_geometry.home_pose), 0.0,
                               rtol=0, atol=1e-15)


def test_ik_fk_round_trip_on_1000_random_poses(seed_geometry, rng):
    poses = random_poses(seed_geometry, 1000, rng)
    readings = inverse_kinematics(seed_geometry, poses)
    fk = forward_kinematics(seed_geometry, readings)
    assert fk.all_converged
    err = pose_error(fk.poses, poses)
    np.testing.assert_allclose(err[:, :3], 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(err[:, 3:], 0.0, rtol=0, atol=1e-9)
    # The leg equations hold to the tolerance at the returned poses.
    np.testing.assert_allclose(inverse_kinematics(seed_geometry, fk.poses), readings, rtol=0, atol=1e-11)
    assert fk.residual.max() <= 1e-12


def test_fk_accepts_initial_guesses_and_single_rows(seed_geometry, rng):
    pose = random_poses(seed_geometry, 1, rng)[0]
    s = inverse_kinematics(seed_geometry, pose)[0]
    fk = forward_kinematics(seed_geometry, s, initial_poses=pose + 1e-3)
    np.testing.assert_allclose(pose_error(fk.poses[0], pose), 0.0, rtol=0, atol=1e-10)
    assert fk.iterations[0] <= 4


def test_leg_jacobian_matches_finite_differences(seed_geometry, rng):
    pose = random_poses(seed_geometry, 1, rng)[0]
    J = leg_jacobian(seed_geometry, pose)[0]
    h = 1e-6
    R = rpy_to_matrix(pose[3:])
    Jn = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        plus, minus = pose.copy(), pose.copy()
        plus[:3] += d[:3]
        minus[:3] -= d[:3]
        plus[3:] = matrix_to_rpy(so3_exp(d[3:]) @ R)
        minus[3:] = matrix_to_rpy(so3_exp(-d[3:]) @ R)
        Jn[:, k] = (leg_lengths(seed_geometry, plus) - leg_lengths(seed_geometry, minus))[0] / (2 * h)
    np.testing.assert_allclose(J, Jn, rtol=0, atol=1e-8)


def test_workspace_is_far_from_singular(seed_geometry, rng):
    poses = random_poses(seed_geometry, 2000, rng)
    cond = jacobian_condition(seed_geometry, leg_jacobian(seed_geometry, poses))
    assert cond.max() < 5.0


def test_unreachable_readings_name_the_row(seed_geometry):
    s = np.zeros((3, 6))
    s[1] = [3.0, -3.0, 3.0, -3.0, 3.0, -3.0]  # legs of 7.3 m and 1.3 m: no assembly
    with pytest.raises((ConvergenceError, SingularityError)) as info:
        forward_kinematics(seed_geometry, s)
    assert info.value.rows == [2]
    assert "row" in str(info.value)
    fk = forward_kinematics(seed_geometry, s, raise_on_failure=False)
    assert fk.converged.tolist() == [True, False, True] or fk.condition[1] > 1e6


def test_singular_pose_is_reported_with_condition_number():
    # Platform joints identical to base joints' scaled copy, in the base plane: legs
    # all vertical at home is fine, but a flat platform at z = 0 is singular.
    ang = np.radians([0, 60, 120, 180, 240, 300])
    a = np.c_[np.cos(ang), np.sin(ang), np.zeros(6)]
    b = np.c_[2 * np.cos(ang + 0.2), 2 * np.sin(ang + 0.2), np.zeros(6)]
    g = HexapodGeometry.from_arrays("flat", a, b, [0, 0, 1.5, 0, 0, 0])
    singular_pose = np.array([0, 0, 0.0, 0, 0, 0])  # platform in the base plane
    cond = jacobian_condition(g, leg_jacobian(g, singular_pose))
    assert cond[0] > 1e6
    s = inverse_kinematics(g, singular_pose)
    with pytest.raises((SingularityError, ConvergenceError)) as info:
        forward_kinematics(g, s, initial_poses=singular_pose + [0, 0, 1e-3, 0, 0, 0])
    assert "condition" in str(info.value)


def test_bad_reading_arrays_are_input_errors(seed_geometry):
    with pytest.raises(InputError, match="shape"):
        forward_kinematics(seed_geometry, np.zeros((2, 5)))
    with pytest.raises(InputError, match="non-finite"):
        forward_kinematics(seed_geometry, np.full((1, 6), np.nan))
