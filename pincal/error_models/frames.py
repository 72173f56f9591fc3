"""Measurement frames: an instrument that measures in its own frame a target
that is not the output frame.

An instrument (laser tracker, CMM) reports ``instrument_T_target``:

    instrument_T_target = instrument_T_base . base_T_output . output_T_target

:class:`WithMeasurementFrames` wraps any error model and adds the parameters
of the two unknown transforms (6 each, either or both): ``instrument.tx, ty,
tz`` [m] and ``instrument.rx, ry, rz`` [rad] perturb ``instrument_T_base`` on
the left (``R <- exp([r]x) R``, ``t <- t + δt`` in instrument coordinates);
``target.tx..tz`` [m] and ``target.rx..rz`` [rad] perturb ``output_T_target``
on the right (in output/target coordinates). Predicted poses and their errors
are then expressed in the instrument frame.

Frame parameters trade off with the mechanism's own (a rigid shift of all
base joints is an instrument translation); the identifiability analysis names
those combinations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal._chunks import map_rows
from pincal.error_models.base import ErrorModel, Parameter
from pincal.rotations import matrix_to_rpy, rpy_to_matrix, skew, so3_exp

__all__ = ["WithMeasurementFrames", "compose_poses", "initial_frames", "frame_parameters",
           "FRAME_COMPONENTS"]

Array = NDArray[np.float64]
FRAME_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")


def frame_parameters(instrument: bool, target: bool) -> list[Parameter]:
    """The 6 + 6 parameters of the instrument and target frame perturbations."""
    out: list[Parameter] = []
    for flag, group, what in ((instrument, "instrument", "instrument_T_base"),
                              (target, "target", "output_T_target")):
        if flag:
            out += [Parameter(f"{group}.{c}", "rad" if c[0] == "r" else "m", group,
                              f"{what} perturbation {c}") for c in FRAME_COMPONENTS]
    return out


def compose_poses(A: Array, B: Array) -> Array:
    """Pose of ``A . B`` for poses (..., 6) ``[x, y, z, roll, pitch, yaw]``."""
    Ra, Rb = rpy_to_matrix(A[..., 3:]), rpy_to_matrix(B[..., 3:])
    t = np.einsum("...ij,...j->...i", Ra, B[..., :3]) + A[..., :3]
    return np.concatenate([t, matrix_to_rpy(Ra @ Rb)], axis=-1)


def observed_poses(base_poses: Array, instrument_T_base: Array | None = None,
                   output_T_target: Array | None = None) -> Array:
    """What an instrument sees: ``instrument_T_base . base_T_output . output_T_target``
    for poses (N, 6) of the output in the base frame; a ``None`` frame is the identity."""
    P = np.asarray(base_poses, dtype=float)
    if instrument_T_base is None and output_T_target is None:
        return P

    def block(Pb: Array) -> Array:
        if instrument_T_base is not None:
            Pb = compose_poses(np.broadcast_to(instrument_T_base, Pb.shape), Pb)
        if output_T_target is not None:
            Pb = compose_poses(Pb, np.broadcast_to(output_T_target, Pb.shape))
        return Pb

    return map_rows(block, P) if P.ndim == 2 else block(P)


def _perturb_left(pose: Array, d: Array) -> Array:
    R = so3_exp(d[3:]) @ rpy_to_matrix(pose[3:])
    return np.concatenate([pose[:3] + d[:3], matrix_to_rpy(R)])


def _perturb_right(pose: Array, d: Array) -> Array:
    R = rpy_to_matrix(pose[3:]) @ so3_exp(d[3:])
    return np.concatenate([pose[:3] + d[:3], matrix_to_rpy(R)])


class WithMeasurementFrames(ErrorModel):
    """An error model plus unknown instrument and/or target frames."""

    def __init__(
        self,
        inner: ErrorModel,
        *,
        instrument: bool = True,
        target: bool = True,
        instrument_T_base: Array | None = None,
        output_T_target: Array | None = None,
    ) -> None:
        self.inner = inner
        self.name = inner.name
        self.estimate_instrument = instrument
        self.estimate_target = target
        self.instrument_T_base = np.zeros(6) if instrument_T_base is None else np.array(instrument_T_base, float)
        self.output_T_target = np.zeros(6) if output_T_target is None else np.array(output_T_target, float)
        self._params = tuple(inner.parameters) + tuple(frame_parameters(instrument, target))
        self._n_inner = inner.n_params

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    @property
    def residual_space(self) -> str:  # type: ignore[override]
        return self.inner.residual_space

    def geometry(self, delta: Array) -> Any:
        """The inner model's calibrated geometry (frames are reported separately)."""
        inner, _, _ = self.split(delta)
        return self.inner.geometry(inner)

    def split(self, delta: Array) -> tuple[Array, Array, Array]:
        delta = np.asarray(delta, dtype=float)
        inner = delta[: self._n_inner]
        k = self._n_inner
        d_inst = np.zeros(6)
        d_targ = np.zeros(6)
        if self.estimate_instrument:
            d_inst = delta[k : k + 6]
            k += 6
        if self.estimate_target:
            d_targ = delta[k : k + 6]
        return inner, d_inst, d_targ

    def frames(self, delta: Array) -> tuple[Array, Array]:
        """``(instrument_T_base, output_T_target)`` poses for ``delta`` (the given or identity
        frames, perturbed where they are parameters)."""
        _, d_inst, d_targ = self.split(delta)
        return _perturb_left(self.instrument_T_base, d_inst), _perturb_right(self.output_T_target, d_targ)

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        inner, _, _ = self.split(delta)
        I, T = self.frames(delta)
        base_poses = self.inner.predict(inner, readings)
        return observed_poses(base_poses, I, T)

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        inner, _, _ = self.split(delta)
        I, T = self.frames(delta)
        base_poses = self.inner.predict(inner, readings)
        J_in = self.inner.jacobian(inner, readings, base_poses)  # (N, 6, P) base frame
        n = base_poses.shape[0]
        R_I = rpy_to_matrix(I[3:])
        R_P = rpy_to_matrix(base_poses[:, 3:])
        R_T = rpy_to_matrix(T[3:])
        lever = np.einsum("nij,j->ni", R_P, T[:3])  # R_P t_T, base frame
        Jt, Jw = J_in[:, :3], J_in[:, 3:]
        out_t = np.einsum("ij,njp->nip", R_I, Jt - skew(lever) @ Jw)
        out_w = np.einsum("ij,njp->nip", R_I, Jw)
        blocks = [np.concatenate([out_t, out_w], axis=1)]
        pred = observed_poses(base_poses, I, T)
        if self.estimate_instrument:
            Ji = np.zeros((n, 6, 6))
            Ji[:, :3, :3] = np.eye(3)
            Ji[:, :3, 3:] = -skew(pred[:, :3] - I[:3])  # δω x (t_pred - t_I)
            Ji[:, 3:, 3:] = np.eye(3)
            blocks.append(Ji)
        if self.estimate_target:
            RIRP = np.einsum("ij,njk->nik", R_I, R_P)
            Jtg = np.zeros((n, 6, 6))
            Jtg[:, :3, :3] = RIRP
            Jtg[:, 3:, 3:] = RIRP @ R_T
            blocks.append(Jtg)
        return np.concatenate(blocks, axis=2)

    def update(self, delta: Array, step: Array) -> Array:
        inner, d_inst, d_targ = self.split(delta)
        s_inner, s_inst, s_targ = self.split(step)
        new_inner = self.inner.update(inner, s_inner)
        # Frame steps compose on the manifold; re-express as perturbations of the nominal.
        I_new = _perturb_left(_perturb_left(self.instrument_T_base, d_inst), s_inst)
        T_new = _perturb_right(_perturb_right(self.output_T_target, d_targ), s_targ)
        parts = [new_inner]
        if self.estimate_instrument:
            parts.append(_left_delta(self.instrument_T_base, I_new))
        if self.estimate_target:
            parts.append(_right_delta(self.output_T_target, T_new))
        return np.concatenate(parts)

    def describe(self, delta: Array) -> dict[str, Any]:
        inner, _, _ = self.split(delta)
        out = dict(self.inner.describe(inner))
        I, T = self.frames(delta)
        out["measurement_frames"] = {
            "instrument_T_base": I.tolist() if self.estimate_instrument else None,
            "output_T_target": T.tolist() if self.estimate_target else None,
        }
        return out


