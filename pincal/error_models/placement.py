"""The generic ``placement`` error model of any mechanism on Pinocchio (closed chain or serial).

Parameters are perturbations of the model's geometry where Pinocchio keeps it:

* ``joint`` parameters perturb a joint placement ``jMi`` (the joint frame in
  its parent joint's frame): ``tx, ty, tz`` translate it along the *parent*
  frame's axes [m]; ``rx, ry, rz`` rotate it about its own axes,
  ``jMi <- jMi exp([r]x)`` [rad];
* ``anchor`` parameters move a closure anchor (side 1 or 2): ``x, y, z``
  translate it along the axes of the joint frame that carries it [m]; for a
  ``weld`` closure ``rx, ry, rz`` also rotate it about its own axes [rad];
* ``offset`` parameters are the zero offsets of the actuated joints (joint
  value = gain x reading + offset) [rad or m];
* optionally the actuated joints' transmissions (gains, ``estimate_gains``).

The pose of the measured frame moves directly when a parameter is upstream of
it, and through the passive joints when it disturbs a closure: by the implicit
function theorem on the closure equations ``c(q, p) = 0`` with the actuated
joints held, ``dq_passive = -J_passive^+ (dc/dp + J_actuated dq_actuated/dp)``
(a least-squares, minimum-norm solve when the closures are redundant). ``dc/dp``
follows from how each perturbation moves the two closure frames: a joint
translation moves every point of the joint's subtree by ``R_parent e``, a joint
rotation by ``w x (x - o_F)`` with ``w = R_F e`` and ``F`` the joint frame at
zero motion, an anchor translation its point by ``R_joint e``. Nothing here is
specific to a mechanism.

Which parameters to use is the caller's choice (``select``; by default
:func:`all_placement_parameters`: every joint placement, offset and anchor, most
of them redundant -- :mod:`pincal.identify.identifiability` reduces them to a
base set). The closure sidecar may list them under ``calibration_parameters``::

    calibration_parameters:
      - {joint: leg1_u1, components: [tx, ty, tz]}
      - {joint: leg1_prismatic, components: [tz]}
      - {anchor: leg1_spherical, side: 2, components: [x, y, z]}
      - {offset: motor_a}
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
from pincal.model.closed_chain import ClosedChainModel, weld_correction

__all__ = ["PlacementParameter", "PlacementModel", "parameters_from_spec",
           "all_placement_parameters", "parameter_entries"]

Array = NDArray[np.float64]
_JOINT_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")
_ANCHOR_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
#: Parameter kind codes of the Jacobian's structure.
_JT, _JR, _AT, _AR, _OFF = 0, 1, 2, 3, 4
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class PlacementParameter:
    """One scalar placement perturbation."""

    kind: str  # "joint", "anchor" or "offset"
    element: str  # joint name, or closure name
    component: str  # tx..rz for joints, x..rz for anchors, "offset"
    side: int = 0  # anchors: 1 or 2
    joint_unit: str = "rad"  # offsets: the joint's unit

    @property
    def name(self) -> str:
        if self.kind == "joint":
            return f"{self.element}.{self.component}"
        if self.kind == "offset":
            return f"{self.element}.offset"
        return f"{self.element}.anchor{self.side}.{self.component}"

    @property
    def unit(self) -> str:
        if self.kind == "offset":
            return self.joint_unit
        return "rad" if self.component.startswith("r") else "m"


def parameters_from_spec(entries: Any, *, source: str = "calibration_parameters",
                         chain: ClosedChainModel | None = None) -> list[PlacementParameter]:
    """Parse a ``calibration_parameters`` list (see module docstring)."""
    if not isinstance(entries, Sequence) or isinstance(entries, str):
        raise InputError(f"{source}: expected a list of {{joint|anchor|offset: ..., "
                         "components: [...]}}")
    out: list[PlacementParameter] = []
    for k, e in enumerate(entries):
        if not isinstance(e, Mapping):
            raise InputError(f"{source}[{k}]: expected a mapping")
        if "offset" in e:
            name = str(e["offset"])
            unit = "rad"
            if chain is not None:
                if name not in chain.spec.actuated_joints:
                    raise InputError(f"{source}[{k}].offset: {name!r} is not an actuated joint")
                kind = chain.actuated_kinds[chain.spec.actuated_joints.index(name)]
                unit = "m" if kind == "prismatic" else "rad"
            out.append(PlacementParameter("offset", name, "offset", 0, unit))
            continue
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
            raise InputError(f"{source}[{k}]: expected a 'joint', 'anchor' or 'offset' key")
        if not isinstance(comps, Sequence) or not comps or any(c not in valid for c in comps):
            raise InputError(f"{source}[{k}].components: expected a list from {', '.join(valid)}")
        out += [PlacementParameter(kind, element, c, side) for c in comps]
    return out


def parameter_entries(params: Sequence[PlacementParameter]) -> list[dict[str, Any]]:
    """The ``calibration_parameters`` entries of a parameter list (inverse of
    :func:`parameters_from_spec`)."""
    out: list[dict[str, Any]] = []
    for p in params:
        if p.kind == "offset":
            out.append({"offset": p.element})
            continue
        key = {"joint": p.element} if p.kind == "joint" else {"anchor": p.element, "side": p.side}
        if out and all(out[-1].get(k) == v for k, v in key.items()) and \
                len(out[-1]) == len(key) + 1:
            out[-1]["components"].append(p.component)
        else:
            out.append({**key, "components": [p.component]})
    return out


def all_placement_parameters(chain: ClosedChainModel, *, offsets: bool = True
                             ) -> list[PlacementParameter]:
    """Every joint-placement component (except the floating output joint's, which is the
    pose itself, and a held joint's child-side duplicates), every anchor component (3
    translations; 3 rotations more for a weld) and every actuated joint's offset."""
    out: list[PlacementParameter] = []
    for j in range(1, chain.model.njoints):
        if j == chain.output_joint_id:
            continue
        out += [PlacementParameter("joint", chain.model.names[j], c) for c in _JOINT_COMPONENTS]
    for c in chain.spec.closures:
        comps = _ANCHOR_COMPONENTS if c.type == "weld" else _ANCHOR_COMPONENTS[:3]
        for side in (1, 2):
            out += [PlacementParameter("anchor", c.name, a, side) for a in comps]
    if offsets:
        for name, kind in zip(chain.spec.actuated_joints, chain.actuated_kinds):
            out.append(PlacementParameter("offset", name, "offset", 0,
                                          "m" if kind == "prismatic" else "rad"))
    return out


