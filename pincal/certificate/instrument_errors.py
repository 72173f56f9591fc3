"""How an instrument's error bound or noise maps to the weighted residual rows of the
identification problem (pose, points and position instruments)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError, UsageError

Array = NDArray[np.float64]

# --------------------------------------------------------------------------- instruments
@dataclass
class InstrumentModel:
    """What the instrument measures, for the bounds and the noise model.

    kind
        ``pose``: each pose component is measured directly; position
        components with error ``≤ ε`` [m], rotation-vector components (base
        frame, ``R_measured = exp([η]x) R_true``) with error ``≤ κ ε`` [rad],
        ``κ = angle_per_length`` [rad/m] (default ``1 / rot_weight``, so every
        weighted row has the same bound). ``points``: the pose is the rigid
        least-squares fit to targets at ``targets_platform`` (k, 3) [m], each
        point coordinate with error ``≤ ε``; to first order the pose error is
        ``G η`` (``G = (KᵀK)⁻¹Kᵀ``, ``K`` the points' pose Jacobian), bounded
        per pose component by ``ε |G_i|₁`` -- a box around the exact zonotope,
        so sound and somewhat conservative; second-order terms of the fit,
        ``O(ε²/target radius)``, are neglected. ``position``: positions only,
        each coordinate with error ``≤ ε``.
    """

    kind: str = "pose"
    targets_platform: Array | None = None
    angle_per_length: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("pose", "points", "position"):
            raise UsageError(f"instrument {self.kind!r}: valid: pose, points, position")
        if self.kind == "points":
            if self.targets_platform is None:
                raise UsageError("a points instrument needs its targets (k, 3) on the platform")
            T = np.asarray(self.targets_platform, dtype=float)
            if T.ndim != 2 or T.shape[1] != 3 or T.shape[0] < 3:
                raise InputError(f"points instrument targets: expected (k >= 3, 3), got {T.shape}")
            self.targets_platform = T

    def pose_error_map(self, measured_poses: Array) -> Array:
        """(N, 6, q) linear map from the instrument's own errors to pose-component errors."""
        from pincal.rotations import rpy_to_matrix, skew

        n = measured_poses.shape[0]
        if self.kind in ("pose", "position"):
            return np.broadcast_to(np.eye(6), (n, 6, 6)).copy()
        R = rpy_to_matrix(measured_poses[:, 3:])
        T = self.targets_platform
        Ra = np.einsum("nij,kj->nki", R, T)  # (N, k, 3)
        k = T.shape[0]
        K = np.zeros((n, k, 3, 6))
        K[..., :3] = np.eye(3)
        K[..., 3:] = -skew(Ra)  # δp_j = δt + δω x (R a_j) = δt - [R a_j]x δω
        K = K.reshape(n, 3 * k, 6)
        KtK = np.swapaxes(K, 1, 2) @ K
        return np.linalg.solve(KtK, np.swapaxes(K, 1, 2))  # (N, 6, 3k)

    def row_bounds(self, eps: float, measured_poses: Array, components: Sequence[bool],
                   weights: Array, rot_weight: float) -> Array:
        """Bound of each weighted residual row (pose-major, measured components) [m]."""
        comp = np.nonzero(np.asarray(components, dtype=bool) & (np.asarray(weights) > 0))[0]
        n = measured_poses.shape[0]
        if self.kind == "points":
            G = self.pose_error_map(measured_poses)
            per = eps * np.abs(G).sum(axis=2)  # (N, 6)
        else:
            kappa = 1.0 / rot_weight if self.angle_per_length is None else self.angle_per_length
            per = np.tile(np.array([eps, eps, eps, kappa * eps, kappa * eps, kappa * eps]), (n, 1))
        return (per[:, comp] * np.asarray(weights)[comp]).reshape(-1)

    def row_covariance(self, sigma: float, measured_poses: Array, components: Sequence[bool],
                       weights: Array, rot_weight: float) -> Array:
        """(N, q, q) covariance of each pose's weighted measured rows for noise ``sigma``."""
        comp = np.nonzero(np.asarray(components, dtype=bool) & (np.asarray(weights) > 0))[0]
        n = measured_poses.shape[0]
        w = np.asarray(weights)[comp]
        if self.kind == "points":
            G = self.pose_error_map(measured_poses)
            cov = sigma**2 * G @ np.swapaxes(G, 1, 2)
        else:
            kappa = 1.0 / rot_weight if self.angle_per_length is None else self.angle_per_length
            d = np.array([1, 1, 1, kappa, kappa, kappa]) ** 2 * sigma**2
            cov = np.broadcast_to(np.diag(d), (n, 6, 6)).copy()
        cov = cov[:, comp][:, :, comp]
        return cov * w[None, :, None] * w[None, None, :]

    def describe(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.targets_platform is not None:
            out["targets_platform_m"] = np.asarray(self.targets_platform).tolist()
        if self.angle_per_length is not None:
            out["angle_per_length_rad_per_m"] = self.angle_per_length
        return out
