"""A vectorised evaluator of a mechanism's kinematic tree: thousands of poses at once.

Pinocchio defines the model; :class:`BatchedChain` reads its tree (parents, joint
types and axes, joint placements, the closures' anchors and the measured frame) and
evaluates the same kinematics with numpy over a batch of configurations: the
placements of every joint, the closure residuals and their Jacobian, Newton's method
on the closures (forward kinematics), and the implicit-function-theorem sensitivities
of the measured pose to the placement parameters. Results agree with Pinocchio's
per-pose path to rounding (tests check 1e-12).

Configurations are kept per joint: a 1-dof joint's value (N,), a free flyer's
rotation and translation (N, 3, 3), (N, 3), a spherical joint's rotation; tangent
steps follow Pinocchio's conventions (a free flyer's velocity is its body twist).
Covered joints: revolute (about x, y, z, or any axis; bounded or continuous),
prismatic (about x, y, z or any axis), free flyer, spherical. Closures: points (any
of their equations) and full welds (all six); anything else raises
:class:`UnsupportedJoint`, and the caller uses Pinocchio's per-pose path.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from pincal.exceptions import ConvergenceError
from pincal.model.closed_chain import ClosedChainModel

__all__ = ["BatchedChain", "BatchedConfigurations", "UnsupportedJoint"]

Array = NDArray[np.float64]
_AXES = {"X": 0, "Y": 1, "Z": 2}


class UnsupportedJoint(Exception):
    """The model has a joint (or closure) the evaluator does not cover."""


def _rotation_about(axis: Array, theta: Array) -> Array:
    """(N, 3, 3) rotations by ``theta`` about a unit ``axis`` (Rodrigues)."""
    c, s = np.cos(theta)[:, None, None], np.sin(theta)[:, None, None]
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _exp3(w: Array) -> Array:
    th = np.linalg.norm(w, axis=1)
    safe = np.maximum(th, 1e-300)
    k = w / safe[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _log3(R: Array) -> Array:
    c = np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    th = np.arccos(c)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
    f = np.where(th < 1e-8, 0.5 + th**2 / 12, th / (2 * np.sin(np.maximum(th, 1e-300))))
    return v * f[:, None]


def _matrix_to_rpy(R: Array) -> Array:
    """RPY (R = Rz Ry Rx) as Pinocchio's ``matrixToRpy``."""
    from pincal.rotations import matrix_to_rpy

    return matrix_to_rpy(R)


def _cross(a: Array, b: Array) -> Array:
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@dataclass
class _Joint:
    kind: str  # "R", "P", "FF", "S"
    axis: Array  # unit axis in the joint frame (1-dof joints)
    aligned: int  # 0/1/2 for an axis along x/y/z, -1 otherwise
    nq: int
    idx_q: int
    idx_v: int
    nv: int


@dataclass
class BatchedConfigurations:
    """Configurations of a batch (per joint: values or rotations/translations) and where
    each joint is: ``R`` (N, J, 3, 3), ``t`` (N, J, 3) -- the world placement of every joint."""

    values: dict[int, Any]
    R: Array
    t: Array
    converged: NDArray[np.bool_]
    residual: Array

    def __len__(self) -> int:
        return self.R.shape[0]


