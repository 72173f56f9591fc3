"""An independent count of identifiable parameters for parallel mechanisms with distance legs.

Written apart from pincal's Pinocchio model and its placement parameters: plain numpy,
physical parameters, its own forward kinematics (Newton on the platform pose) and a
central-difference identification Jacobian. Each leg is a distance constraint between a
platform point ``a`` (platform frame) and a point ``e`` that the leg's actuator moves:

* ``R`` (a crank): ``e = c + Rot(w, theta + off) e0`` -- pivot ``c``, axis ``w``, offset
  ``off``, the crank's end ``e0`` at zero; the rod has length ``L``: ``|p - e| = L``;
* ``P`` (a carriage): ``e = c + (theta + off) w + e0``, ``|p - e| = L``;
* ``L`` (the leg is the prismatic joint): ``|p - (c + e0)| = L + theta + off``.

A universal joint at ``e`` whose two axes are ``d`` apart (first axis ``x1``, fixed to the
actuator's link) makes the distance ``|p - e|^2 = L^2 + d^2 + 2 d L cos(theta2)`` with
``L sin(theta2) = (p - e) . x1``; ``d = 0`` (the nominal) is the plain distance leg.

Actuators may drive several legs (a Delta's crank drives a parallelogram of two rods).
The measured pose is that of a tool frame on the platform. Only the nominal numbers are
read from the URDF robot (at home); nothing else is shared with the code under test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

LEG = 11  # per leg: e0 (3), L, a (3), U-axis offset d, first U axis x1 (3)


def _skew(v):
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def _exp(w):
    th = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w / np.maximum(th[..., 0], 1e-300))
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _log(R):
    c = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    th = np.arccos(c)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    f = np.where(th < 1e-8, 0.5, th / (2 * np.sin(np.maximum(th, 1e-300))))
    return v * f[..., None]


@dataclass
class DistanceMechanism:
    kinds: list[str]  # per actuator
    leg_actuator: list[int]  # per leg
    params: np.ndarray  # the physical parameter vector (see layout())
    R0: np.ndarray  # platform orientation at home
    t0: np.ndarray  # platform position at home
    tool: np.ndarray  # the measured frame's origin in the platform frame

    def unpack(self, p):
        n_act = len(self.kinds)
        act = p[: 7 * n_act].reshape(n_act, 7)
        leg = p[7 * n_act:].reshape(-1, LEG)
        return act[:, :3], act[:, 3:6], act[:, 6], leg[:, :3], leg[:, 3], leg[:, 4:7]

    def u_offsets(self, p, theta):
        """(legs,) U-axis offsets and (N, legs, 3) first U axes."""
        _, w, off, _, _, _ = self.unpack(p)
        leg = p[7 * len(self.kinds):].reshape(-1, LEG)
        w = w / np.linalg.norm(w, axis=1, keepdims=True)
        x1 = np.empty((len(theta), len(self.leg_actuator), 3))
        for i, k in enumerate(self.leg_actuator):
            x0 = leg[i, 8:11] / np.linalg.norm(leg[i, 8:11])
            if self.kinds[k] == "R":
                x1[:, i] = np.einsum("nij,j->ni", _exp(w[k][None] * (theta[:, k] + off[k])[:, None]), x0)
            else:
                x1[:, i] = x0
        return leg[:, 7], x1

    def elbows(self, p, theta):
        """(N, legs, 3) leg base points and (N, legs) rod lengths for actuator values."""
        c, w, off, e0, L, _ = self.unpack(p)
        w = w / np.linalg.norm(w, axis=1, keepdims=True)
        out = np.empty((len(theta), len(self.leg_actuator), 3))
        length = np.broadcast_to(L, (len(theta), len(L))).copy()
        for i, k in enumerate(self.leg_actuator):
            ang = theta[:, k] + off[k]
            if self.kinds[k] == "R":
                R = _exp(w[k][None] * ang[:, None])
                out[:, i] = c[k] + np.einsum("nij,j->ni", R, e0[i])
            elif self.kinds[k] == "P":
                out[:, i] = c[k] + ang[:, None] * w[k] + e0[i]
            else:
                out[:, i] = c[k] + e0[i]
                length[:, i] = L[i] + ang
        return out, length

    def residual(self, p, theta, t, R):
        """Each leg's constraint (N, legs) and its gradient in the pose (N, legs, 6)."""
        _, _, _, _, _, a = self.unpack(p)
        e, length = self.elbows(p, theta)
        d, x1 = self.u_offsets(p, theta)
        Ra = np.einsum("nij,lj->nli", R, a)
        v = t[:, None] + Ra - e
        s = np.einsum("nli,nli->nl", v, x1)
        cos2 = np.sqrt(np.maximum(1 - (s / length) ** 2, 1e-30))
        f = np.einsum("nli,nli->nl", v, v) - length**2 - d**2 - 2 * d * length * cos2
        g = 2 * v + (2 * d * s / (length * cos2))[..., None] * x1  # df/dv
        return f, np.concatenate([g, np.cross(Ra, g)], axis=2)  # v moves by dt + dw x Ra

    def forward(self, p, theta, iterations=40):
        """Measured poses: positions (N, 3) and rotations (N, 3, 3)."""
        n = len(theta)
        t = np.broadcast_to(self.t0, (n, 3)).copy()
        R = np.broadcast_to(self.R0, (n, 3, 3)).copy()
        for _ in range(iterations):
            f, J = self.residual(p, theta, t, R)
            step = np.linalg.solve(J, -f[..., None])[..., 0]
            size = np.linalg.norm(step, axis=1, keepdims=True)
            step *= np.minimum(1.0, 0.05 / np.maximum(size, 1e-300))  # at most 5 cm / 0.05 rad
            t = t + step[:, :3]
            R = _exp(step[:, 3:]) @ R
            if size.max() < 1e-15:
                break
        return t + np.einsum("nij,j->ni", R, self.tool), R

    def columns(self, which: str) -> np.ndarray:
        """Parameter indices: ``physical`` (no U offsets) or ``all``."""
        n_act = 7 * len(self.kinds)
        idx = [k for k in range(self.params.size) if which == "all" or k < n_act
               or (k - n_act) % LEG < 7]
        return np.array(idx)

    def identification_jacobian(self, theta, h=1e-6, rot_weight=1.0, position_only=False,
                                which="physical"):
        """(N*rows, P) central differences of the measured pose (rotation rows weighted)."""
        P = self.params.size
        cols = []
        for j in self.columns(which):
            dp = np.zeros(P)
            dp[j] = h
            tp, Rp = self.forward(self.params + dp, theta)
            tm, Rm = self.forward(self.params - dp, theta)
            col = [(tp - tm) / (2 * h)]
            if not position_only:
                col.append(rot_weight * _log(Rp @ np.swapaxes(Rm, 1, 2)) / (2 * h))
            cols.append(np.concatenate(col, axis=1).ravel())
        return np.column_stack(cols)


