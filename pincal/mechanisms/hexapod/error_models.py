"""Hexapod error models: ``physical`` (42 parameters) and ``seed60`` (paper eqs. 14-23).

Both predict poses by the forward kinematics of the corrected geometry and
differ in their Jacobian and in what their parameters mean.

``physical``
    Per leg ``δl0_i`` (1), ``δa_i`` (3, platform frame), ``δb_i`` (3, base
    frame): 42 parameters, the minimal physical set for full-pose data.
    Linearising the exact leg equation ``|R a_i + t - b_i| = l0_i + s_i`` at a
    fixed reading gives ``u_i . (δt + δω x R a_i) = δl0_i - u_i . R δa_i +
    u_i . δb_i``, i.e. ``J_leg δΩ = M δp`` with the leg Jacobian ``J_leg`` of
    :func:`~pincal.mechanisms.hexapod.kinematics.leg_jacobian`; so
    ``δΩ = J_leg^-1 M δp`` is the exact first-order pose change.

``seed60``
    The paper's model exactly as published: per leg ``δl_i`` (1), ``δu_i`` (3),
    ``δa_i`` (3), ``δb_i`` (3) = 60 parameters (eq. 19), the 18 vector-chain
    equations ``J_Ω δΩ = J_p δp`` (eqs. 14-21) solved in the least-squares
    sense ``δΩ = (J_Ω^T J_Ω)^-1 J_Ω^T J_p δp`` (eq. 23). It is a *linear*
    model, as the paper uses it: the pose at readings ``s`` is the nominal
    robot's pose ``q0(s)`` plus ``J(q0) δp``, with ``J`` evaluated with the
    nominal parameters (Section 5.1), so it predicts without any forward
    kinematics of a perturbed robot and never fails to evaluate. It treats the
    leg direction deviation ``δu_i`` as a free parameter, although the passive
    joints make it a function of the pose; see docs/seed60.md for what this
    costs. ``δu_i`` has no geometric counterpart: the geometry of a seed60
    estimate (:meth:`Seed60Model.geometry`) keeps ``δl_i``, ``δa_i``, ``δb_i``
    only, and a calibration writes it only where it assembles and improves the
    robot (:mod:`pincal.mechanisms.hexapod.calibration`).
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.base import ErrorModel, Parameter
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics
from pincal.rotations import matrix_to_rpy, pose_error, rpy_to_matrix, skew, so3_exp

__all__ = ["HexapodErrorModel", "PhysicalModel", "Seed60Model", "physical_parameters",
           "base_alignment"]

Array = NDArray[np.float64]
_AXES = ("x", "y", "z")
_JAC_CHUNK = 4096


def base_alignment_pose(geometry: HexapodGeometry, nominal: HexapodGeometry) -> Array:
    """Pose (6,) of the rigid motion that best maps ``geometry``'s base joints onto
    ``nominal``'s (least squares): the canonical base frame of a calibration whose
    instrument frame is unknown (:func:`pincal.mechanisms.hexapod.calibration.fix_gauge`
    moves the calibrated geometry into it)."""
    from pincal.instruments import fit_pose_to_points

    return fit_pose_to_points(geometry.b_base, nominal.b_base[None])[0]


def base_alignment(geometry: HexapodGeometry, nominal: HexapodGeometry) -> Array:
    """Rotation (3, 3) of :func:`base_alignment_pose`."""
    return rpy_to_matrix(base_alignment_pose(geometry, nominal)[3:])


def physical_parameters() -> tuple[Parameter, ...]:
    out: list[Parameter] = []
    for i in range(1, N_LEGS + 1):
        out.append(Parameter(f"l0_{i}", "m", "l0", f"leg {i} length offset l0 (reading zero)"))
        out += [Parameter(f"a{i}_{c}", "m", "a", f"platform joint a_{i}, {c}, platform frame")
                for c in _AXES]
        out += [Parameter(f"b{i}_{c}", "m", "b", f"base joint b_{i}, {c}, base frame")
                for c in _AXES]
    return tuple(out)


class HexapodErrorModel(ErrorModel):
    """Common part: prediction by forward kinematics of the corrected geometry."""

    def __init__(self, nominal: HexapodGeometry) -> None:
        self.nominal = nominal

    @abstractmethod
    def geometry(self, delta: Array) -> HexapodGeometry:
        """The geometry for correction ``delta`` (what a calibration writes out)."""

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        return forward_kinematics(self.geometry(delta), readings, initial_poses=initial).poses

    def base_alignment(self, delta: Array) -> Array:
        """The canonical base frame: the one in which the base joints best match the
        nominal ones (as the gauge is fixed after a calibration with unknown frames)."""
        return base_alignment(self.geometry(delta), self.nominal)

    @staticmethod
    def _legs(geometry: HexapodGeometry, poses: Array) -> tuple[Array, Array, Array, Array]:
        """R (N,3,3), R a_i (N,6,3), u_i (N,6,3), l_i (N,6) at ``poses``."""
        R = rpy_to_matrix(poses[:, 3:])
        aR = np.einsum("nij,kj->nki", R, geometry.a_platform)
        v = aR + poses[:, None, :3] - geometry.b_base
        lengths = np.linalg.norm(v, axis=-1)
        return R, aR, v / lengths[..., None], lengths


class PhysicalModel(HexapodErrorModel):
    """42 physical parameters: per leg ``l0_i``, ``a_i`` (3), ``b_i`` (3)."""

    name = "physical"
    _PARAMS = physical_parameters()

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._PARAMS

    def split(self, delta: Array) -> tuple[Array, Array, Array]:
        d = np.asarray(delta, dtype=float).reshape(N_LEGS, 7)
        return d[:, 1:4], d[:, 4:7], d[:, 0]

    def geometry(self, delta: Array) -> HexapodGeometry:
        da, db, dl0 = self.split(delta)
        return self.nominal.perturbed(da, db, dl0)

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        # dOmega = J_leg^-1 M dp, and M is block diagonal: leg i's row of M is
        # m_i = [1, -u_i^T R, u_i^T] on its own 7 parameters. So leg i's block of the
        # result is the outer product of column i of J_leg^-1 with m_i: one batched 6x6
        # inverse and a broadcast product, instead of a solve with 42 right-hand sides.
        g = self.geometry(delta)
        q = np.atleast_2d(np.asarray(poses, dtype=float))
        n = q.shape[0]
        out = np.empty((n, 6, N_LEGS, 7))
        for lo in range(0, n, _JAC_CHUNK):  # bounded temporaries for large batches
            hi = min(n, lo + _JAC_CHUNK)
            R, aR, u, _ = self._legs(g, q[lo:hi])
            J_leg = np.empty((hi - lo, N_LEGS, 6))
            J_leg[..., :3] = u
            J_leg[..., 3:] = np.cross(aR, u)
            Jinv = np.linalg.inv(J_leg)  # (n, 6 pose, 6 legs)
            m = np.empty((hi - lo, N_LEGS, 7))
            m[..., 0] = 1.0
            m[..., 1:4] = -np.matmul(u, R)  # -u_i^T R
            m[..., 4:7] = u
            np.multiply(Jinv[..., None], m[:, None], out=out[lo:hi])
        return out.reshape(n, 6, N_LEGS * 7)


class Seed60Model(HexapodErrorModel):
    """The paper's 60-parameter model (eqs. 14-23), as published: linear in ``δp``.

    ``predict`` is ``q0(s) (+) J(q0) δp`` (position added, rotation ``exp(δω) R0``);
    ``residuals`` are exactly the paper's ``δΩ_m - J δp`` with ``δΩ_m`` the measured
    pose error of the nominal robot; ``jacobian`` is ``J`` at the nominal poses,
    whatever ``delta``. Nothing here runs forward kinematics of a perturbed robot.
    """

    name = "seed60"

    def __init__(self, nominal: HexapodGeometry) -> None:
        super().__init__(nominal)
        params: list[Parameter] = []
        for i in range(1, N_LEGS + 1):
            params.append(Parameter(f"dl_{i}", "m", "l0", f"leg {i} length error δl_{i}"))
            params += [
                Parameter(f"du{i}_{c}", "rad", "u", f"leg {i} direction deviation δu_{i}, {c} "
                          "(eq. 8; no geometric counterpart)", geometric=False)
                for c in _AXES
            ]
            params += [Parameter(f"a{i}_{c}", "m", "a", f"platform joint a_{i}, {c}") for c in _AXES]
            params += [Parameter(f"b{i}_{c}", "m", "b", f"base joint b_{i}, {c}") for c in _AXES]
        self._params = tuple(params)
        self._q0_cache: tuple[bytes, Array] | None = None

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    def split(self, delta: Array) -> tuple[Array, Array, Array, Array]:
        d = np.asarray(delta, dtype=float).reshape(N_LEGS, 10)
        return d[:, 0], d[:, 1:4], d[:, 4:7], d[:, 7:10]

    def geometry(self, delta: Array) -> HexapodGeometry:
        """The geometric part of an estimate: ``δl_i`` into the leg offsets, ``δa_i``,
        ``δb_i`` (``δu_i`` has no counterpart). Whether it assembles, or describes the
        robot at all, is for the caller to check: the linear model never needs it."""
        dl, _du, da, db = self.split(delta)
        return self.nominal.perturbed(da, db, dl)

    # ------------------------------------------------------------------ the linear model
    def nominal_poses(self, readings: Array, *, initial: Array | None = None) -> Array:
        """``q0(s)``: the nominal robot's poses at ``readings`` (N, 6) [m, rad] (cached)."""
        s = np.ascontiguousarray(np.atleast_2d(np.asarray(readings, dtype=float)))
        key = s.tobytes() + str(s.shape).encode()
        if self._q0_cache is not None and self._q0_cache[0] == key:
            return self._q0_cache[1]
        q0 = forward_kinematics(self.nominal, s, initial_poses=initial).poses
        self._q0_cache = (key, q0)
        return q0

    def chain_matrices(self, delta: Array, poses: Array) -> tuple[Array, Array]:
        """``J_Ω`` (N, 18, 6) and ``J_p`` (N, 18, 60) of eqs. 17-18, 20, with the nominal
        parameters at ``poses`` (``delta`` is not used: the model is linear)."""
        R, aR, u, lengths = self._legs(self.nominal, np.atleast_2d(poses))
        n = R.shape[0]
        J_omega = np.zeros((n, N_LEGS, 3, 6))
        J_omega[..., :3] = np.eye(3)
        J_omega[..., 3:] = np.swapaxes(skew(aR), -1, -2)  # Δa'_i^T (eq. 17)
        J_p = np.zeros((n, N_LEGS, 3, N_LEGS, 10))
        legs = np.arange(N_LEGS)
        J_p[:, legs, :, legs, 0] = np.swapaxes(u, 0, 1)  # u_i
        J_p[:, legs, :, legs, 1:4] = np.swapaxes(
            lengths[..., None, None] * np.swapaxes(skew(u), -1, -2), 0, 1)  # l_i Δu'_i^T
        J_p[:, legs, :, legs, 4:7] = np.swapaxes(-np.broadcast_to(R[:, None], (n, N_LEGS, 3, 3)), 0, 1)
        J_p[:, legs, :, legs, 7:10] = np.eye(3)
        return J_omega.reshape(n, 18, 6), J_p.reshape(n, 18, 60)

    def error_jacobian(self, poses: Array) -> Array:
        """The error Jacobian ``J`` (N, 6, 60) of eq. 23 at nominal ``poses``."""
        J_omega, J_p = self.chain_matrices(self.zero(), poses)
        JtJ = np.swapaxes(J_omega, 1, 2) @ J_omega
        return np.linalg.solve(JtJ, np.swapaxes(J_omega, 1, 2) @ J_p)  # eq. 23

    def pose_errors(self, delta: Array, poses: Array) -> Array:
        """Eq. 22: the pose errors ``δΩ = J δp`` (N, 6) [m, rad] the model predicts at
        nominal ``poses`` (the poses the nominal controller commands) for ``delta``."""
        return np.einsum("nkp,p->nk", self.error_jacobian(poses), np.asarray(delta, dtype=float))

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        # Linear model: J at the nominal poses q0(s). ``poses`` are those when delta is
        # zero (the first linearisation, pose design); otherwise recompute q0.
        q = poses if not np.any(delta) else self.nominal_poses(readings, initial=poses)
        return self.error_jacobian(q)

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        q0 = self.nominal_poses(readings, initial=initial)
        if not np.any(delta):
            return q0
        return self._corrected(q0, self.pose_errors(delta, q0))

    @staticmethod
    def _corrected(q0: Array, d: Array) -> Array:
        R = so3_exp(d[:, 3:]) @ rpy_to_matrix(q0[:, 3:])
        return np.concatenate([q0[:, :3] + d[:, :3], matrix_to_rpy(R)], axis=1)

    def residuals(self, delta: Array, readings: Array, measured: Array, *,
                  initial: Array | None = None) -> tuple[Array, Array]:
        """The paper's residuals exactly: ``δΩ_m - J δp`` (eqs. 25-26), with ``δΩ_m`` the
        measured pose's error against the nominal robot's pose at the same readings."""
        q0 = self.nominal_poses(readings, initial=initial)
        r = pose_error(measured, q0)
        if not np.any(delta):
            return r, q0
        d = self.pose_errors(delta, q0)
        return r - d, self._corrected(q0, d)

    def describe(self, delta: Array) -> dict[str, Any]:
        _, du, _, _ = self.split(delta)
        return {
            "left_out": {
                f"du{i + 1}_{c}": float(du[i, k]) for i in range(N_LEGS) for k, c in enumerate(_AXES)
            },
            "left_out_reason": (
                "δu_i (leg direction deviations, eq. 8) have no geometric counterpart: the "
                "passive U and S joints set each leg's direction from the pose. A geometry of "
                "this estimate keeps δl_i (into leg_offsets), δa_i and δb_i only."
            ),
            "linear_model": (
                "seed60 is linear, as published: pose = nominal pose + J δp (eq. 22), J with the "
                "nominal parameters (eq. 23); residuals after are δΩ_m - J δp"
            ),
        }
