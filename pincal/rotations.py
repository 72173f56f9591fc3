"""Rotations and pose errors, vectorised over leading axes.

Pose convention (paper eq. 2): a pose is ``q = [x, y, z, roll, pitch, yaw]``
with ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; ``R`` maps platform coordinates to
base coordinates and ``t = [x, y, z]`` is the platform origin in the base frame.

All functions accept arrays with any number of leading (batch) axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "skew",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "so3_exp",
    "so3_log",
    "pose_to_transform",
    "pose_error",
    "rpy_rate_to_omega",
]

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """Skew-symmetric matrices ``[v]x`` with ``[v]x @ w == cross(v, w)``; shape (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rpy_to_matrix(rpy: ArrayLike) -> Array:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for ``rpy = [roll, pitch, yaw]`` [rad] (paper eq. 2)."""
    rpy = np.asarray(rpy, dtype=float)
    cr, cp, cy = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    sr, sp, sy = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def matrix_to_rpy(R: ArrayLike) -> Array:
    """Inverse of :func:`rpy_to_matrix`, pitch in [-pi/2, pi/2], roll and yaw in (-pi, pi]."""
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = np.arctan2(-R[..., 2, 0], np.hypot(R[..., 2, 1], R[..., 2, 2]))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def so3_exp(omega: ArrayLike) -> Array:
    """Rotation matrices ``exp([omega]x)`` (Rodrigues), stable near zero."""
    w = np.asarray(omega, dtype=float)
    theta2 = np.einsum("...i,...i->...", w, w)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    # Taylor series below 1e-4 rad keep full precision.
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - np.cos(safe)) / safe**2)
    K = skew(w)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def so3_log(R: ArrayLike) -> Array:
    """Rotation vectors ``omega`` with ``so3_exp(omega) == R``, ``|omega| <= pi``."""
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cos_t = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    vee = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    sin_t = 0.5 * np.linalg.norm(vee, axis=-1)
    theta = np.arctan2(sin_t, cos_t)
    small = theta < 1e-4
    safe_sin = np.where(small, 1.0, np.sin(theta))
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * safe_sin))
    out = scale[..., None] * vee
    # Near pi the antisymmetric part vanishes: recover the axis from R + I.
    near_pi = theta > np.pi - 1e-3
    if np.any(near_pi):
        Rp = R[near_pi]
        th = theta[near_pi]
        S = (Rp + np.swapaxes(Rp, -1, -2)) / 2.0 - np.cos(th)[:, None, None] * np.eye(3)
        S = S / (1.0 - np.cos(th))[:, None, None]
        idx = np.argmax(np.einsum("nii->ni", S), axis=-1)
        axis = S[np.arange(len(idx)), idx] / np.sqrt(
            np.maximum(S[np.arange(len(idx)), idx, idx], 1e-300)
        )[:, None]
        v = vee[near_pi]
        sign = np.where(np.einsum("ni,ni->n", axis, v) < 0, -1.0, 1.0)
        out[near_pi] = (sign * th)[:, None] * axis
    return out


def pose_to_transform(pose: ArrayLike) -> tuple[Array, Array]:
    """``(R, t)`` of poses ``[x, y, z, roll, pitch, yaw]`` [m, rad]."""
    pose = np.asarray(pose, dtype=float)
    return rpy_to_matrix(pose[..., 3:6]), pose[..., 0:3].copy()


def pose_error(pose_a: ArrayLike, pose_b: ArrayLike) -> Array:
    """Pose error of ``a`` relative to ``b``: ``[t_a - t_b, log(R_a R_b^T)]``.

    The rotation part is a rotation vector in the base frame (the paper's eq. 9
    angular error vector, exact instead of first order). Units: [m, rad].
    """
    Ra, ta = pose_to_transform(pose_a)
    Rb, tb = pose_to_transform(pose_b)
    dR = Ra @ np.swapaxes(Rb, -1, -2)
    return np.concatenate([ta - tb, so3_log(dR)], axis=-1)


def rpy_rate_to_omega(rpy: ArrayLike) -> Array:
    """Matrix ``E`` with ``delta_omega = E @ [d_roll, d_pitch, d_yaw]`` (paper eq. 9)."""
    rpy = np.asarray(rpy, dtype=float)
    p, y = rpy[..., 1], rpy[..., 2]
    E = np.zeros(rpy.shape[:-1] + (3, 3))
    E[..., 0, 0] = np.cos(y) * np.cos(p)
    E[..., 0, 1] = -np.sin(y)
    E[..., 1, 0] = np.sin(y) * np.cos(p)
    E[..., 1, 1] = np.cos(y)
    E[..., 2, 0] = -np.sin(p)
    E[..., 2, 2] = 1.0
    return E
