"""Leg-space residuals: the classical inverse calibration of parallel robots.

Instead of comparing the measured pose with the forward kinematics of the
readings (pose space, the paper's formulation), compare each leg's length
computed from the *measured* pose with the length the *reading* implies:

    r_i = (l0_i + k_i s_i) - |R a_i + t - b_i|,    (R, t) = base pose of the platform

one equation per leg and pose, each involving only that leg's parameters
(plus the measurement frames, when they are unknown). No forward kinematics
is needed, so it is fast and cannot fail to converge, and a pose near a
singularity costs nothing. Residuals are lengths [m], so no length-per-radian
weight is needed. The measured pose must be a full pose (position and
orientation): with position-only data use the pose-space formulation.

With measurement frames, the base pose is ``instrument_T_base^-1 .
measured . output_T_target^-1``, and the frames' parameters enter every
leg's equation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.base import ErrorModel, Parameter
from pincal.error_models.frames import (
    _left_delta,
    _perturb_left,
    _perturb_right,
    _right_delta,
    frame_parameters,
)
from pincal.mechanisms.hexapod.actuators import gain_parameters
from pincal.mechanisms.hexapod.error_models import physical_parameters
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics
from pincal.rotations import matrix_to_rpy, pose_to_transform, skew

__all__ = ["LegSpaceModel", "base_poses_from_measured"]

Array = NDArray[np.float64]


def base_poses_from_measured(measured: Array, I: Array, T: Array) -> Array:
    """``instrument_T_base^-1 . measured . output_T_target^-1`` for poses (N, 6)."""
    R_I, t_I = pose_to_transform(I)
    R_T, t_T = pose_to_transform(T)
    R_M, t_M = pose_to_transform(measured)
    R_Q = R_M @ R_T.T
    t_Q = t_M - np.einsum("nij,j->ni", R_Q, t_T)
    R_P = R_I.T @ R_Q
    t_P = np.einsum("ij,nj->ni", R_I.T, t_Q - t_I)
    return np.concatenate([t_P, matrix_to_rpy(R_P)], axis=1)


class LegSpaceModel(ErrorModel):
    """Physical parameters (+ gains, + frames) identified from leg-length residuals."""

    name = "physical"
    residual_space = "leg"

    def __init__(self, nominal: HexapodGeometry, *, gains: bool = False, instrument: bool = False,
                 target: bool = False, instrument_T_base: Array | None = None,
                 output_T_target: Array | None = None) -> None:
        self.nominal = nominal
        self.estimate_gains, self.estimate_instrument, self.estimate_target = gains, instrument, target
        self.instrument_T_base = np.zeros(6) if instrument_T_base is None else np.asarray(instrument_T_base, float)
        self.output_T_target = np.zeros(6) if output_T_target is None else np.asarray(output_T_target, float)
        params = list(physical_parameters())
        if gains:
            params += list(gain_parameters(nominal))
        params += frame_parameters(instrument, target)
        self._params = tuple(params)

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    # ------------------------------------------------------------------ parts
    def split(self, delta: Array) -> tuple[Array, Array, Array, Array]:
        d = np.asarray(delta, dtype=float)
        phys, k = d[:42], 42
        dk = d[k : k + 6] if self.estimate_gains else np.zeros(6)
        k += 6 if self.estimate_gains else 0
        di = d[k : k + 6] if self.estimate_instrument else np.zeros(6)
        k += 6 if self.estimate_instrument else 0
        dt = d[k : k + 6] if self.estimate_target else np.zeros(6)
        return phys, dk, di, dt

    def geometry(self, delta: Array) -> HexapodGeometry:
        phys, dk, _, _ = self.split(delta)
        p = phys.reshape(N_LEGS, 7)
        g = self.nominal.perturbed(p[:, 1:4], p[:, 4:7], p[:, 0])
        if self.estimate_gains:
            g = g.replace(gains=self.nominal.gain_values + dk)
        return g

    def frames(self, delta: Array) -> tuple[Array, Array]:
        _, _, di, dt = self.split(delta)
        return _perturb_left(self.instrument_T_base, di), _perturb_right(self.output_T_target, dt)

    # ------------------------------------------------------------------ model
    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        """Instrument readings of the target predicted by forward kinematics (for reports)."""
        from pincal.error_models.frames import observed_poses

        P = forward_kinematics(self.geometry(delta), readings).poses
        return observed_poses(P, *self.frames(delta))

    def residuals(self, delta: Array, readings: Array, measured: Array, *,
                  initial: Array | None = None) -> tuple[Array, Array]:
        g = self.geometry(delta)
        I, T = self.frames(delta)
        base = base_poses_from_measured(np.atleast_2d(measured), I, T)
        R, t = pose_to_transform(base)
        v = np.einsum("nij,kj->nki", R, g.a_platform) + t[:, None, :] - g.b_base
        r = g.lengths_from_readings(readings) - np.linalg.norm(v, axis=-1)
        return r, base

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        """(N, 6, P): minus the derivative of the leg residuals (the loop's convention)."""
        g = self.geometry(delta)
        base = np.atleast_2d(poses)
        R, t = pose_to_transform(base)
        aR = np.einsum("nij,kj->nki", R, g.a_platform)
        v = aR + t[:, None, :] - g.b_base
        u = v / np.linalg.norm(v, axis=-1)[..., None]
        n = len(base)
        s = np.atleast_2d(readings)
        legs = np.arange(N_LEGS)
        J = np.zeros((n, N_LEGS, N_LEGS, 7))
        J[:, legs, legs, 0] = -1.0  # d(-r)/dl0 = -dL_read/dl0
        J[:, legs, legs, 1:4] = np.einsum("nki,nij->nkj", u, R)  # d|v|/da = u^T R
        J[:, legs, legs, 4:7] = -u  # d|v|/db = -u^T
        blocks = [J.reshape(n, N_LEGS, 42)]
        if self.estimate_gains:
            D = np.zeros((n, N_LEGS, N_LEGS))
            D[:, legs, legs] = -s  # -dL_read/dk
            blocks.append(D)
        if self.estimate_instrument or self.estimate_target:
            J_leg = np.concatenate([u, np.cross(aR, u)], axis=-1)  # dL_pose / d[δt, δω]_base
            I, T = self.frames(delta)
            R_I, _ = pose_to_transform(I)
            R_T, t_T = pose_to_transform(T)
            if self.estimate_instrument:
                # Base-pose change per instrument perturbation [δt_I, δω_I]:
                # δt_P = -R_I^T δt_I + [t_P]x R_I^T δω_I,   δω_P = -R_I^T δω_I.
                Dp = np.zeros((n, 6, 6))
                Dp[:, :3, :3] = -R_I.T
                Dp[:, :3, 3:] = skew(t) @ R_I.T
                Dp[:, 3:, 3:] = -R_I.T
                blocks.append(J_leg @ Dp)
            if self.estimate_target:
                # δt_P = -R_P δt_T - [R_P t_T]x R_P R_T δω_T,   δω_P = -R_P R_T δω_T.
                RPRT = R @ R_T
                Dp = np.zeros((n, 6, 6))
                Dp[:, :3, :3] = -R
                Dp[:, :3, 3:] = -skew(np.einsum("nij,j->ni", R, t_T)) @ RPRT
                Dp[:, 3:, 3:] = -RPRT
                blocks.append(J_leg @ Dp)
        return np.concatenate(blocks, axis=2)

    def update(self, delta: Array, step: Array) -> Array:
        phys, dk, di, dt = self.split(delta)
        s_phys, s_k, s_i, s_t = self.split(step)
        parts = [phys + s_phys]
        if self.estimate_gains:
            parts.append(dk + s_k)
        if self.estimate_instrument:
            I_new = _perturb_left(_perturb_left(self.instrument_T_base, di), s_i)
            parts.append(_left_delta(self.instrument_T_base, I_new))
        if self.estimate_target:
            T_new = _perturb_right(_perturb_right(self.output_T_target, dt), s_t)
            parts.append(_right_delta(self.output_T_target, T_new))
        return np.concatenate(parts)

    def describe(self, delta: Array) -> dict[str, Any]:
        if not (self.estimate_instrument or self.estimate_target):
            return {}
        I, T = self.frames(delta)
        return {"measurement_frames": {
            "instrument_T_base": I.tolist() if self.estimate_instrument else None,
            "output_T_target": T.tolist() if self.estimate_target else None}}
