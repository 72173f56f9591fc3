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

import copy
from collections.abc import Sequence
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
    """``instrument_T_base^-1 . measured . platform_T_target^-1`` for poses (N, 6);
    ``I`` one pose (6,) or one per row (N, 6)."""
    R_I, t_I = pose_to_transform(I)
    R_T, t_T = pose_to_transform(T)
    R_M, t_M = pose_to_transform(measured)
    R_Q = R_M @ R_T.T
    t_Q = t_M - np.einsum("nij,j->ni", R_Q, t_T)
    R_It = np.swapaxes(R_I, -1, -2)
    R_P = R_It @ R_Q
    t_P = np.einsum("...ij,...j->...i", R_It, t_Q - t_I)
    return np.concatenate([t_P, matrix_to_rpy(R_P)], axis=1)


class LegSpaceModel(ErrorModel):
    """Physical parameters (+ gains, + frames) identified from leg-length residuals.

    Measurement sessions each have their own instrument frame (``session_names``, and
    each row's session in ``session_index``), as in
    :class:`~pincal.error_models.frames.WithMeasurementFrames`.
    """

    name = "physical"
    residual_space = "leg"

    def __init__(self, nominal: HexapodGeometry, *, gains: bool = False, instrument: bool = False,
                 target: bool = False, instrument_T_base: Array | None = None,
                 output_T_target: Array | None = None, session_names: Sequence[str] = ("",),
                 session_index: Array | None = None) -> None:
        self.nominal = nominal
        self.estimate_gains, self.estimate_instrument, self.estimate_target = gains, instrument, target
        self.session_names = tuple(session_names) or ("",)
        S = len(self.session_names)
        I = np.zeros(6) if instrument_T_base is None else np.asarray(instrument_T_base, float)
        self.instrument_T_base = np.broadcast_to(I, (S, 6)).copy() if I.ndim == 1 else I
        self.output_T_target = np.zeros(6) if output_T_target is None else np.asarray(output_T_target, float)
        self.session_index = None if session_index is None else np.asarray(session_index, dtype=int)
        params = list(physical_parameters())
        if gains:
            params += list(gain_parameters(nominal))
        params += frame_parameters(instrument, target, self.session_names)
        self._params = tuple(params)

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    def for_rows(self, rows: Any) -> LegSpaceModel:
        if self.session_index is None:
            return self
        out = copy.copy(self)
        out.session_index = self.session_index[np.asarray(rows)]
        return out

    # ------------------------------------------------------------------ parts
    def split(self, delta: Array) -> tuple[Array, Array, Array, Array]:
        """``(physical (42,), gains (6,), instrument (S, 6), target (6,))``."""
        d = np.asarray(delta, dtype=float)
        S = len(self.session_names)
        phys, k = d[:42], 42
        dk = d[k : k + 6] if self.estimate_gains else np.zeros(6)
        k += 6 if self.estimate_gains else 0
        di = d[k : k + 6 * S].reshape(S, 6) if self.estimate_instrument else np.zeros((S, 6))
        k += 6 * S if self.estimate_instrument else 0
        dt = d[k : k + 6] if self.estimate_target else np.zeros(6)
        return phys, dk, di, dt

    def geometry(self, delta: Array) -> HexapodGeometry:
        phys, dk, _, _ = self.split(delta)
        p = phys.reshape(N_LEGS, 7)
        g = self.nominal.perturbed(p[:, 1:4], p[:, 4:7], p[:, 0])
        if self.estimate_gains:
            g = g.replace(gains=self.nominal.gain_values + dk)
        return g

    def instrument_frames(self, delta: Array) -> Array:
        """(S, 6) ``instrument_T_base`` of every session for ``delta``."""
        _, _, di, _ = self.split(delta)
        return np.array([_perturb_left(I, d) for I, d in zip(self.instrument_T_base, di)])

    def frames(self, delta: Array) -> tuple[Array, Array]:
        _, _, _, dt = self.split(delta)
        return self.instrument_frames(delta)[0], _perturb_right(self.output_T_target, dt)

    def _rows(self, I_all: Array, n: int) -> Array:
        if self.session_index is None:
            return np.broadcast_to(I_all[0], (n, 6))
        return I_all[self.session_index]

    # ------------------------------------------------------------------ model
    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        """Instrument readings of the target predicted by forward kinematics (for reports)."""
        from pincal.error_models.frames import observed_poses

        P = forward_kinematics(self.geometry(delta), readings).poses
        _, T = self.frames(delta)
        return observed_poses(P, self._rows(self.instrument_frames(delta), len(P)), T)

    def residuals(self, delta: Array, readings: Array, measured: Array, *,
                  initial: Array | None = None) -> tuple[Array, Array]:
        g = self.geometry(delta)
        measured = np.atleast_2d(measured)
        _, T = self.frames(delta)
        base = base_poses_from_measured(measured, self._rows(self.instrument_frames(delta),
                                                             len(measured)), T)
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
            _, T = self.frames(delta)
            R_T, t_T = pose_to_transform(T)
            if self.estimate_instrument:
                # Base-pose change per instrument perturbation [δt_I, δω_I]:
                # δt_P = -R_I^T δt_I + [t_P]x R_I^T δω_I,   δω_P = -R_I^T δω_I.
                R_I, _ = pose_to_transform(self._rows(self.instrument_frames(delta), n))
                R_It = np.swapaxes(R_I, -1, -2)
                Dp = np.zeros((n, 6, 6))
                Dp[:, :3, :3] = -R_It
                Dp[:, :3, 3:] = skew(t) @ R_It
                Dp[:, 3:, 3:] = -R_It
                Ji = J_leg @ Dp
                S = len(self.session_names)
                which = np.zeros(n, dtype=int) if self.session_index is None else self.session_index
                Jall = np.zeros((n, N_LEGS, 6 * S))
                for k in range(S):
                    rows = which == k
                    Jall[rows, :, 6 * k : 6 * k + 6] = Ji[rows]
                blocks.append(Jall)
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
            for I0, d, st in zip(self.instrument_T_base, di, s_i):
                parts.append(_left_delta(I0, _perturb_left(_perturb_left(I0, d), st)))
        if self.estimate_target:
            T_new = _perturb_right(_perturb_right(self.output_T_target, dt), s_t)
            parts.append(_right_delta(self.output_T_target, T_new))
        return np.concatenate(parts)

    def describe(self, delta: Array) -> dict[str, Any]:
        if not (self.estimate_instrument or self.estimate_target):
            return {}
        I, T = self.frames(delta)
        out: dict[str, Any] = {"measurement_frames": {
            "instrument_T_base": I.tolist() if self.estimate_instrument else None,
            "output_T_target": T.tolist() if self.estimate_target else None}}
        if self.estimate_instrument and len(self.session_names) > 1:
            out["measurement_frames"]["instrument_T_base_by_session"] = {
                name: pose.tolist()
                for name, pose in zip(self.session_names, self.instrument_frames(delta))}
        return out