class BatchedChain:
    """The vectorised evaluator of a :class:`ClosedChainModel` (module docstring)."""

    def __init__(self, chain: ClosedChainModel) -> None:
        model = chain.model
        self.chain = chain
        self.model = model
        self.njoints = model.njoints
        self.parents = np.array(model.parents, dtype=np.int64)
        self.joints: list[_Joint | None] = [None]
        for j in range(1, model.njoints):
            jm = model.joints[j]
            name = jm.shortname()
            if name == "JointModelFreeFlyer":
                kind, axis, aligned = "FF", np.zeros(3), -1
            elif name == "JointModelSpherical":
                kind, axis, aligned = "S", np.zeros(3), -1
            elif name in ("JointModelRevoluteUnaligned", "JointModelRevoluteUnboundedUnaligned"):
                kind, axis, aligned = "R", np.asarray(jm.extract().axis, float), -1
            elif name == "JointModelPrismaticUnaligned":
                kind, axis, aligned = "P", np.asarray(jm.extract().axis, float), -1
            elif name[-1] in _AXES and (name.startswith("JointModelR") or
                                        name.startswith("JointModelP")):
                if name[:-1] not in ("JointModelR", "JointModelRUB", "JointModelP"):
                    raise UnsupportedJoint(name)
                kind = "P" if name.startswith("JointModelP") else "R"
                aligned = _AXES[name[-1]]
                axis = np.eye(3)[aligned]
            else:
                raise UnsupportedJoint(name)
            self.joints.append(_Joint(kind, axis / max(np.linalg.norm(axis), 1e-300) if
                                      kind in "RP" else axis, aligned, jm.nq, jm.idx_q,
                                      jm.idx_v, jm.nv))
        self.place_R = np.array([np.asarray(M.rotation) for M in model.jointPlacements])
        self.place_t = np.array([np.asarray(M.translation) for M in model.jointPlacements])
        # Closures: joints, anchors, kept rows, weld flags.
        self.c_j1, self.c_j2, self.c_p1R, self.c_p1t, self.c_p2R, self.c_p2t = [], [], [], [], [], []
        self.c_weld, self.c_rows = [], []
        for cm, rows in zip(chain.constraint_models, chain.closure_rows):
            weld = isinstance(cm, pin.FrameAnchorConstraintModel)
            if weld and len(rows) != 6:
                raise UnsupportedJoint("a weld that keeps only some of its equations")
            self.c_j1.append(cm.joint1_id)
            self.c_j2.append(cm.joint2_id)
            for side, M in ((1, cm.joint1_placement), (2, cm.joint2_placement)):
                getattr(self, f"c_p{side}R").append(np.asarray(M.rotation))
                getattr(self, f"c_p{side}t").append(np.asarray(M.translation))
            self.c_weld.append(weld)
            self.c_rows.append(np.asarray(rows))
        supports = [set(model.supports[j]) for j in range(model.njoints)]
        self.supports = supports
        f = model.frames[chain.measured_frame_id]
        self.f_joint = f.parentJoint
        self.f_R, self.f_t = np.asarray(f.placement.rotation), np.asarray(f.placement.translation)
        # Tangent directions (dofs): (joint, component).
        self.dofs = [(j, k) for j in range(1, model.njoints) for k in range(self.joints[j].nv)]
        self.dof_of_v = {self.joints[j].idx_v + k: i for i, (j, k) in enumerate(self.dofs)}
        self.nv = model.nv
        self.act_v = np.asarray(chain.idx_v_actuated, dtype=np.int64)
        self.pas_v = np.asarray(chain.passive_v_forward, dtype=np.int64)
        self.act_joints = list(chain.actuated_joint_ids)
        self._home = self.from_q(chain.home_configuration()[None])

    # ------------------------------------------------------------ configurations
    def from_q(self, qs: Array) -> dict[int, Any]:
        """Per-joint values of Pinocchio configurations (N, nq)."""
        qs = np.atleast_2d(qs)
        out: dict[int, Any] = {}
        for j in range(1, self.njoints):
            J = self.joints[j]
            assert J is not None
            q = qs[:, J.idx_q:J.idx_q + J.nq]
            if J.kind in "RP":
                out[j] = q[:, 0].copy() if J.nq == 1 else np.arctan2(q[:, 1], q[:, 0])
            elif J.kind == "FF":
                out[j] = (np.array([pin.Quaternion(*x[[6, 3, 4, 5]]).toRotationMatrix()
                                    for x in q]), q[:, :3].copy())
            else:
                out[j] = np.array([pin.Quaternion(*x[[3, 0, 1, 2]]).toRotationMatrix()
                                   for x in q])
        return out

    def to_q(self, values: dict[int, Any]) -> Array:
        """Pinocchio configurations (N, nq) of per-joint values."""
        n = len(next(iter(values.values()))[0] if isinstance(next(iter(values.values())),
                                                               tuple) else
                next(iter(values.values())))
        q = np.zeros((n, self.model.nq))
        for j in range(1, self.njoints):
            J = self.joints[j]
            assert J is not None
            v = values[j]
            if J.kind in "RP":
                if J.nq == 1:
                    q[:, J.idx_q] = v
                else:
                    q[:, J.idx_q], q[:, J.idx_q + 1] = np.cos(v), np.sin(v)
            elif J.kind == "FF":
                R, t = v
                q[:, J.idx_q:J.idx_q + 3] = t
                q[:, J.idx_q + 3:J.idx_q + 7] = [pin.Quaternion(Rk).coeffs() for Rk in R]
            else:
                q[:, J.idx_q:J.idx_q + 4] = [pin.Quaternion(Rk).coeffs() for Rk in v]
        return q

    def _start(self, n: int) -> dict[int, Any]:
        out: dict[int, Any] = {}
        for j, v in self._home.items():
            if isinstance(v, tuple):
                out[j] = (np.repeat(v[0], n, axis=0), np.repeat(v[1], n, axis=0))
            elif v.ndim == 3:
                out[j] = np.repeat(v, n, axis=0)
            else:
                out[j] = np.repeat(v, n)
        return out

    # ------------------------------------------------------------ kinematics
    def placements(self, values: dict[int, Any]) -> tuple[Array, Array]:
        """World placements of every joint: ``R`` (N, J, 3, 3), ``t`` (N, J, 3)."""
        first = values[1]
        n = len(first[0]) if isinstance(first, tuple) else len(first)
        R = np.empty((n, self.njoints, 3, 3))
        t = np.empty((n, self.njoints, 3))
        R[:, 0] = np.eye(3)
        t[:, 0] = 0.0
        for j in range(1, self.njoints):
            J = self.joints[j]
            assert J is not None
            p = self.parents[j]
            A = R[:, p] @ self.place_R[j]  # the joint frame at zero motion
            o = np.einsum("nij,j->ni", R[:, p], self.place_t[j]) + t[:, p]
            v = values[j]
            if J.kind == "R":
                c, s = np.cos(v), np.sin(v)
                if J.aligned >= 0:
                    a = J.aligned
                    b, d = (a + 1) % 3, (a + 2) % 3
                    Rj = np.empty_like(A)
                    Rj[:, :, a] = A[:, :, a]
                    Rj[:, :, b] = c[:, None] * A[:, :, b] + s[:, None] * A[:, :, d]
                    Rj[:, :, d] = -s[:, None] * A[:, :, b] + c[:, None] * A[:, :, d]
                    R[:, j] = Rj
                else:
                    R[:, j] = A @ _rotation_about(J.axis, v)
                t[:, j] = o
            elif J.kind == "P":
                R[:, j] = A
                t[:, j] = o + v[:, None] * (A @ J.axis)
            elif J.kind == "FF":
                Rf, tf = v
                R[:, j] = A @ Rf
                t[:, j] = o + np.einsum("nij,nj->ni", A, tf)
            else:
                R[:, j] = A @ v
                t[:, j] = o
        return R, t

    def _anchors(self, R: Array, t: Array) -> tuple[Array, Array, Array, Array]:
        """World rotations and origins of every closure's two frames (N, C, 3, 3), (N, C, 3)."""
        j1, j2 = np.array(self.c_j1), np.array(self.c_j2)
        R1 = R[:, j1] @ np.array(self.c_p1R)
        x1 = np.einsum("ncij,cj->nci", R[:, j1], np.array(self.c_p1t)) + t[:, j1]
        R2 = R[:, j2] @ np.array(self.c_p2R)
        x2 = np.einsum("ncij,cj->nci", R[:, j2], np.array(self.c_p2t)) + t[:, j2]
        return R1, x1, R2, x2

    def _dof_twists(self, R: Array, t: Array) -> tuple[Array, Array, Array]:
        """Per dof: world angular axis ``w``, translation ``u`` and point ``o`` (N, D, 3):
        a point x of the dof's subtree moves by ``u + w x (x - o)``."""
        n, D = R.shape[0], len(self.dofs)
        w = np.zeros((n, D, 3))
        u = np.zeros((n, D, 3))
        o = np.zeros((n, D, 3))
        for i, (j, k) in enumerate(self.dofs):
            J = self.joints[j]
            assert J is not None
            if J.kind == "R":
                w[:, i] = R[:, j] @ J.axis
                o[:, i] = t[:, j]
            elif J.kind == "P":
                u[:, i] = R[:, j] @ J.axis
            elif J.kind == "FF":
                if k < 3:
                    u[:, i] = R[:, j, :, k]
                else:
                    w[:, i] = R[:, j, :, k - 3]
                    o[:, i] = t[:, j]
            else:
                w[:, i] = R[:, j, :, k]
                o[:, i] = t[:, j]
        return w, u, o

    def closure_equations(self, R: Array, t: Array, *, jacobian: bool = True
                          ) -> tuple[Array, Array | None]:
        """Residuals (N, m) -- kept rows of ``R1^T (x2 - x1)`` (and ``log3(R1^T R2)`` for a
        weld) -- and their Jacobian in the tangent directions (N, m, nv)."""
        if not self.c_j1:
            n = R.shape[0]
            return np.zeros((n, 0)), (np.zeros((n, 0, self.nv)) if jacobian else None)
        R1, x1, R2, x2 = self._anchors(R, t)
        R1t = np.swapaxes(R1, 2, 3)
        dx = x2 - x1
        res_parts = []
        for c in range(len(self.c_j1)):
            r = np.einsum("nij,nj->ni", R1t[:, c], dx[:, c])
            if self.c_weld[c]:
                r = np.concatenate([r, _log3(R1t[:, c] @ R2[:, c])], axis=1)
            res_parts.append(r[:, self.c_rows[c]])
        res = np.concatenate(res_parts, axis=1) if res_parts else np.zeros((R.shape[0], 0))
        if not jacobian:
            return res, None
        w, u, o = self._dof_twists(R, t)
        n = R.shape[0]
        J = np.zeros((n, res.shape[1], self.nv))
        row = 0
        for c in range(len(self.c_j1)):
            s1, s2 = self.supports[self.c_j1[c]], self.supports[self.c_j2[c]]
            block = np.zeros((n, 6, self.nv))
            for i, (j, k) in enumerate(self.dofs):
                in1, in2 = j in s1, j in s2
                if in1 == in2:
                    continue
                v = self.joints[j].idx_v + k  # type: ignore[union-attr]
                if in2:
                    d = u[:, i] + _cross(w[:, i], x2[:, c] - o[:, i])
                    block[:, :3, v] = np.einsum("nij,nj->ni", R1t[:, c], d)
                    block[:, 3:, v] = np.einsum("nij,nj->ni", R1t[:, c], w[:, i])
                else:
                    d = -(u[:, i] + _cross(w[:, i], x1[:, c] - o[:, i])) + _cross(dx[:, c],
                                                                                  w[:, i])
                    block[:, :3, v] = np.einsum("nij,nj->ni", R1t[:, c], d)
                    block[:, 3:, v] = -np.einsum("nij,nj->ni", R1t[:, c], w[:, i])
            rows = self.c_rows[c]
            J[:, row:row + len(rows)] = block[:, rows]
            row += len(rows)
        return res, J

    def _integrate(self, values: dict[int, Any], dv: Array) -> dict[int, Any]:
        out = dict(values)
        for j in range(1, self.njoints):
            J = self.joints[j]
            assert J is not None
            step = dv[:, J.idx_v:J.idx_v + J.nv]
            if not np.any(step):
                continue
            if J.kind in "RP":
                out[j] = values[j] + step[:, 0]
            elif J.kind == "FF":
                Rf, tf = values[j]
                out[j] = (Rf @ _exp3(step[:, 3:]), tf + np.einsum("nij,nj->ni", Rf, step[:, :3]))
            else:
                out[j] = values[j] @ _exp3(step)
        return out

    def set_actuated(self, values: dict[int, Any], joint_values: Array) -> dict[int, Any]:
        out = dict(values)
        for k, j in enumerate(self.act_joints):
            out[j] = np.asarray(joint_values[:, k], dtype=float).copy()
        return out

    def forward(self, joint_values: Array, *, tol: float = 1e-12, max_iter: int = 30,
                raise_on_failure: bool = True) -> BatchedConfigurations:
        """Assemble the mechanism for actuated joint values (N, k), all rows at once (Newton
        from home); rows Newton does not converge are solved by Pinocchio's per-pose path."""
        joint_values = np.atleast_2d(np.asarray(joint_values, dtype=float))
        n = len(joint_values)
        values = self.set_actuated(self._start(n), joint_values)
        pas = self.pas_v
        done = np.zeros(n, dtype=bool)
        err = np.full(n, np.inf)
        if len(self.c_j1) == 0 or pas.size == 0 or n == 0:
            R, t = self.placements(values) if n else (np.zeros((0, self.njoints, 3, 3)),
                                                      np.zeros((0, self.njoints, 3)))
            res, _ = self.closure_equations(R, t, jacobian=False) if n else (np.zeros((0, 0)),
                                                                              None)
            e = np.abs(res).max(axis=1) if res.size else np.zeros(n)
            return BatchedConfigurations(values, R, t, e <= tol, e)
        for _ in range(max_iter):
            R, t = self.placements(values)
            res, J = self.closure_equations(R, t)
            err = np.abs(res).max(axis=1)
            done = err <= tol
            if done.all():
                break
            A = J[:, :, pas]  # type: ignore[index]
            if A.shape[1] == A.shape[2]:
                try:
                    step = -np.linalg.solve(A, res[..., None])[..., 0]
                except np.linalg.LinAlgError:
                    step = -np.einsum("nij,nj->ni", np.linalg.pinv(A, rcond=1e-10), res)
            else:
                step = -np.einsum("nij,nj->ni", np.linalg.pinv(A, rcond=1e-10), res)
            size = np.linalg.norm(step, axis=1)
            step *= np.where(size > 0.5, 0.5 / np.maximum(size, 1e-300), 1.0)[:, None]
            step[done] = 0.0
            dv = np.zeros((n, self.nv))
            dv[:, pas] = step
            values = self._integrate(values, dv)
        R, t = self.placements(values)
        res, _ = self.closure_equations(R, t, jacobian=False)
        err = np.abs(res).max(axis=1)
        done = err <= tol
        if not done.all():
            # Pinocchio's per-pose solver (with its damped fallback) for the rows left.
            bad = np.nonzero(~done)[0]
            qs = []
            for k in bad:
                sol = self.chain.forward(joint_values[k], tol=tol)
                qs.append(sol.q)
                err[k] = sol.residual
                done[k] = sol.converged
            fixed = self.from_q(np.array(qs))
            for j in range(1, self.njoints):
                v = values[j]
                if isinstance(v, tuple):
                    v[0][bad], v[1][bad] = fixed[j][0], fixed[j][1]
                else:
                    v[bad] = fixed[j]
            R, t = self.placements(values)
        if raise_on_failure and not done.all():
            rows = [int(k) + 1 for k in np.nonzero(~done)[0]]
            raise ConvergenceError(f"forward kinematics did not converge for rows {rows[:10]} "
                                   f"(closure residuals {[f'{err[k - 1]:.3g}' for k in rows[:10]]})",
                                   rows=rows)
        return BatchedConfigurations(values, R, t, done, err)

    def frame_placement(self, q: BatchedConfigurations) -> tuple[Array, Array]:
        """World rotation (N, 3, 3) and position (N, 3) of the measured frame."""
        Rj, tj = q.R[:, self.f_joint], q.t[:, self.f_joint]
        return Rj @ self.f_R, np.einsum("nij,j->ni", Rj, self.f_t) + tj

    def poses(self, q: BatchedConfigurations) -> Array:
        """Poses (N, 6) ``[x, y, z, roll, pitch, yaw]`` of the measured frame."""
        R, x = self.frame_placement(q)
        return np.concatenate([x, _matrix_to_rpy(R)], axis=1)

    def closure_rank(self) -> int:
        """The passive closure Jacobian's rank at home (structure: a planar loop written
        with 3-D points has redundant equations)."""
        if getattr(self, "_rank", None) is None:
            q = self.forward(self.chain.actuated(self.chain.home_configuration())[None])
            _, J = self.closure_equations(q.R, q.t)
            A = J[0][:, self.pas_v]  # type: ignore[index]
            self._rank = int(np.linalg.matrix_rank(A, tol=1e-9 * max(np.abs(A).max(), 1e-300)))
        return self._rank

    def assembles(self, joint_values: Array, *, max_condition: float = 100.0
                  ) -> NDArray[np.bool_]:
        """Whether each row assembles, with a passive closure Jacobian of condition at most
        ``max_condition`` (over its structural rank): away from singularities."""
        q = self.forward(joint_values, raise_on_failure=False)
        ok = q.converged.copy()
        if not self.c_j1 or not ok.any():
            return ok
        r = self.closure_rank()
        _, J = self.closure_equations(q.R[ok], q.t[ok])
        sv = np.linalg.svd(J[:, :, self.pas_v], compute_uv=False)  # type: ignore[index]
        ok[ok] = (sv[:, r - 1] > 0) & (sv[:, 0] <= max_condition * sv[:, r - 1])
        return ok

    # ------------------------------------------------------------ sensitivities
    def measured_jacobian(self, q: BatchedConfigurations) -> Array:
        """(N, 6, nv) the measured frame's velocity (origin, world axes) and angular velocity
        per tangent direction: Pinocchio's LOCAL_WORLD_ALIGNED frame Jacobian."""
        w, u, o = self._dof_twists(q.R, q.t)
        _, xf = self.frame_placement(q)
        n = len(q)
        J = np.zeros((n, 6, self.nv))
        s = self.supports[self.f_joint]
        for i, (j, k) in enumerate(self.dofs):
            if j not in s:
                continue
            v = self.joints[j].idx_v + k  # type: ignore[union-attr]
            J[:, :3, v] = u[:, i] + _cross(w[:, i], xf - o[:, i])
            J[:, 3:, v] = w[:, i]
        return J
