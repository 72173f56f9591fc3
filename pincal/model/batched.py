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
    each joint is: ``R`` (J, N, 3, 3), ``t`` (J, N, 3) -- the world placement of every joint
    (joint-major: each joint's placements are contiguous)."""

    values: dict[int, Any]
    R: Array
    t: Array
    converged: NDArray[np.bool_]
    residual: Array

    def __len__(self) -> int:
        return self.R.shape[1]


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
        self.place_identity_R = [bool(np.array_equal(Rk, np.eye(3))) for Rk in self.place_R]
        self.place_zero_t = [not np.any(tk) for tk in self.place_t]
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
        self.n_equations = int(sum(len(r) for r in self.c_rows))
        self.all_full_points = all(not w and len(r) == 3 for w, r in zip(self.c_weld, self.c_rows))
        self._schur = self._schur_structure() if self.all_full_points and self.c_j1 else None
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
        """World placements of every joint, joint-major: ``R`` (J, N, 3, 3), ``t`` (J, N, 3)."""
        first = values[1]
        n = len(first[0]) if isinstance(first, tuple) else len(first)
        R = np.empty((self.njoints, n, 3, 3))
        t = np.empty((self.njoints, n, 3))
        R[0] = np.eye(3)
        t[0] = 0.0
        for j in range(1, self.njoints):
            J = self.joints[j]
            assert J is not None
            p = self.parents[j]
            Rp = R[p]
            # The joint frame at zero motion: A = R_p . R_place, o = R_p t_place + t_p.
            if not p:
                A = np.broadcast_to(self.place_R[j], (n, 3, 3))
                o = np.broadcast_to(self.place_t[j], (n, 3))
            else:
                A = Rp if self.place_identity_R[j] else \
                    (Rp.reshape(-1, 3) @ self.place_R[j]).reshape(n, 3, 3)
                o = t[p] if self.place_zero_t[j] else \
                    (Rp.reshape(-1, 3) @ self.place_t[j]).reshape(n, 3) + t[p]
            v = values[j]
            if J.kind == "R":
                if J.aligned >= 0:
                    c, s_ = np.cos(v)[:, None], np.sin(v)[:, None]
                    a = J.aligned
                    b, d = (a + 1) % 3, (a + 2) % 3
                    Rj = R[j]
                    Rj[:, :, a] = A[:, :, a]
                    Rj[:, :, b] = c * A[:, :, b] + s_ * A[:, :, d]
                    Rj[:, :, d] = c * A[:, :, d] - s_ * A[:, :, b]
                else:
                    R[j] = A @ _rotation_about(J.axis, v)
                t[j] = o
            elif J.kind == "P":
                R[j] = A
                t[j] = o + v[:, None] * (A @ J.axis)
            elif J.kind == "FF":
                Rf, tf = v
                R[j] = A @ Rf
                t[j] = o + np.einsum("nij,nj->ni", A, tf)
            else:
                R[j] = A @ v
                t[j] = o
        return R, t

    def _anchors(self, R: Array, t: Array) -> tuple[Array, Array, Array, Array]:
        """World rotations and origins of every closure's two frames, closure-major:
        (C, N, 3, 3), (C, N, 3)."""
        if getattr(self, "_anchor_arrays", None) is None:
            self._anchor_arrays = (np.array(self.c_j1), np.array(self.c_j2),
                                   np.array(self.c_p1R), np.array(self.c_p1t)[:, :, None],
                                   np.array(self.c_p2R), np.array(self.c_p2t)[:, :, None])
        last = getattr(self, "_last_anchors", None)
        if last is not None and last[0] is R and last[1] is t:
            return last[2]
        j1, j2, p1R, p1t, p2R, p2t = self._anchor_arrays
        C, n = len(j1), R.shape[1]
        A1, A2 = R[j1].reshape(C, 3 * n, 3), R[j2].reshape(C, 3 * n, 3)  # BLAS: (3N, 3) @ (3, 3)
        R1 = (A1 @ p1R).reshape(C, n, 3, 3)
        x1 = (A1 @ p1t).reshape(C, n, 3) + t[j1]
        R2 = (A2 @ p2R).reshape(C, n, 3, 3)
        x2 = (A2 @ p2t).reshape(C, n, 3) + t[j2]
        self._last_anchors = (R, t, (R1, x1, R2, x2))  # the same placements are asked twice
        return R1, x1, R2, x2

    def _dof_twists(self, R: Array, t: Array) -> tuple[Array, Array, Array]:
        """Per dof, dof-major: world angular axis ``w``, translation ``u`` and point ``o``
        (D, N, 3): a point x of the dof's subtree moves by ``u + w x (x - o)``."""
        n, D = R.shape[1], len(self.dofs)
        w = np.zeros((D, n, 3))
        u = np.zeros((D, n, 3))
        o = np.zeros((D, n, 3))
        for i, (j, k) in enumerate(self.dofs):
            J = self.joints[j]
            assert J is not None
            if J.kind == "R":
                w[i] = R[j] @ J.axis
                o[i] = t[j]
            elif J.kind == "P":
                u[i] = R[j] @ J.axis
            elif J.kind == "FF":
                if k < 3:
                    u[i] = R[j, :, :, k]
                else:
                    w[i] = R[j, :, :, k - 3]
                    o[i] = t[j]
            else:
                w[i] = R[j, :, :, k]
                o[i] = t[j]
        return w, u, o

    def _spatial_twists(self, R: Array, t: Array) -> tuple[Array, Array]:
        """Per dof (D, N, 3): the angular axis ``w`` and the velocity ``v`` of the point at
        the world origin (a point x moves by ``v + w x x``)."""
        n, D = R.shape[1], len(self.dofs)
        w = np.zeros((D, n, 3))
        v = np.zeros((D, n, 3))
        for i, (j, k) in enumerate(self.dofs):
            J = self.joints[j]
            assert J is not None
            if J.kind == "P":
                v[i] = R[j, :, :, J.aligned] if J.aligned >= 0 else R[j] @ J.axis
                continue
            if J.kind == "FF" and k < 3:
                v[i] = R[j, :, :, k]
                continue
            if J.kind == "R":
                a = R[j, :, :, J.aligned] if J.aligned >= 0 else R[j] @ J.axis
            else:
                a = R[j, :, :, k - 3 if J.kind == "FF" else k]
            w[i] = a
            v[i] = _cross(t[j], a)  # -w x o = o x w
        return w, v

    def closure_equations(self, R: Array, t: Array, *, jacobian: bool = True,
                          columns: NDArray[np.int64] | None = None
                          ) -> tuple[Array, Array | None]:
        """Residuals (N, m) -- kept rows of ``R1^T (x2 - x1)`` (and ``log3(R1^T R2)`` for a
        weld) -- and their Jacobian in the tangent directions (N, m, nv), or only in
        ``columns`` of them (N, m, len(columns))."""
        n = R.shape[1]
        if not self.c_j1:
            ncol = self.nv if columns is None else len(columns)
            return np.zeros((n, 0)), (np.zeros((n, 0, ncol)) if jacobian else None)
        R1, x1, R2, x2 = self._anchors(R, t)
        R1t = np.swapaxes(R1, 2, 3)
        dx = x2 - x1
        # R1^T (x2 - x1): (C, N, 3), as three broadcast products (no tiny matmuls).
        rt = sum(R1[:, :, j, :] * dx[:, :, j, None] for j in range(3))
        parts = []
        for c in range(len(self.c_j1)):
            r = rt[c]
            if self.c_weld[c]:
                r = np.concatenate([r, _log3(R1t[c] @ R2[c])], axis=1)
            parts.append(r[:, self.c_rows[c]])
        res = np.concatenate(parts, axis=1)
        if not jacobian:
            return res, None
        # Spatial twists of every dof (world axes, at the world origin): a point x moves by
        # v + w x x. Both sides of a point closure then give R1^T [I, -[x2]x] (twist_2 -
        # twist_1): side 1's point term and frame 1's turning combine into x2. A weld's
        # rotation rows: R1^T (w_2 - w_1) (exact at the closure, where Newton ends).
        w, v = self._spatial_twists(R, t)
        cols = np.arange(self.nv) if columns is None else np.asarray(columns)
        masks = self._closure_masks()
        JT = np.zeros((n, len(cols), res.shape[1]))  # transposed: columns on axis 1
        where = np.full(self.nv, -1)
        where[cols] = np.arange(len(cols))
        row = 0
        for c in range(len(self.c_j1)):
            nz = np.nonzero(masks[c] * (where >= 0))[0]
            sgn = masks[c, nz][:, None, None]
            wc = w[nz] * sgn
            lin = v[nz] * sgn - _cross(x2[c][None], wc)  # (K_c, N, 3), world axes
            parts = [lin] + ([wc] if self.c_weld[c] else [])
            # R1^T applied, as (N, K_c, 3) @ (N, 3, 3) (numpy's stacked matmul is fast here).
            block = np.concatenate([np.swapaxes(P, 0, 1) @ R1[c] for P in parts], axis=2)
            rows = self.c_rows[c]
            JT[:, where[nz], row:row + len(rows)] = block[:, :, rows]
            row += len(rows)
        # Each (m, K) matrix of the transposed view is Fortran-ordered: LAPACK takes it as is.
        return res, np.swapaxes(JT, 1, 2)

    def _closure_masks(self) -> Array:
        """(C, nv): +1 for dofs that move only a closure's frame 2, -1 only its frame 1."""
        m = getattr(self, "_masks", None)
        if m is None:
            m = np.zeros((len(self.c_j1), self.nv))
            for c in range(len(self.c_j1)):
                s1, s2 = self.supports[self.c_j1[c]], self.supports[self.c_j2[c]]
                for i, (j, _) in enumerate(self.dofs):
                    m[c, i] = (j in s2) - (j in s1)
            self._masks = m
        return m

    def _schur_structure(self) -> dict[str, Any] | None:
        """Legs meeting at a shared body: every closure a full point with exactly two passive
        dofs of its own (a universal joint), the other passive dofs shared, as many closures
        as shared dofs (a hexapod, a 6-RUS, a 6-PUS, a Delta). Newton then eliminates each
        leg's own dofs with a cross product and solves a (shared x shared) system."""
        masks = self._closure_masks()
        pas = self.pas_v
        uses = (masks[:, pas] != 0)
        private = uses & (uses.sum(axis=0) == 1)[None]
        shared = np.nonzero(uses.sum(axis=0) > 1)[0]
        if not (np.all(private.sum(axis=1) == 2) and len(shared) == len(self.c_j1)
                and np.all(uses[:, shared]) and uses.sum(axis=0).min() >= 1):
            return None
        priv = np.array([np.nonzero(private[c])[0] for c in range(len(self.c_j1))])
        sgn_shared = masks[:, pas[shared]]
        if not np.all(sgn_shared == sgn_shared[:, :1]):
            return None  # a shared dof on different sides of one closure's loop
        return {"priv": priv, "shared": shared, "priv_v": pas[priv], "shared_v": pas[shared],
                "sgn_priv": masks[np.arange(len(self.c_j1))[:, None], pas[priv]],
                "sgn_c": sgn_shared[:, 0]}

    def _schur_step(self, R: Array, t: Array, res: Array) -> Array:
        """The Newton step (N, passive) for the :meth:`_schur_structure` case, from the
        world-frame closures ``x2 - x1`` (``res``, (N, 3C))."""
        S = self._schur
        assert S is not None
        _, _, _, x2 = self._anchors(R, t)
        w, v = self._spatial_twists(R, t)
        n, C = res.shape[0], len(self.c_j1)
        x2 = np.swapaxes(x2, 0, 1)  # (N, C, 3)
        r = res.reshape(n, C, 3)
        # Private columns: (N, C, 2, 3); shared: (N, C, s, 3), world axes, all at x2: the
        # Newton step of Pinocchio's frame-1 closures R1^T (x2 - x1) (frame 1's turning
        # moves side 1's term to x2), so that both paths take the same iterates from home
        # and reach the same assembly.
        dv_p, dv_s = S["priv_v"], S["shared_v"]
        sp = S["sgn_priv"][None, :, :, None]
        wp = np.moveaxis(w[dv_p], 2, 0) * sp
        vp = np.moveaxis(v[dv_p], 2, 0) * sp
        Pc = vp - _cross(x2[:, :, None], wp)
        ws, vs = np.swapaxes(w[dv_s], 0, 1), np.swapaxes(v[dv_s], 0, 1)  # (N, s, 3)
        sgn = S["sgn_c"][None, :, None]
        nrm = _cross(Pc[:, :, 0], Pc[:, :, 1])  # (N, C, 3): normal to each leg's own motions
        nrm /= np.linalg.norm(nrm, axis=2, keepdims=True)
        # The shared dofs move closure c's point by v_s - x2_c x w_s; along the normal:
        # nrm . v_s - w_s . (nrm x x2_c) (no (N, C, s, 3) array needed).
        A = sgn * (nrm @ np.swapaxes(vs, 1, 2) - _cross(nrm, x2) @ np.swapaxes(ws, 1, 2))
        b = -np.einsum("nci,nci->nc", r, nrm)
        ds = np.linalg.solve(A, b[..., None])[..., 0]  # (N, s)
        # Each leg's own dofs: least squares of P dp = -(r + S ds) (2 unknowns, 3 equations),
        # with S ds = v - x2_c x w for the shared motion's twist (v, w).
        V = np.einsum("nsi,ns->ni", vs, ds)[:, None]
        W = np.einsum("nsi,ns->ni", ws, ds)[:, None]
        rhs = -(r + sgn * (V - _cross(x2, np.broadcast_to(W, x2.shape))))
        G = np.einsum("ncai,ncbi->ncab", Pc, Pc)
        g = np.einsum("ncai,nci->nca", Pc, rhs)
        det = G[..., 0, 0] * G[..., 1, 1] - G[..., 0, 1] * G[..., 1, 0]
        dp0 = (G[..., 1, 1] * g[..., 0] - G[..., 0, 1] * g[..., 1]) / det
        dp1 = (G[..., 0, 0] * g[..., 1] - G[..., 1, 0] * g[..., 0]) / det
        step = np.zeros((n, len(self.pas_v)))
        step[:, S["priv"][:, 0]] = dp0
        step[:, S["priv"][:, 1]] = dp1
        step[:, S["shared"]] = ds
        return step

    def _world_equations(self, R: Array, t: Array, columns: NDArray[np.int64] | None,
                         jacobian: bool = True) -> tuple[Array, Array | None]:
        """The closures as Newton solves them when every closure is a full point: ``x2 - x1``
        in world axes (the same zero set as :meth:`closure_equations`, no rotation to apply),
        residuals (N, 3C) and the Jacobian (N, 3C, K), all closures at once."""
        _, x1, _, x2 = self._anchors(R, t)
        n, C = R.shape[1], x1.shape[0]
        res = np.transpose(x2 - x1, (1, 0, 2)).reshape(n, 3 * C)
        if not jacobian:
            return res, None
        cols = np.arange(self.nv) if columns is None else np.asarray(columns)
        key = cols.tobytes()
        cache = getattr(self, "_world_cache", {})
        if key not in cache:
            where = np.full(self.nv, -1)
            where[cols] = np.arange(len(cols))
            masks = self._closure_masks()
            ec, ed = np.nonzero(masks * (where >= 0)[None])
            flat = (where[ed][:, None] * (3 * C) + 3 * ec[:, None] + np.arange(3)[None]).ravel()
            cache[key] = (ec, ed, masks[ec, ed][None, :, None], flat, len(cols))
            self._world_cache = cache
        ec, ed, sgn, flat, K = cache[key]
        w, v = self._spatial_twists(R, t)
        W = np.swapaxes(w[ed], 0, 1)  # (N, E, 3)
        X = np.swapaxes(x2[ec], 0, 1)  # at x2 for both sides: Pinocchio's frame-1 Newton step
        lin = sgn * (np.swapaxes(v[ed], 0, 1) - _cross(X, W))
        JT = np.zeros((n, K * 3 * C))
        JT[:, flat] = lin.reshape(n, -1)
        return res, np.swapaxes(JT.reshape(n, K, 3 * C), 1, 2)

    def _scatter(self, E: dict[str, NDArray[np.int64]], col_of: NDArray[np.int64], ncol: int
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
        """Which (entry, component) values land where in the flattened (m, ncol) Jacobian."""
        key = (ncol, col_of.tobytes())
        cache = getattr(self, "_scatter_cache", {})
        if key not in cache:
            row_start = np.cumsum([0] + [len(r) for r in self.c_rows])
            e_idx, r_idx, flat = [], [], []
            for e, (c, v) in enumerate(zip(E["c"], E["v"])):
                col = col_of[v]
                if col < 0:
                    continue
                for pos, comp in enumerate(self.c_rows[c]):
                    e_idx.append(e)
                    r_idx.append(comp)
                    flat.append((row_start[c] + pos) * ncol + col)
            cache[key] = tuple(np.array(x, dtype=np.int64) for x in (e_idx, r_idx, flat))
            self._scatter_cache = cache
        return cache[key]

    def _closure_entries(self) -> dict[str, NDArray[np.int64]]:
        """Which dofs move which closure frame (structure, computed once): one entry per
        (closure, dof) whose dof is upstream of exactly one of the closure's two frames."""
        E = getattr(self, "_entries", None)
        if E is None:
            cs, dofs, sides, vs = [], [], [], []
            for c in range(len(self.c_j1)):
                s1, s2 = self.supports[self.c_j1[c]], self.supports[self.c_j2[c]]
                for i, (j, k) in enumerate(self.dofs):
                    if (j in s1) != (j in s2):
                        cs.append(c)
                        dofs.append(i)
                        sides.append(2 if j in s2 else 1)
                        vs.append(self.joints[j].idx_v + k)  # type: ignore[union-attr]
            row_c, row_comp = [], []
            for c, rows in enumerate(self.c_rows):
                row_c += [c] * len(rows)
                row_comp += list(rows)
            E = {"c": np.array(cs, dtype=np.int64), "dof": np.array(dofs, dtype=np.int64),
                 "side": np.array(sides, dtype=np.int64), "v": np.array(vs, dtype=np.int64),
                 "row_c": np.array(row_c, dtype=np.int64),
                 "row_comp": np.array(row_comp, dtype=np.int64)}
            self._entries = E
        return E

    @staticmethod
    def _take(values: dict[int, Any], rows: Any) -> dict[int, Any]:
        return {j: ((v[0][rows], v[1][rows]) if isinstance(v, tuple) else v[rows])
                for j, v in values.items()}

    @staticmethod
    def _write_back(values: dict[int, Any], rows: NDArray[np.int64], sub: dict[int, Any]
                    ) -> dict[int, Any]:
        if sub is values:
            return values
        out = {}
        for j, v in values.items():
            if isinstance(v, tuple):
                a, b = v[0].copy(), v[1].copy()
                a[rows], b[rows] = sub[j]
                out[j] = (a, b)
            else:
                a = np.array(v, dtype=float, copy=True)
                a[rows] = sub[j]
                out[j] = a
        return out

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
            R, t = self.placements(values) if n else (np.zeros((self.njoints, 0, 3, 3)),
                                                      np.zeros((self.njoints, 0, 3)))
            res, _ = self.closure_equations(R, t, jacobian=False) if n else (np.zeros((0, 0)),
                                                                              None)
            e = np.abs(res).max(axis=1) if res.size else np.zeros(n)
            return BatchedConfigurations(values, R, t, e <= tol, e)
        # Newton on the rows not yet closed, only on them, each with its own Jacobian from
        # the first step (as Pinocchio's per-pose path: a chord step with another row's
        # Jacobian can land on another assembly branch). Outside the shared-body structure
        # an inverse Jacobian is reused for chord steps once a step divides the residual by
        # 10 or more (a chord step costs ~1/5 of one with a new Jacobian and factorisation).
        square = len(pas) == self.n_equations
        if self.all_full_points:
            equations = self._world_equations
        else:
            def equations(R: Array, t: Array, columns: Any, jac: bool) -> Any:
                return self.closure_equations(R, t, jacobian=jac, columns=columns)
        inv: Array | None = None
        prev: Array | None = None
        act = np.arange(n)
        sub = values
        it = 0
        for it in range(max_iter):  # noqa: B007 - the count is reported
            R, t = self.placements(sub)
            res, _ = equations(R, t, None, False)
            err = np.abs(res).max(axis=1)
            ok = err <= tol
            if ok.any():
                if ok.all():
                    values = self._write_back(values, act, sub)
                    break
                values = self._write_back(values, act, sub)
                keep = ~ok
                act, sub, res, err = act[keep], self._take(sub, keep), res[keep], err[keep]
                R, t = R[:, keep], t[:, keep]
                inv = None if inv is None else inv[keep]
                prev = None if prev is None else prev[keep]
            if self._schur is not None:
                step = self._schur_step(R, t, res)
            else:
                if inv is None or prev is None or np.any(err > 0.1 * prev):
                    _, J = equations(R, t, pas, True)
                    try:
                        inv = np.linalg.inv(J) if square else np.linalg.pinv(J, rcond=1e-10)
                    except np.linalg.LinAlgError:
                        inv = np.linalg.pinv(J, rcond=1e-10)
                step = -(inv @ res[:, :, None])[:, :, 0]
            prev = err
            size = np.linalg.norm(step, axis=1)
            step *= np.where(size > 0.5, 0.5 / np.maximum(size, 1e-300), 1.0)[:, None]
            dv = np.zeros((len(act), self.nv))
            dv[:, pas] = step
            sub = self._integrate(sub, dv)
        else:
            values = self._write_back(values, act, sub)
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
        self.last_iterations = it + 1
        return BatchedConfigurations(values, R, t, done, err)

    def frame_placement(self, q: BatchedConfigurations) -> tuple[Array, Array]:
        """World rotation (N, 3, 3) and position (N, 3) of the measured frame."""
        Rj, tj = q.R[self.f_joint], q.t[self.f_joint]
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
            _, J = self.closure_equations(q.R, q.t, columns=self.pas_v)
            A = J[0]  # type: ignore[index]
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
        _, J = self.closure_equations(q.R[:, ok], q.t[:, ok], columns=self.pas_v)
        sv = np.linalg.svd(J, compute_uv=False)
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
            J[:, :3, v] = u[i] + _cross(w[i], xf - o[i])
            J[:, 3:, v] = w[i]
        return J
