import numpy as np
import pinocchio as pin
import pytest

from pincal.rotations import (
    matrix_to_rpy,
    pose_error,
    rpy_rate_to_omega,
    rpy_to_matrix,
    skew,
    so3_exp,
    so3_log,
)


def test_rpy_matches_paper_eq2_and_pinocchio(rng):
    rpy = rng.uniform(-1.5, 1.5, size=(200, 3))
    R = rpy_to_matrix(rpy)
    for k in range(20):
        Rz = pin.rpy.rpyToMatrix(0, 0, rpy[k, 2])
        Ry = pin.rpy.rpyToMatrix(0, rpy[k, 1], 0)
        Rx = pin.rpy.rpyToMatrix(rpy[k, 0], 0, 0)
        np.testing.assert_allclose(R[k], Rz @ Ry @ Rx, rtol=0, atol=1e-15)
        np.testing.assert_allclose(R[k], pin.rpy.rpyToMatrix(rpy[k]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(matrix_to_rpy(R), rpy, rtol=0, atol=1e-12)


def test_so3_exp_log_round_trip_including_small_and_near_pi(rng):
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, 1e-6, 100), rng.uniform(0, 3.0, 100),
                             rng.uniform(np.pi - 1e-4, np.pi - 1e-9, 100)])
    w = axes * angles[:, None]
    R = so3_exp(w)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               rtol=0, atol=1e-14)
    for k in range(0, 300, 15):
        np.testing.assert_allclose(R[k], pin.exp3(w[k]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(so3_log(R), w, rtol=0, atol=1e-9)


def test_skew_is_cross_product(rng):
    v, u = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(v), u), np.cross(v, u), rtol=0, atol=1e-15)


def test_pose_error_is_base_frame_rotation_vector(rng):
    pose = np.array([0.1, -0.2, 3.0, 0.1, -0.05, 0.2])
    dw = np.array([1e-3, -2e-3, 0.5e-3])
    Rb = rpy_to_matrix(pose[3:])
    moved = pose.copy()
    moved[:3] += [1e-3, 0, -2e-3]
    moved[3:] = matrix_to_rpy(so3_exp(dw) @ Rb)
    e = pose_error(moved, pose)
    np.testing.assert_allclose(e, [1e-3, 0, -2e-3, *dw], rtol=0, atol=1e-15)


@pytest.mark.parametrize("k", range(3))
def test_rpy_rate_matrix_matches_finite_differences(k):
    rpy = np.array([0.2, -0.3, 0.7])
    h = 1e-6
    d = np.zeros(3)
    d[k] = h
    dR = (rpy_to_matrix(rpy + d) - rpy_to_matrix(rpy - d)) / (2 * h)
    W = dR @ rpy_to_matrix(rpy).T  # = [omega]x per unit rate
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    np.testing.assert_allclose(rpy_rate_to_omega(rpy)[:, k], omega, rtol=0, atol=1e-9)