def from_robot(robot) -> DistanceMechanism:
    """The distance model of a shipped 6-UPS (URDF), 6-RUS, 6-PUS or Delta at its home."""
    chain = robot.chain
    model, data = chain.model, chain.data
    q = chain.home_configuration()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    names = list(model.names)
    plat = data.oMi[chain.output_joint_id]
    kinds, act_params, leg_params, leg_act = [], [], [], []
    act_index = {}
    for k, (jname, jid) in enumerate(zip(robot.actuated_joints, chain.actuated_joint_ids)):
        M = data.oMi[jid]
        kind = chain.actuated_kinds[k]
        is_leg = jname.endswith("prismatic")  # the hexapod's legs are the prismatic joints
        kinds.append("L" if is_leg else ("R" if kind == "revolute" else "P"))
        act_index[jname] = k
        act_params.append(np.concatenate([M.translation, M.rotation[:, 2], [0.0]]))
    for c in robot.spec.closures:
        leg = c.name.rsplit("_", 1)[0]
        u1 = names.index(f"{leg}_u1")
        # The actuator driving this leg: the actuated joint supporting the U joint (the
        # hexapod: the prismatic joint below it).
        k = next(i for i, j in enumerate(chain.actuated_joint_ids)
                 if j in model.supports[u1] or u1 in model.supports[j])
        cm = chain.constraint_models[[x.name for x in robot.spec.closures].index(c.name)]
        anchor_world = (data.oMi[cm.joint2_id] * cm.joint2_placement).translation
        a = plat.actInv(pin.SE3(np.eye(3), anchor_world)).translation
        u_world = data.oMi[u1].translation
        if kinds[k] == "L":
            e0 = np.zeros(3)
            act_params[k][:3] = u_world
            L = np.linalg.norm(anchor_world - u_world) - chain.actuated(q)[k]
        else:
            e0 = u_world - act_params[k][:3]
            L = np.linalg.norm(anchor_world - u_world)
        leg_act.append(k)
        x1 = data.oMi[u1].rotation[:, 0]
        x1_act = data.oMi[chain.actuated_joint_ids[k]].rotation.T @ x1 if kinds[k] == "R" else x1
        leg_params.append(np.concatenate([e0, [L], a, [0.0], x1_act]))
    tool = plat.actInv(data.oMf[chain.measured_frame_id]).translation
    params = np.concatenate([np.concatenate(act_params), np.concatenate(leg_params)])
    return DistanceMechanism(kinds, leg_act, params, plat.rotation.copy(),
                             plat.translation.copy(), tool)


def scaled_rank(A, rcond=1e-7):
    col = np.linalg.norm(A, axis=0)
    keep = col > 1e-10 * col.max()
    sv = np.linalg.svd(A[:, keep] / col[keep], compute_uv=False)
    return int(np.sum(sv > rcond * sv[0]))
