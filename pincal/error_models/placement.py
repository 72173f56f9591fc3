"""The generic ``placement`` error model of any closed chain on Pinocchio.

Parameters are perturbations of the model's geometry where Pinocchio keeps it:

* ``joint`` parameters perturb a joint placement ``jMi`` (the joint frame in
  its parent joint's frame): ``tx, ty, tz`` translate it along the *parent*
  frame's axes [m]; ``rx, ry, rz`` rotate it about its own axes,
  ``jMi <- jMi exp([r]x)`` [rad].
* ``anchor`` parameters translate a closure anchor (side 1 or 2) along the
  axes of the joint frame that carries it [m].

The pose sensitivity comes from the implicit function theorem on the closure
constraints ``c(q, p) = 0`` with the actuated joints held: ``dq_passive =
-J_passive^-1 dc/dp``; the output (floating) joint's part of ``dq_passive`` is
the pose error. ``dc/dp`` follows from how each perturbation moves the two
anchor points: a joint translation moves every point of the joint's subtree by
``R_parent e``, a joint rotation by ``(R_F e) x (x - o_F)`` with ``F`` the
joint frame at zero motion, an anchor translation moves its point by
``R_joint e``. Nothing here is specific to a mechanism.

Which parameters to use is the caller's choice (``select``); the closure
sidecar may list them under ``calibration_parameters``, e.g.::

    calibration_parameters:
      - {joint: leg1_u1, components: [tx, ty, tz]}
      - {joint: leg1_prismatic, components: [tz]}
      - {anchor: leg1_spherical, side: 2, components: [x, y, z]}
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv as _dgesv

from pincal.error_models.base import ErrorModel, Parameter
from pincal.exceptions import ConvergenceError, InputError
from pincal.model.closed_chain import ClosedChainModel

__all__ = ["PlacementParameter", "PlacementModel", "parameters_from_spec", "all_placement_parameters"]

Array = NDArray[np.float64]
_JOINT_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
_ANCHOR_COMPONENTS = ("x", "y", "z")


@dataclass(frozen=True)
class PlacementParameter:
    """One scalar placement perturbation."""

    kind: str  # "joint" or "anchor"
    element: str  # joint name, or closure name
    component: str  # tx..rz for joints, x/y/z for anchors
    side: int = 0  # anchors: 1 or 2

    @property
    def name(self) -> str:
        if self.kind == "joint":
            return f"{self.element}.{self.component}"
        return f"{self.element}.anchor{self.side}.{self.component}"

    @property
    def unit(self) -> str:
        return "rad" if self.kind == "joint" and self.component.startswith("r") else "m"


def parameters_from_spec(entries: Any, *, source: str = "calibration_parameters") -> list[PlacementParameter]:
    """Parse a ``calibration_parameters`` list (see module docstring)."""
    if not isinstance(entries, Sequence) or isinstance(entries, str):
        raise InputError(f"{source}: expected a list of {{joint|anchor: ..., components: [...]}}")
    out: list[PlacementParameter] = []
    for k, e in enumerate(entries):
        if not isinstance(e, Mapping):
            raise InputError(f"{source}[{k}]: expected a mapping")
        comps = e.get("components")
        if "joint" in e:
            valid = _JOINT_COMPONENTS
            kind, element, side = "joint", str(e["joint"]), 0
        elif "anchor" in e:
            valid = _ANCHOR_COMPONENTS
            kind, element, side = "anchor", str(e["anchor"]), int(e.get("side", 0))
            if side not in (1, 2):
                raise InputError(f"{source}[{k}].side: expected 1 or 2, got {e.get('side')!r}")
        else:
            raise InputError(f"{source}[{k}]: expected a 'joint' or an 'anchor' key")
        if not isinstance(comps, Sequence) or not comps or any(c not in valid for c in comps):
            raise InputError(f"{source}[{k}].components: expected a list from {', '.join(valid)}")
        out += [PlacementParameter(kind, element, c, side) for c in comps]
    return out


def all_placement_parameters(chain: ClosedChainModel) -> list[PlacementParameter]:
    """Every joint-placement component (except the output joint's) and every anchor translation."""
    out: list[PlacementParameter] = []
    for j in range(1, chain.model.njoints):
        if j == chain.output_joint_id:
            continue
        out += [PlacementParameter("joint", chain.model.names[j], c) for c in _JOINT_COMPONENTS]
    for c in chain.spec.closures:
        for side in (1, 2):
            out += [PlacementParameter("anchor", c.name, a, side) for a in _ANCHOR_COMPONENTS]
    return out


def _key(delta: Array, readings: Array) -> bytes:
    d = np.ascontiguousarray(delta, dtype=float)
    r = np.ascontiguousarray(np.atleast_2d(readings), dtype=float)
    return d.tobytes() + str(r.shape).encode() + r.tobytes()


class PlacementModel(ErrorModel):
    """Generic error model over joint placements and closure anchors."""

    name = "placement"

    def __init__(self, chain: ClosedChainModel, select: Sequence[PlacementParameter] | None = None,
                 *, fk_tol: float = 1e-12, gains: Array | None = None,
                 estimate_gains: bool = False, gain_unit: str = "1") -> None:
        self.chain = chain
        self.fk_tol = fk_tol
        n_act = len(chain.idx_q_actuated)
        # Actuator transmission: actuated joint value = gain * reading.
        self.gains = np.ones(n_act) if gains is None else np.asarray(gains, dtype=float).copy()
        if self.gains.shape != (n_act,):
            raise InputError(f"gains: expected {n_act} values, one per actuated joint")
        self.estimate_gains = estimate_gains
        sel = list(select) if select is not None else all_placement_parameters(chain)
        names = list(chain.model.names)
        closures = [c.name for c in chain.spec.closures]
        self.select = sel
        self._kind = np.zeros(len(sel), dtype=int)  # 0 joint-t, 1 joint-r, 2 anchor
        self._elem = np.zeros(len(sel), dtype=int)  # joint id or closure index
        self._axis = np.zeros(len(sel), dtype=int)
        self._side = np.zeros(len(sel), dtype=int)
        for k, p in enumerate(sel):
            if p.kind == "joint":
                if p.element not in names:
                    raise InputError(f"placement parameter {p.name}: no joint {p.element!r}")
                j = names.index(p.element)
                if j == chain.output_joint_id:
                    raise InputError(f"placement parameter {p.name}: the output joint's placement "
                                     "is the pose itself, not a parameter")
                self._kind[k] = 0 if p.component.startswith("t") else 1
                self._elem[k] = j
                self._axis[k] = "xyz".index(p.component[1])
            else:
                if p.element not in closures:
                    raise InputError(f"placement parameter {p.name}: no closure {p.element!r}; "
                                     f"closures: {', '.join(closures)}")
                self._kind[k] = 2
                self._elem[k] = closures.index(p.element)
                self._axis[k] = "xyz".index(p.component)
                self._side[k] = p.side
        if len({p.name for p in sel}) != len(sel):
            raise InputError("placement parameters: the same component is selected twice")
        self._params = tuple(
            Parameter(p.name, p.unit, p.kind, f"{p.kind} placement perturbation {p.name}")
            for p in sel
        )
        self._n_place = len(sel)
        if estimate_gains:
            self._params += tuple(
                Parameter(f"{name}.gain", gain_unit, "gain",
                          f"transmission of actuated joint {name} (joint value per reading)")
                for name in chain.spec.actuated_joints)
        # supports[j] = ancestors of joint j (itself included).
        self._ancestors = [set(chain.model.supports[j]) for j in range(chain.model.njoints)]
        self._cache: tuple[bytes, ClosedChainModel] | None = None
        self._entry_arrays: dict[str, NDArray[Any]] | None = None
        self._jp_cache: tuple[Any, ...] | None = None
        self._rows_out: NDArray[np.int64] | None = None
        self._last_configurations: tuple[bytes, Array, list[Array]] | None = None

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    # --------------------------------------------------------------- perturbation
    def gain_values(self, delta: Array) -> Array:
        """Actuator transmissions for ``delta`` (the nominal ones unless gains are estimated)."""
        if not self.estimate_gains:
            return self.gains
        return self.gains + np.asarray(delta, dtype=float)[self._n_place:]

    def perturbed_chain(self, delta: Array) -> ClosedChainModel:
        """The closed-chain model with ``delta`` applied to its placements."""
        delta = np.asarray(delta, dtype=float)[: self._n_place]
        key = delta.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        if not np.any(delta):
            chain = self.chain
        else:
            joints: dict[int, pin.SE3] = {}
            anchors: dict[tuple[int, int], pin.SE3] = {}
            for k, d in enumerate(delta):
                if d == 0.0:
                    continue
                kind, e, ax = self._kind[k], int(self._elem[k]), self._axis[k]
                if kind < 2:
                    M = joints.setdefault(e, pin.SE3(self.chain.model.jointPlacements[e]))
                    vec = np.zeros(3)
                    vec[ax] = d
                    if kind == 0:
                        M.translation = M.translation + vec
                    else:
                        M.rotation = M.rotation @ pin.exp3(vec)
                else:
                    side = int(self._side[k])
                    M = anchors.setdefault((e, side), self.chain.anchor_placement(e, side))
                    t = M.translation.copy()
                    t[ax] += d
                    M.translation = t
            chain = self.chain.with_placements(joints, anchors)
        self._cache = (key, chain)
        return chain

    def geometry(self, delta: Array) -> ClosedChainModel:
        """The calibrated model: the closed chain with ``delta``'s placements (mechanisms
        that have a geometry of their own map the placements back to it)."""
        return self.perturbed_chain(delta)

    # --------------------------------------------------------------- kinematics
    def configurations(self, delta: Array, readings: Array, *, initial: Array | None = None) -> list[Array]:
        chain = self.perturbed_chain(delta)
        qs = []
        bad = []
        guesses = None if initial is None else np.asarray(initial)  # once, not per row
        joint_values = np.atleast_2d(readings) * self.gain_values(delta)
        for n, s in enumerate(joint_values):
            guess = None if guesses is None else guesses[n]
            sol = chain.forward(s, guess, tol=self.fk_tol)
            if not sol.converged:
                bad.append(n + 1)
            qs.append(sol.q)
        if bad:
            raise ConvergenceError(f"placement model: closed-chain forward kinematics did not "
                                   f"converge for rows {bad[:10]}", rows=bad)
        return qs

    @staticmethod
    def output_pose(chain: ClosedChainModel, q: Array) -> Array:
        oM = chain.output_placement(q)
        return np.concatenate([oM.translation, pin.rpy.matrixToRpy(oM.rotation)])

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        chain = self.perturbed_chain(delta)
        init_q = None
        if initial is not None:
            # Initial guesses as poses: start from home with the output joint moved there.
            init_q = []
            for pose in np.atleast_2d(initial):
                q0 = chain.home_configuration()
                oM = pin.SE3(pin.rpy.rpyToMatrix(pose[3:]), pose[:3].copy())
                init_q.append(chain.set_output(q0, oM))
        qs = self.configurations(delta, readings, initial=init_q)
        out = np.array([self.output_pose(chain, q) for q in qs])
        # An identification asks for the Jacobian at exactly these poses next: keep the
        # assembled configurations so that it need not solve the closures again.
        self._last_configurations = (_key(delta, readings), out.copy(), qs)
        return out

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        chain = self.perturbed_chain(delta)
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        last = self._last_configurations
        if last is not None and last[0] == _key(delta, readings) and np.array_equal(last[1], poses):
            qs = last[2]  # the configurations predict() assembled at these very poses
        else:
            qs = self.configurations(delta, readings, initial=[
                chain.set_output(chain.home_configuration(),
                                 pin.SE3(pin.rpy.rpyToMatrix(p[3:]), p[:3].copy()))
                for p in poses
            ])
        J = np.array([self.jacobian_at(chain, q) for q in qs])
        if self.estimate_gains:
            # d(pose)/d(gain_k) = d(pose)/d(joint_k) * reading_k
            Jg = np.array([self.actuation_sensitivity(chain, q) for q in qs])  # (N, 6, n_act)
            J = np.concatenate([J, Jg * np.atleast_2d(readings)[:, None, :]], axis=2)
        return J

    def actuation_sensitivity(self, chain: ClosedChainModel, q: Array) -> Array:
        """(6, n_act) output pose change per unit actuated-joint value, by the implicit
        function theorem on the closures: ``dq_passive = -J_passive^-1 J_actuated``."""
        _, Jc = chain.closure_jacobian(q)
        passive = chain.passive_v_forward
        dv = -np.linalg.lstsq(Jc[:, passive], Jc[:, chain.idx_v_actuated], rcond=None)[0]
        twist = dv[self._output_rows(chain)]
        R_out = chain.data.oMi[chain.output_joint_id].rotation
        return np.vstack([R_out @ twist[:3], R_out @ twist[3:]])

    def _entries(self) -> dict[str, NDArray[Any]]:
        """Which (parameter, closure) pairs are coupled, and how: structure only, computed once.

        A joint parameter moves a closure's anchor point when the joint supports exactly
        one of the closure's two joints (``sign`` +1: the side-2 point moves, -1: side 1);
        an anchor parameter moves its own anchor.
        """
        if self._entry_arrays is not None:
            return self._entry_arrays
        model = self.chain.model
        cms = self.chain.constraint_models
        rows: list[tuple[int, int, int, int, int, int, int]] = []  # k, c, sign, kind, axis, joint, ref
        for k in range(len(self.select)):
            kind, e, ax = int(self._kind[k]), int(self._elem[k]), int(self._axis[k])
            if kind == 2:
                side = int(self._side[k])
                cm = cms[e]
                ref = cm.joint1_id if side == 1 else cm.joint2_id
                rows.append((k, e, 1 if side == 2 else -1, 2, ax, e, ref))
                continue
            for c, cm in enumerate(cms):
                in1, in2 = e in self._ancestors[cm.joint1_id], e in self._ancestors[cm.joint2_id]
                if in1 == in2:
                    continue  # moves both points alike (or neither)
                rows.append((k, c, 1 if in2 else -1, kind, ax, e, int(model.parents[e])))
        arr = np.array(rows, dtype=np.int64).reshape(-1, 7)
        ref = arr[:, 6]
        needed = np.unique(ref)
        self._entry_arrays = {
            "k": arr[:, 0], "c": arr[:, 1], "sign": arr[:, 2].astype(float), "kind": arr[:, 3],
            "axis": arr[:, 4], "joint": arr[:, 5], "needed": needed,
            "slot": np.searchsorted(needed, ref),  # position of each entry's frame in `needed`
            "rot": np.nonzero(arr[:, 3] == 1)[0],
        }
        return self._entry_arrays

    def _joint_placements(self, chain: ClosedChainModel, joints: NDArray[np.int64]) -> tuple[Array, Array]:
        """Rotations and translations of ``jointPlacements`` of ``joints`` (cached per chain)."""
        cache = self._jp_cache
        if cache is not None and cache[0] is chain and np.array_equal(cache[1], joints):
            return cache[2], cache[3]
        R = np.empty((len(joints), 3, 3))
        p = np.empty((len(joints), 3))
        for i, j in enumerate(joints):
            M = chain.model.jointPlacements[int(j)]
            R[i], p[i] = M.rotation, M.translation
        self._jp_cache = (chain, joints, R, p)
        return R, p

    def jacobian_at(self, chain: ClosedChainModel, q: Array) -> Array:
        """(6, P) output pose error per parameter at an assembled configuration ``q``.

        ``dc/dp`` is assembled for all coupled (parameter, closure) pairs at once:
        a joint translation moves a point by ``R_parent e``, a joint rotation by
        ``(R_F e) x (x - o_F)`` (``F`` the joint frame at zero motion), an anchor
        translation by ``R_joint e``; then ``dq_passive = -J_passive^-1 dc/dp``.
        """
        _, Jc = chain.closure_jacobian(q)  # runs forward kinematics, calc of every closure
        oMi = chain.data.oMi
        P = len(self.select)
        n_c = len(chain.constraint_models)
        E = self._entries()
        needed = E["needed"]
        Rn = np.empty((len(needed), 3, 3))
        tn = np.empty((len(needed), 3))
        for i, j in enumerate(needed):
            M = oMi[int(j)]
            Rn[i], tn[i] = M.rotation, M.translation
        X = np.empty((n_c, 2, 3))  # anchor points x1, x2 (world)
        R1 = np.empty((n_c, 3, 3))
        for c, cd in enumerate(chain.constraint_datas):
            X[c, 0] = cd.oMc1.translation
            X[c, 1] = cd.oMc2.translation
            R1[c] = cd.oMc1.rotation
        slot, axis, sign, cc = E["slot"], E["axis"], E["sign"], E["c"]
        Rref = Rn[slot]  # parent joint frame (joint parameters) or anchor joint frame
        disp = Rref[np.arange(len(slot)), :, axis]  # R e_axis: translations and anchors
        rot = E["rot"]
        if rot.size:
            Rjp, pjp = self._joint_placements(chain, E["joint"][rot])
            RF = Rref[rot] @ Rjp
            oF = np.einsum("eij,ej->ei", Rref[rot], pjp) + tn[slot[rot]]
            w = RF[np.arange(rot.size), :, axis[rot]]
            x = X[cc[rot], np.where(sign[rot] > 0, 1, 0)]
            disp[rot] = np.cross(w, x - oF)
        dx = sign[:, None] * disp
        dc = np.zeros((n_c, 3, P))
        dc[cc, :, E["k"]] = np.einsum("eji,ej->ei", R1[cc], dx)  # in frame 1: R1^T dx
        dc = dc.reshape(3 * n_c, P)
        passive = chain.passive_v_forward
        Jp = Jc[:, passive]
        dv = None
        if len(passive) == Jc.shape[0]:
            _, _, sol, info = _dgesv(Jp, dc)  # LAPACK LU directly: no numpy.linalg overhead
            if info == 0 and np.all(np.isfinite(sol)):
                dv = -sol
        if dv is None:
            dv = -np.linalg.lstsq(Jp, dc, rcond=None)[0]
        # Output joint part, as a body twist of the output joint; to base frame.
        rows = self._output_rows(chain)
        twist = dv[rows]
        R_out = oMi[chain.output_joint_id].rotation
        return np.vstack([R_out @ twist[:3], R_out @ twist[3:]])

    def _output_rows(self, chain: ClosedChainModel) -> NDArray[np.int64]:
        """Rows of the output joint's velocity among the passive velocities (structure only)."""
        if self._rows_out is None:
            pos = {int(v): i for i, v in enumerate(chain.passive_v_forward)}
            self._rows_out = np.array([pos[int(v)] for v in chain.idx_v_output])
        return self._rows_out