def _key(delta: Array, readings: Array) -> bytes:
    d = np.ascontiguousarray(delta, dtype=float)
    r = np.ascontiguousarray(np.atleast_2d(readings), dtype=float)
    return d.tobytes() + str(r.shape).encode() + r.tobytes()


def _cross(a: Array, b: Array) -> Array:
    """Row-wise cross products of (n, 3) arrays (faster than np.cross for small n)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                     a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


class PlacementModel(ErrorModel):
    """Generic error model over joint placements, joint offsets, closure anchors and gains.

    Parameters
    ----------
    chain:
        The nominal mechanism.
    select:
        The parameters (default :func:`all_placement_parameters`).
    gains, offsets:
        The nominal transmissions (joint value = gain x reading + offset), one per actuated
        joint (default 1 and 0).
    estimate_gains:
        Add the gains as parameters (``gain_unit`` their unit).
    """

    name = "placement"

    def __init__(self, chain: ClosedChainModel, select: Sequence[PlacementParameter] | None = None,
                 *, fk_tol: float = 1e-12, gains: Array | None = None,
                 offsets: Array | None = None, estimate_gains: bool = False,
                 gain_unit: str = "1") -> None:
        self.chain = chain
        self.fk_tol = fk_tol
        n_act = chain.n_actuated
        self.gains = np.ones(n_act) if gains is None else np.asarray(gains, dtype=float).copy()
        self.offsets = np.zeros(n_act) if offsets is None else np.asarray(offsets,
                                                                          dtype=float).copy()
        if self.gains.shape != (n_act,) or self.offsets.shape != (n_act,):
            raise InputError(f"gains / offsets: expected {n_act} values, one per actuated joint")
        self.estimate_gains = estimate_gains
        sel = list(select) if select is not None else all_placement_parameters(chain)
        names = list(chain.model.names)
        closures = [c.name for c in chain.spec.closures]
        self.select = sel
        P = len(sel)
        self._kind = np.zeros(P, dtype=np.int64)
        self._elem = np.zeros(P, dtype=np.int64)  # joint id, closure index or actuated index
        self._axis = np.zeros(P, dtype=np.int64)
        self._side = np.zeros(P, dtype=np.int64)
        for k, p in enumerate(sel):
            if p.kind == "joint":
                if p.element not in names:
                    raise InputError(f"placement parameter {p.name}: no joint {p.element!r}")
                j = names.index(p.element)
                if j == chain.output_joint_id:
                    raise InputError(f"placement parameter {p.name}: the output joint's placement "
                                     "is the pose itself, not a parameter")
                self._kind[k] = _JT if p.component.startswith("t") else _JR
                self._elem[k] = j
                self._axis[k] = "xyz".index(p.component[1])
            elif p.kind == "offset":
                if p.element not in chain.spec.actuated_joints:
                    raise InputError(f"placement parameter {p.name}: {p.element!r} is not an "
                                     f"actuated joint ({', '.join(chain.spec.actuated_joints)})")
                self._kind[k] = _OFF
                self._elem[k] = chain.spec.actuated_joints.index(p.element)
            else:
                if p.element not in closures:
                    raise InputError(f"placement parameter {p.name}: no closure {p.element!r}; "
                                     f"closures: {', '.join(closures)}")
                c = closures.index(p.element)
                rot = p.component.startswith("r")
                if rot and chain.spec.closures[c].type != "weld":
                    raise InputError(f"placement parameter {p.name}: a point closure's anchor "
                                     "has no orientation (only a weld's has)")
                self._kind[k] = _AR if rot else _AT
                self._elem[k] = c
                self._axis[k] = "xyz".index(p.component[-1])
                self._side[k] = p.side
        if len({p.name for p in sel}) != P:
            raise InputError("placement parameters: the same component is selected twice")
        self._params = tuple(
            Parameter(p.name, p.unit, p.kind, f"{p.kind} perturbation {p.name}") for p in sel)
        self._n_place = P
        if estimate_gains:
            self._params += tuple(
                Parameter(f"{name}.gain", gain_unit, "gain",
                          f"transmission of actuated joint {name} (joint value per reading)")
                for name in chain.spec.actuated_joints)
        self._cache: tuple[bytes, ClosedChainModel] | None = None
        self._structure: dict[str, Any] | None = None
        self._last_configurations: tuple[bytes, Array, list[Array]] | None = None
        self._warm: tuple[bytes, list[Array]] | None = None

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    # --------------------------------------------------------------- perturbation
    def gain_values(self, delta: Array) -> Array:
        """Actuator transmissions for ``delta`` (the nominal ones unless gains are estimated)."""
        if not self.estimate_gains:
            return self.gains
        return self.gains + np.asarray(delta, dtype=float)[self._n_place:]

    def offset_values(self, delta: Array) -> Array:
        """Actuated joint zero offsets for ``delta`` [rad, m]."""
        out = self.offsets.copy()
        d = np.asarray(delta, dtype=float)[: self._n_place]
        off = self._kind == _OFF
        np.add.at(out, self._elem[off], d[off])
        return out

    def joint_values(self, delta: Array, readings: Array) -> Array:
        """Actuated joint values (N, k) for readings (N, k) under ``delta``."""
        return np.atleast_2d(readings) * self.gain_values(delta) + self.offset_values(delta)

    def perturbed_chain(self, delta: Array) -> ClosedChainModel:
        """The mechanism with ``delta`` applied to its placements and anchors."""
        delta = np.asarray(delta, dtype=float)[: self._n_place]
        key = delta.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        geometric = delta * (self._kind != _OFF)
        if not np.any(geometric):
            chain = self.chain
        else:
            # Per element: translation t and rotation vector r; jMi <- (R0 exp([r]x), t0 + t).
            moves: dict[tuple[int, int, int], list[np.ndarray]] = {}
            for k, d in enumerate(geometric):
                if d == 0.0:
                    continue
                kind, e, ax = self._kind[k], int(self._elem[k]), self._axis[k]
                key = (0 if kind in (_JT, _JR) else 1, e, int(self._side[k]))
                t, r = moves.setdefault(key, [np.zeros(3), np.zeros(3)])
                (t if kind in (_JT, _AT) else r)[ax] += d
            joints: dict[int, pin.SE3] = {}
            anchors: dict[tuple[int, int], pin.SE3] = {}
            for (which, e, side), (t, r) in moves.items():
                M = pin.SE3(self.chain.model.jointPlacements[e]) if which == 0 else \
                    self.chain.anchor_placement(e, side)
                M = pin.SE3(M.rotation @ pin.exp3(r), M.translation + t)
                if which == 0:
                    joints[e] = M
                else:
                    anchors[(e, side)] = M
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
        joint_values = self.joint_values(delta, readings)
        rkey = np.ascontiguousarray(joint_values.shape).tobytes() + np.ascontiguousarray(
            readings, dtype=float).tobytes()
        warm = self._warm[1] if self._warm is not None and self._warm[0] == rkey else None
        for n, s in enumerate(joint_values):
            # From home first: the forward kinematics is defined as the assembly reached
            # from home (a start near a far pose can converge on another branch); the
            # initial guess, then the last solution at these readings, only if that fails.
            sol = chain.forward(s, None, tol=self.fk_tol)
            for guess in (None if initial is None else initial[n], None if warm is None
                          else warm[n]):
                if sol.converged:
                    break
                if guess is not None:
                    sol = chain.forward(s, guess, tol=self.fk_tol)
            if not sol.converged:
                bad.append(n + 1)
            qs.append(sol.q)
        if bad:
            raise ConvergenceError(f"placement model: closed-chain forward kinematics did not "
                                   f"converge for rows {bad[:10]}", rows=bad)
        self._warm = (rkey, qs)
        return qs

    @staticmethod
    def output_pose(chain: ClosedChainModel, q: Array) -> Array:
        oM = chain.output_placement(q)
        return np.concatenate([oM.translation, pin.rpy.matrixToRpy(oM.rotation)])

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        chain = self.perturbed_chain(delta)
        init_q = None
        if initial is not None and chain.has_floating_output:
            # Initial guesses as poses: start from home with the output joint moved there.
            init_q = []
            for pose in np.atleast_2d(initial):
                q0 = chain.home_configuration()
                oM = pin.SE3(pin.rpy.rpyToMatrix(pose[3:]), pose[:3].copy())
                init_q.append(chain.set_output(q0, oM))
        qs = self.configurations(delta, readings, initial=init_q)
        out = np.array([self.output_pose(chain, q) for q in qs]).reshape(-1, 6)
        # An identification asks for the Jacobian at exactly these poses next: keep the
        # assembled configurations so that it need not solve the closures again.
        self._last_configurations = (_key(delta, readings), out.copy(), qs)
        return out

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        chain = self.perturbed_chain(delta)
        readings = np.atleast_2d(np.asarray(readings, dtype=float))
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        last = self._last_configurations
        if last is not None and last[0] == _key(delta, readings) and np.array_equal(last[1], poses):
            qs = last[2]  # the configurations predict() assembled at these very poses
        else:
            PlacementModel.predict(self, delta, readings, initial=poses)  # the per-pose path
            qs = self._last_configurations[2]  # type: ignore[index]
        gains = readings if self.estimate_gains else None
        axes = self.rotation_axes(delta)
        return np.array([self.jacobian_at(chain, q, None if gains is None else gains[n], axes)
                         for n, q in enumerate(qs)]).reshape(len(qs), 6, self.n_params)

    def actuation_sensitivity(self, chain: ClosedChainModel, q: Array) -> Array:
        """(6, n_act) measured-frame pose change per unit actuated-joint value, by the
        implicit function theorem on the closures."""
        J, Jf = self._kinematic_jacobians(chain, q)
        act, pas = chain.idx_v_actuated, chain.passive_v_forward
        out = Jf[:, act].copy()
        if J.shape[0] and len(pas):
            dv = -np.linalg.lstsq(J[:, pas], J[:, act], rcond=1e-10)[0]
            out += Jf[:, pas] @ dv
        return out

    def _kinematic_jacobians(self, chain: ClosedChainModel, q: Array) -> tuple[Array, Array]:
        """Closure Jacobian (m, nv) and the measured frame's Jacobian (6, nv), world axes."""
        _, Jc = chain.closure_jacobian(q)  # runs forward kinematics, calc of every closure
        f = chain.measured_frame_id
        pin.updateFramePlacement(chain.model, chain.data, f)
        Jf = pin.getFrameJacobian(chain.model, chain.data, f, _LWA)
        return Jc, Jf

    # --------------------------------------------------------------- structure
    def structure(self) -> dict[str, Any]:
        """Which parameters move which closure frames and the measured frame (structure
        only, computed once from the tree's supports)."""
        if self._structure is not None:
            return self._structure
        chain = self.chain
        model = chain.model
        supports = [set(model.supports[j]) for j in range(model.njoints)]
        cms = chain.constraint_models
        f_joint = model.frames[chain.measured_frame_id].parentJoint
        # Closure entries: (param, closure, side, sign).
        ck, cc, cs = [], [], []
        mk = []
        for k in range(self._n_place):
            kind, e = int(self._kind[k]), int(self._elem[k])
            if kind == _OFF:
                continue
            if kind in (_AT, _AR):
                ck.append(k)
                cc.append(e)
                cs.append(int(self._side[k]))
                continue
            for c, cm in enumerate(cms):
                in1, in2 = e in supports[cm.joint1_id], e in supports[cm.joint2_id]
                if in1 == in2:
                    continue  # moves both frames alike (or neither): the closure holds
                ck.append(k)
                cc.append(c)
                cs.append(2 if in2 else 1)
            if e in supports[f_joint]:
                mk.append(k)
        ck_a, cc_a, cs_a = (np.array(x, dtype=np.int64) for x in (ck, cc, cs))
        mk_a = np.array(mk, dtype=np.int64)
        # Rows of each closure among the kept equations.
        row_c, row_comp = [], []
        for c, rows in enumerate(chain.closure_rows):
            row_c += [c] * len(rows)
            row_comp += list(rows)
        ref_joint = np.zeros(self._n_place, dtype=np.int64)
        for k in range(self._n_place):
            kind, e = int(self._kind[k]), int(self._elem[k])
            if kind in (_JT, _JR):
                ref_joint[k] = int(model.parents[e])
            elif kind in (_AT, _AR):
                cm = cms[e]
                ref_joint[k] = cm.joint1_id if self._side[k] == 1 else cm.joint2_id
        weld = np.array([c.type == "weld" for c in chain.spec.closures], dtype=bool)
        off = np.nonzero(self._kind == _OFF)[0]
        self._structure = {
            "ck": ck_a, "cc": cc_a, "cs": cs_a, "sign": np.where(cs_a == 2, 1.0, -1.0),
            "mk": mk_a, "row_c": np.array(row_c, dtype=np.int64),
            "row_comp": np.array(row_comp, dtype=np.int64), "ref": ref_joint,
            "needed": np.unique(ref_joint), "weld": weld, "off": off,
            "off_act": self._elem[off],
        }
        return self._structure

    def rotation_axes(self, delta: Array | None) -> Array:
        """(P, 3): for each rotation parameter, the axis (in the rotated frame's own axes)
        about which a change of it turns the frame: ``Jr(r) e`` with ``Jr`` the right Jacobian
        of ``exp`` at the element's rotation vector ``r`` (``e`` at nominal)."""
        P = self._n_place
        axes = np.zeros((P, 3))
        axes[np.arange(P), self._axis] = 1.0
        if delta is None:
            return axes
        d = np.asarray(delta, dtype=float)[:P]
        rot = np.nonzero(((self._kind == _JR) | (self._kind == _AR)) & (d != 0))[0]
        if not rot.size:
            return axes
        vecs: dict[tuple[int, int, int], np.ndarray] = {}
        for k in np.nonzero((self._kind == _JR) | (self._kind == _AR))[0]:
            key = (int(self._kind[k]), int(self._elem[k]), int(self._side[k]))
            vecs.setdefault(key, np.zeros(3))[self._axis[k]] += d[k]
        for k in np.nonzero((self._kind == _JR) | (self._kind == _AR))[0]:
            r = vecs[(int(self._kind[k]), int(self._elem[k]), int(self._side[k]))]
            if np.any(r):
                axes[k] = pin.Jexp3(r)[:, self._axis[k]]
        return axes

    def _twists(self, chain: ClosedChainModel, ks: NDArray[np.int64], sides: NDArray[np.int64] | None,
                closures: NDArray[np.int64] | None, axes_local: Array | None = None
                ) -> tuple[Array, Array, Array]:
        """``(w, u, o)`` per parameter ``ks``: a point ``x`` moves by ``u + w x (x - o)``."""
        S = self.structure()
        oMi = chain.data.oMi
        kinds, axes = self._kind[ks], self._axis[ks]
        n = len(ks)
        w = np.zeros((n, 3))
        u = np.zeros((n, 3))
        o = np.zeros((n, 3))
        for i, k in enumerate(ks):
            kind, ax = kinds[i], axes[i]
            ref = oMi[int(S["ref"][k])]
            if kind == _JT:
                u[i] = ref.rotation[:, ax]
            elif kind == _JR:
                jp = chain.model.jointPlacements[int(self._elem[k])]
                a = jp.rotation[:, ax] if axes_local is None else jp.rotation @ axes_local[k]
                w[i] = ref.rotation @ a
                o[i] = ref.rotation @ jp.translation + ref.translation
            elif kind == _AT:
                u[i] = ref.rotation[:, ax]
            else:  # anchor rotation: about the anchor frame's own axes, at its origin
                cd = chain.constraint_datas[int(self._elem[k])]
                M = cd.oMc1 if self._side[k] == 1 else cd.oMc2
                w[i] = M.rotation[:, ax] if axes_local is None else M.rotation @ axes_local[k]
                o[i] = M.translation
        return w, u, o

    def jacobian_at(self, chain: ClosedChainModel, q: Array, readings: Array | None = None,
                    axes: Array | None = None) -> Array:
        """(6, P) measured-frame pose error per parameter at an assembled configuration ``q``
        (``readings``: this pose's readings, for the gain columns; ``axes``: the rotation
        parameters' axes, :meth:`rotation_axes` of the current correction)."""
        Jc, Jf = self._kinematic_jacobians(chain, q)
        S = self.structure()
        P = self.n_params
        n_c = len(chain.constraint_models)
        act, pas = chain.idx_v_actuated, chain.passive_v_forward
        # How each parameter moves the actuated joints (offsets, gains).
        dact = np.zeros((chain.n_actuated, P))
        dact[S["off_act"], S["off"]] = 1.0
        if self.estimate_gains:
            r = np.zeros(chain.n_actuated) if readings is None else np.asarray(readings, float)
            dact[np.arange(chain.n_actuated), self._n_place + np.arange(chain.n_actuated)] = r
        J = Jf[:, act] @ dact
        mk = S["mk"]
        if mk.size:
            w, u, o = self._twists(chain, mk, None, None, axes)
            xf = chain.data.oMf[chain.measured_frame_id].translation
            J[:3, mk] += (u + _cross(w, xf[None] - o)).T
            J[3:, mk] += w.T
        if n_c and len(pas):
            dc = np.zeros((n_c, 6, P))
            ck = S["ck"]
            if ck.size:
                cc, cs = S["cc"], S["cs"]
                w, u, o = self._twists(chain, ck, cs, cc, axes)
                X = np.empty((n_c, 2, 3))
                R1 = np.empty((n_c, 3, 3))
                for c, cd in enumerate(chain.constraint_datas):
                    X[c, 0] = cd.oMc1.translation
                    X[c, 1] = cd.oMc2.translation
                    R1[c] = cd.oMc1.rotation
                sign = S["sign"][:, None]
                x1, x2 = X[cc, 0], X[cc, 1]
                weld = S["weld"][cc]
                # Point: c = R1^T (x2 - x1); a side-k motion moves x_k by u + w x (x_k - o),
                # and turning frame 1 adds (x2 - x1) x w. Weld: the relative twist in frame 1
                # (its translation taken at x1), then d log6 (exact off the closure, too).
                at = np.where(weld[:, None] | (sign < 0), x1, x2)
                dx = sign * (u + _cross(w, at - o))
                dx += np.where((~weld[:, None]) & (sign < 0), _cross(x2 - x1, w), 0.0)
                R1t = np.swapaxes(R1[cc], 1, 2)
                dc[cc, :3, ck] = np.einsum("eij,ej->ei", R1t, dx)
                dc[cc, 3:, ck] = np.einsum("eij,ej->ei", R1t, sign * w)
                for c in np.nonzero(S["weld"])[0]:
                    dc[c] = weld_correction(chain.constraint_datas[c].c1Mc2) @ dc[c]
            rhs = dc[S["row_c"], S["row_comp"]] + Jc[:, act] @ dact
            Jp = Jc[:, pas]
            dv = None
            if Jp.shape[0] == Jp.shape[1]:
                _, _, sol, info = _dgesv(Jp, rhs)  # LAPACK LU directly: no numpy.linalg overhead
                if info == 0 and np.all(np.isfinite(sol)):
                    dv = -sol
            if dv is None:
                dv = -np.linalg.lstsq(Jp, rhs, rcond=1e-10)[0]
            J += Jf[:, pas] @ dv
        return J

    # --------------------------------------------------------------- batched
    def batched_jacobian(self, ev: Any, q: Any, delta: Array, readings: Array) -> Array:
        """:meth:`jacobian_at` for a whole batch (N, 6, P): ``ev`` is the
        :class:`~pincal.model.batched.BatchedChain` of :meth:`perturbed_chain` (``delta``) and
        ``q`` its assembled configurations at ``readings``."""
        S = self.structure()
        P = self.n_params
        n = len(q)
        R, t = q.R, q.t
        axes = self.rotation_axes(delta)
        act, pas = ev.act_v, ev.pas_v
        k_act = np.arange(ev.chain.n_actuated)
        Jf = ev.measured_jacobian(q)
        J = np.zeros((n, 6, P))
        # How a unit of an actuated joint moves the measured frame (closures solved): the
        # offsets' columns, and the gains' (times the readings).
        M_act = Jf[:, :, act]

        def twists(ks: NDArray[np.int64], closures: NDArray[np.int64] | None,
                   sides: NDArray[np.int64] | None) -> tuple[Array, Array, Array]:
            kinds, ax = self._kind[ks], self._axis[ks]
            ref = S["ref"][ks]
            Rr, tr = np.moveaxis(R[ref], 0, 1), np.moveaxis(t[ref], 0, 1)  # (N, K, ...)
            w = np.zeros((n, len(ks), 3))
            u = np.zeros((n, len(ks), 3))
            o = np.zeros((n, len(ks), 3))
            jt = np.nonzero((kinds == _JT) | (kinds == _AT))[0]
            u[:, jt] = np.einsum("nkij,kj->nki", Rr[:, jt], np.eye(3)[ax[jt]])
            jr = np.nonzero(kinds == _JR)[0]
            if jr.size:
                e = self._elem[ks[jr]]
                a_local = np.einsum("kij,kj->ki", ev.place_R[e], axes[ks[jr]])
                w[:, jr] = np.einsum("nkij,kj->nki", Rr[:, jr], a_local)
                o[:, jr] = np.einsum("nkij,kj->nki", Rr[:, jr], ev.place_t[e]) + tr[:, jr]
            ar = np.nonzero(kinds == _AR)[0]
            if ar.size:
                c = self._elem[ks[ar]]
                side = self._side[ks[ar]]
                pR = np.where((side == 1)[:, None, None], np.array(ev.c_p1R)[c],
                              np.array(ev.c_p2R)[c])
                pt = np.where((side == 1)[:, None], np.array(ev.c_p1t)[c], np.array(ev.c_p2t)[c])
                w[:, ar] = np.einsum("nkij,kj->nki", Rr[:, ar] @ pR, axes[ks[ar]])
                o[:, ar] = np.einsum("nkij,kj->nki", Rr[:, ar], pt) + tr[:, ar]
            return w, u, o

        mk = S["mk"]
        if mk.size:
            w, u, o = twists(mk, None, None)
            _, xf = ev.frame_placement(q)
            J[:, :3, mk] += np.swapaxes(u + np.cross(w, xf[:, None] - o), 1, 2)
            J[:, 3:, mk] += np.swapaxes(w, 1, 2)
        n_c = len(ev.c_j1)
        if n_c and len(pas):
            if ev.all_full_points:
                # World-frame closures x2 - x1 (the same solutions; no frame-1 rotation) and
                # the adjoint: Y = Jf_pas Jc_pas^-1 (6 right-hand sides, not P), then each
                # parameter's closure disturbance enters as -Y dc.
                _, Jc = ev._world_equations(R, t, None)
                R1 = x1 = None
            else:
                _, Jc = ev.closure_equations(R, t)
            Jp = Jc[:, :, pas]
            Jfp = Jf[:, :, pas]
            if Jp.shape[1] == Jp.shape[2]:
                Y = np.swapaxes(np.linalg.solve(np.swapaxes(Jp, 1, 2), np.swapaxes(Jfp, 1, 2)),
                                1, 2)
            else:
                Y = Jfp @ np.linalg.pinv(Jp, rcond=1e-10)
            M_act = M_act - Y @ Jc[:, :, act]
            ck = S["ck"]
            if ck.size:
                cc, cs = S["cc"], S["cs"]
                sign = S["sign"][None, :, None]
                w, u, o = twists(ck, cc, cs)
                R1, x1, _, x2 = ev._anchors(R, t)
                X1, X2 = np.moveaxis(x1[cc], 0, 1), np.moveaxis(x2[cc], 0, 1)
                if ev.all_full_points:
                    # d(x2 - x1): the moved side's point, in world axes (x1 = x2 closed).
                    dcv = sign * (u + np.cross(w, X2 - o))  # (N, E, 3)
                    contrib = np.empty((n, 6, len(ck)))
                    for c in range(n_c):
                        e = np.nonzero(cc == c)[0]
                        if e.size:
                            Yc = Y[:, :, 3 * c:3 * c + 3]  # (N, 6, 3)
                            contrib[:, :, e] = -np.matmul(Yc, np.swapaxes(dcv[:, e], 1, 2))
                else:
                    weld = S["weld"][cc][None, :, None]
                    at = np.where(weld | (sign < 0), X1, X2)
                    dx = sign * (u + np.cross(w, at - o))
                    dx = dx + np.where((~weld) & (sign < 0), np.cross(X2 - X1, w), 0.0)
                    R1t = np.swapaxes(np.moveaxis(R1[cc], 0, 1), 2, 3)
                    full = np.concatenate([np.einsum("neij,nej->nei", R1t, dx),
                                           np.einsum("neij,nej->nei", R1t, sign * w)], axis=2)
                    for c in np.nonzero(S["weld"])[0]:
                        e = np.nonzero(cc == c)[0]
                        for k in range(n):
                            full[k, e] = full[k, e] @ weld_correction(pin.SE3(
                                (R1[c, k].T @ _anchor_R2(ev, R, t, c, k)),
                                R1[c, k].T @ (x2[c, k] - x1[c, k]))).T
                    pos = {(int(c), int(r)): i for i, (c, r) in
                           enumerate(zip(S["row_c"], S["row_comp"]))}
                    contrib = np.zeros((n, 6, len(ck)))
                    for e, c in enumerate(cc):
                        for r in range(6):
                            i = pos.get((int(c), r))
                            if i is not None:
                                contrib[:, :, e] -= Y[:, :, i] * full[:, e, r, None]
                # Entries to parameters (a parameter may disturb several closures): a 0/1
                # matrix product, which BLAS does faster than a scatter-add.
                sel = np.zeros((len(ck), P))
                sel[np.arange(len(ck)), ck] = 1.0
                J += (contrib.reshape(-1, len(ck)) @ sel).reshape(n, 6, P)
        off = S["off"]
        if off.size:
            J[:, :, off] += M_act[:, :, S["off_act"]]
        if self.estimate_gains:
            J[:, :, self._n_place + k_act] += M_act * np.atleast_2d(readings)[:, None, :]
        return J


def _anchor_R2(ev: Any, R: Array, t: Array, c: int, k: int) -> Array:
    """World rotation of closure ``c``'s frame 2 at row ``k`` (for a weld's correction)."""
    return R[ev.c_j2[c], k] @ np.array(ev.c_p2R)[c]