def _left_delta(nominal: Array, pose: Array) -> Array:
    from pincal.rotations import so3_log

    R = rpy_to_matrix(pose[3:]) @ rpy_to_matrix(nominal[3:]).T
    return np.concatenate([pose[:3] - nominal[:3], so3_log(R)])


def _right_delta(nominal: Array, pose: Array) -> Array:
    from pincal.rotations import so3_log

    R = rpy_to_matrix(nominal[3:]).T @ rpy_to_matrix(pose[3:])
    return np.concatenate([pose[:3] - nominal[:3], so3_log(R)])


def initial_frames(
    measured: Array,
    base_poses: Array,
    *,
    instrument: bool = True,
    target: bool = True,
    position_only: bool = False,
    instrument_T_base: Array | None = None,
    output_T_target: Array | None = None,
    iterations: int = 20,
) -> tuple[Array, Array]:
    """Closed-form first estimates of ``instrument_T_base`` and ``output_T_target``.

    ``measured`` (N, 6) are instrument readings of the target, ``base_poses``
    (N, 6) the model's output poses for the same readings. With full poses:
    the instrument rotation maps the rotation axes of pose-to-pose motions in
    the base frame onto those seen by the instrument (``R_M,k R_M,0^T =
    R_I (R_P,k R_P,0^T) R_I^T``), solved by an SVD fit of the rotation
    vectors; the target rotation is the chordal mean of ``R_P^T R_I^T R_M``;
    the translations follow by linear least squares. With positions only, a
    rigid registration of the output positions onto the measured points,
    alternated with a least-squares target offset. Frames that are known
    (``instrument`` / ``target`` False) keep the given (or identity) values.
    Needs poses that rotate about at least two different axes.
    """
    from pincal.instruments import fit_pose_to_points
    from pincal.rotations import pose_to_transform, so3_log

    I0 = np.zeros(6) if instrument_T_base is None else np.asarray(instrument_T_base, float)
    T0 = np.zeros(6) if output_T_target is None else np.asarray(output_T_target, float)
    R_I, t_I = pose_to_transform(I0)
    R_T, t_T = pose_to_transform(T0)
    Rp, tp = pose_to_transform(np.asarray(base_poses, float))
    Rm, tm = pose_to_transform(np.asarray(measured, float))
    n = len(Rp)

    def solve_translations(R_I: Array) -> tuple[Array, Array]:
        # t_M = R_I R_P t_T + R_I t_P + t_I  (linear in t_T, t_I)
        cols, rhs = [], (tm - np.einsum("ij,nj->ni", R_I, tp)).reshape(-1)
        if target:
            cols.append(np.einsum("ij,njk->nik", R_I, Rp).reshape(3 * n, 3))
        if instrument:
            cols.append(np.tile(np.eye(3), (n, 1)))
        if not cols:
            return t_T, t_I
        A = np.hstack(cols)
        x, *_ = np.linalg.lstsq(A, rhs - (0 if target else np.einsum("ij,njk,k->ni", R_I, Rp, t_T).reshape(-1))
                                - (0 if instrument else np.tile(t_I, n)), rcond=None)
        tt = x[:3] if target else t_T
        ti = x[-3:] if instrument else t_I
        return tt, ti

    if position_only:
        for _ in range(iterations):
            pts = np.einsum("nij,j->ni", Rp, t_T) + tp  # target positions, base frame
            if instrument:
                reg = fit_pose_to_points(pts, tm[None])[0]
                R_I, t_I = pose_to_transform(reg)
            t_T, t_I = solve_translations(R_I)
        return (np.concatenate([t_I, matrix_to_rpy(R_I)]), np.concatenate([t_T, matrix_to_rpy(R_T)]))

    if instrument:
        # Rotation axes of relative motions, seen in the base frame and by the instrument.
        a = so3_log(Rp @ np.swapaxes(Rp[:1], 1, 2))
        b = so3_log(Rm @ np.swapaxes(Rm[:1], 1, 2))
        keep = np.linalg.norm(a, axis=1) > 1e-6
        if np.count_nonzero(keep) >= 2:
            H = a[keep].T @ b[keep]
            U, _, Vt = np.linalg.svd(H)
            d = np.sign(np.linalg.det(Vt.T @ U.T))
            R_I = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    if target:
        S = np.einsum("nji,kj,nkl->il", Rp, R_I, Rm)  # Σ R_P^T R_I^T R_M
        U, _, Vt = np.linalg.svd(S)
        R_T = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    t_T, t_I = solve_translations(R_I)
    return (np.concatenate([t_I, matrix_to_rpy(R_I)]), np.concatenate([t_T, matrix_to_rpy(R_T)]))
