"""A mechanism on Pinocchio: a URDF tree, its loop closures, actuated joints and a measured frame.

One description serves closed chains and serial arms alike
(:mod:`pincal.model.closures`): the tree comes from the URDF, the
:class:`~pincal.model.closures.ClosureSpec` adds the loop closures (``point``:
:class:`pinocchio.PointAnchorConstraintModel`, 3 equations; ``weld``:
:class:`pinocchio.FrameAnchorConstraintModel`, 6), which joints are actuated
(any 1-dof joint: revolute, continuous, prismatic) and which frame the
instrument measures. A serial arm has no closures; a hexapod's platform sits on
a floating joint; a Delta's or a five-bar's output is a frame of a leg.

* Forward kinematics: the actuated joints are held, the passive ones solve the
  closures (Newton, least squares when the system is redundant).
* Inverse kinematics: the measured frame is held at a pose; with a floating
  output joint the passive joints solve the closures, otherwise every
  unlocked joint solves the closures and the pose equations together (a
  serial arm: numerical inverse kinematics from a guess, the home by default).

Each closure frame is converted to its parent joint and placement, so
geometric errors can be injected either in the joint placements
(``model.jointPlacements``) or in the closure anchors (the constraint models'
``joint1_placement`` / ``joint2_placement``).

Notation follows Pinocchio: ``oMi`` is the placement of frame ``i`` in the
world (base) frame ``o``; ``q`` a configuration, ``v`` a tangent vector.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv as _dgesv

from pincal.exceptions import ConvergenceError, InputError
from pincal.model.closures import ClosureSpec

__all__ = ["ClosedChainModel", "ClosureSolution", "frames_of", "replace_joints",
           "joint_kind", "weld_correction"]

Array = NDArray[np.float64]
_UJOINT = {"X": pin.JointModelRX, "Y": pin.JointModelRY, "Z": pin.JointModelRZ}


@dataclass(frozen=True)
class ClosureSolution:
    """Result of solving the closure equations."""

    q: Array
    converged: bool
    iterations: int
    residual: float  # largest closure (and pose) error [m, rad]
    damped: bool


def joint_kind(joint: Any) -> str:
    """``"revolute"``, ``"prismatic"`` or ``""`` (not a 1-dof joint pincal can actuate)."""
    name = joint.shortname()
    if joint.nv != 1:
        return ""
    if "Revolute" in name or name.startswith("JointModelR"):
        return "revolute"
    if "Prismatic" in name or name.startswith("JointModelP"):
        return "prismatic"
    return ""


def replace_joints(model: pin.Model, replacements: Mapping[str, str], *,
                   source: str = "<model>") -> tuple[pin.Model, list[str]]:
    """A copy of ``model`` with joints replaced as Gepetto's example-parallel-robots do:
    ``SPHERICAL`` (a ball joint), ``UJOINT_AB`` (revolute about A, then about B; the two
    joints are named ``<name>_A`` and ``<name>_B``) or ``FIXED`` (kept, but held at its
    neutral value). Returns the model and the names of the held joints."""
    names = list(model.names)
    unknown = [n for n in replacements if n not in names]
    if unknown:
        raise InputError(f"joint_types: no joint named {', '.join(unknown)} in the URDF",
                         source=source)
    new = pin.Model()
    new.name = model.name
    held: list[str] = []
    last_of: dict[str, str] = {"universe": "universe"}
    for j in range(1, model.njoints):
        name = names[j]
        parent = new.getJointId(last_of[names[model.parents[j]]])
        place = pin.SE3(model.jointPlacements[j])
        kind = replacements.get(name)
        jm = model.joints[j]
        if kind == "SPHERICAL":
            jid = new.addJoint(parent, pin.JointModelSpherical(), place, name)
            last_of[name] = name
        elif kind is not None and kind.startswith("UJOINT_"):
            a, b = kind[-2], kind[-1]
            first = new.addJoint(parent, _UJOINT[a](), place, f"{name}_{a}")
            new.addJointFrame(first)
            jid = new.addJoint(first, _UJOINT[b](), pin.SE3.Identity(), f"{name}_{b}")
            last_of[name] = f"{name}_{b}"
        else:
            jid = new.addJoint(parent, jm, place, name, model.effortLimit[jm.idx_v:jm.idx_v + jm.nv],
                               model.velocityLimit[jm.idx_v:jm.idx_v + jm.nv],
                               model.lowerPositionLimit[jm.idx_q:jm.idx_q + jm.nq],
                               model.upperPositionLimit[jm.idx_q:jm.idx_q + jm.nq])
            last_of[name] = name
            if kind == "FIXED":
                held.append(name)
        new.appendBodyToJoint(jid, model.inertias[j], pin.SE3.Identity())
    for f in list(model.frames)[1:]:
        pname = names[f.parentJoint]
        parent = new.getJointId(last_of[pname])
        if f.type == pin.FrameType.JOINT and replacements.get(f.name, "").startswith("UJOINT_"):
            kind = replacements[f.name]
            new.addFrame(pin.Frame(f"{f.name}_{kind[-1]}", parent, pin.SE3.Identity(),
                                   pin.FrameType.JOINT), False)
            continue
        if new.existFrame(f.name):
            continue
        new.addFrame(pin.Frame(f.name, parent, pin.SE3(f.placement), f.type), False)
    return new, held


class ClosedChainModel:
    """A Pinocchio model with loop closures, actuated joints and a measured frame.

    Parameters
    ----------
    model:
        The tree model (from a URDF).
    spec:
        Closures, actuated joints, measured frame, home (from the sidecar).
    """

    def __init__(self, model: pin.Model, spec: ClosureSpec, *, source: str = "<model>") -> None:
        held: list[str] = []
        if spec.joint_types:
            model, held = replace_joints(model, spec.joint_types, source=source)
        self.model = model
        self.data = model.createData()
        self.spec = spec
        self.source = source
        names = list(model.names)

        def joint_id(name: str, what: str) -> int:
            if name not in names:
                raise InputError(
                    f"{what}: no joint named {name!r} in the URDF; joints: {', '.join(names[1:])}",
                    source=source,
                )
            return names.index(name)

        self.actuated_joint_ids = [joint_id(n, "actuated_joints") for n in spec.actuated_joints]
        self.actuated_kinds: list[str] = []
        for n, j in zip(spec.actuated_joints, self.actuated_joint_ids):
            kind = joint_kind(model.joints[j])
            if not kind:
                raise InputError(f"actuated joint {n!r} is a {model.joints[j].shortname()}: an "
                                 "actuated joint has one degree of freedom (revolute, continuous "
                                 "or prismatic)", source=source)
            self.actuated_kinds.append(kind)
        self.idx_q_actuated = np.array([model.joints[j].idx_q for j in self.actuated_joint_ids],
                                       dtype=np.int64)
        self.nq_actuated = np.array([model.joints[j].nq for j in self.actuated_joint_ids],
                                    dtype=np.int64)
        self.idx_v_actuated = np.array([model.joints[j].idx_v for j in self.actuated_joint_ids],
                                       dtype=np.int64)
        self.held_joint_ids = [names.index(n) for n in held]
        held_v = [v for j in self.held_joint_ids
                  for v in range(model.joints[j].idx_v, model.joints[j].idx_v + model.joints[j].nv)]
        self.output_joint_id = 0
        self.idx_q_output = np.zeros(0, dtype=np.int64)
        self.idx_v_output = np.zeros(0, dtype=np.int64)
        if spec.output_joint:
            self.output_joint_id = joint_id(spec.output_joint, "output_joint")
            out = model.joints[self.output_joint_id]
            if out.shortname() != "JointModelFreeFlyer":
                raise InputError(
                    f"output_joint {spec.output_joint!r} must be a floating joint, got "
                    f"{out.shortname()}; name the frame the instrument sees as measured_frame "
                    "instead (schema pincal.closures/2)", source=source)
            self.idx_q_output = np.arange(out.idx_q, out.idx_q + out.nq)
            self.idx_v_output = np.arange(out.idx_v, out.idx_v + out.nv)
        frame = spec.output_frame
        if not model.existFrame(frame):
            raise InputError(f"measured_frame: no frame named {frame!r} in the URDF; frames: "
                             f"{', '.join(f.name for f in list(model.frames)[1:][:20])} ...",
                             source=source)
        self.measured_frame_id = model.getFrameId(frame)

        self.constraint_models: list[Any] = []
        self.closure_rows: list[NDArray[np.int64]] = []
        for c in spec.closures:
            f1, f2 = self._frame(c.frame1, c.name), self._frame(c.frame2, c.name)
            if f1.parentJoint == f2.parentJoint:
                raise InputError(f"closure {c.name!r}: {c.frame1} and {c.frame2} are on the same "
                                 "joint; a closure joins two different bodies", source=source)
            cls = pin.PointAnchorConstraintModel if c.type == "point" else \
                pin.FrameAnchorConstraintModel
            cm = cls(model, f1.parentJoint, pin.SE3(f1.placement), f2.parentJoint,
                     pin.SE3(f2.placement))
            cm.name = c.name
            self.constraint_models.append(cm)
            self.closure_rows.append(np.array(c.rows, dtype=np.int64))
        self.constraint_datas = [cm.createData() for cm in self.constraint_models]
        self.n_constraints = int(sum(len(r) for r in self.closure_rows))

        all_v = np.arange(model.nv)
        self.held_v = np.array(held_v, dtype=np.int64)
        self.passive_v_forward = np.setdiff1d(all_v, np.concatenate([self.idx_v_actuated,
                                                                     self.held_v]))
        self.passive_v_inverse = np.setdiff1d(
            all_v, np.concatenate([self.idx_v_output, self.held_v]))
        self._home_q: Array | None = None

    # ---------------------------------------------------------------- loading
    @classmethod
    def from_xml(cls, urdf_xml: str, spec: ClosureSpec, *, source: str = "<urdf>") -> ClosedChainModel:
        """Build from URDF text and a closure spec (files are read by
        :func:`pincal.io.closures_file.load_closed_chain`, which checks the XML first)."""
        try:
            model = pin.buildModelFromXML(urdf_xml)
        except (RuntimeError, ValueError) as err:
            raise InputError(f"Pinocchio cannot read this URDF: {err}", source=source) from None
        return cls(model, spec, source=source)

    def _frame(self, name: str, closure: str) -> pin.Frame:
        if not self.model.existFrame(name):
            raise InputError(
                f"closure {closure!r}: no frame named {name!r} in the URDF", source=self.source
            )
        return self.model.frames[self.model.getFrameId(name)]

    @property
    def has_floating_output(self) -> bool:
        return self.output_joint_id > 0

    @property
    def n_actuated(self) -> int:
        return len(self.actuated_joint_ids)

    # ------------------------------------------------------------- equations
    def closure_residual(self, q: Array) -> Array:
        """Stacked closure errors at ``q`` [m, rad], each in its frame 1 (the kept rows)."""
        pin.forwardKinematics(self.model, self.data, q)
        out = np.empty(self.n_constraints)
        k = 0
        for cm, cd, rows in zip(self.constraint_models, self.constraint_datas, self.closure_rows):
            cm.calc(self.model, self.data, cd)
            out[k:k + len(rows)] = cd.constraint_position_error[rows]
            k += len(rows)
        return out

    def closure_jacobian(self, q: Array) -> tuple[Array, Array]:
        """``(residual, d residual / dv)`` at ``q``: shapes (m,), (m, nv)."""
        pin.computeJointJacobians(self.model, self.data, q)  # also runs forward kinematics
        res = np.empty(self.n_constraints)
        J = np.empty((self.n_constraints, self.model.nv))
        k = 0
        for cm, cd, rows in zip(self.constraint_models, self.constraint_datas, self.closure_rows):
            cm.calc(self.model, self.data, cd)
            n = len(rows)
            res[k:k + n] = cd.constraint_position_error[rows]
            Jc = cm.jacobian(self.model, self.data, cd)
            if Jc.shape[0] == 6:
                # Pinocchio's weld Jacobian is the relative twist in frame 1; the residual is
                # log6(c1Mc2), whose derivative also needs Jlog6 away from the closure (a
                # weld that keeps only some of its equations is not closed in the others).
                Jc = weld_correction(cd.c1Mc2) @ Jc
            J[k:k + n] = Jc[rows]
            k += n
        return res, J

    def _pose_equations(self, target: pin.SE3, rows: NDArray[np.int64]
                        ) -> Callable[[Array], tuple[Array, Array]]:
        """Closures plus the measured frame's pose error ``log6(target^-1 oMf)`` (body frame)."""
        f = self.measured_frame_id

        def equations(q: Array) -> tuple[Array, Array]:
            r, J = self.closure_jacobian(q)
            pin.updateFramePlacement(self.model, self.data, f)
            err = pin.log6(target.actInv(self.data.oMf[f])).vector
            Jf = pin.getFrameJacobian(self.model, self.data, f, pin.ReferenceFrame.LOCAL)
            if len(rows) == 3:  # position only: the origin's error in the target's axes
                err = target.rotation.T @ (self.data.oMf[f].translation - target.translation)
                Jf = self.data.oMf[f].rotation @ Jf[:3]
                Jf = target.rotation.T @ Jf
                return np.concatenate([r, err]), np.vstack([J, Jf])
            return np.concatenate([r, err[rows]]), np.vstack([J, Jf[rows]])

        return equations

    def solve_closure(
        self,
        q0: Array,
        free_v: NDArray[np.int64],
        *,
        tol: float = 1e-12,
        max_iter: int = 30,
        equations: Callable[[Array], tuple[Array, Array]] | None = None,
    ) -> ClosureSolution:
        """Solve the closure equations (or ``equations``) over the tangent directions ``free_v``.

        Newton steps (least squares, minimum norm, when the system is not square); if
        Newton stalls, a Levenberg-Marquardt iteration from the best point found.
        """
        eq = equations or self.closure_jacobian
        q = np.array(q0, dtype=float)
        best_q, best_r = q.copy(), np.inf
        dv = np.zeros(self.model.nv)
        it = 0
        if len(free_v) == 0 or (equations is None and self.n_constraints == 0):
            r, _ = eq(q)
            err = float(np.abs(r).max()) if r.size else 0.0
            return ClosureSolution(q, err <= tol, 0, err, False)
        for it in range(1, max_iter + 1):
            r, J = eq(q)
            err = float(np.abs(r).max())
            if err < best_r:
                best_q, best_r = q, err  # q is never modified in place: no copy needed
            if err <= tol:
                return ClosureSolution(q, True, it - 1, err, False)
            if err > 10 * best_r and it > 3:
                break  # diverging
            Jf = J[:, free_v]
            step = None
            if Jf.shape[0] == Jf.shape[1]:
                # A square system (forward kinematics): LAPACK's LU directly, ~10x cheaper
                # than the SVD of lstsq and without numpy.linalg's per-call overhead.
                _, _, sol, info = _dgesv(Jf, -r)
                if info == 0 and math.isfinite(float(sol @ sol)):
                    step = sol
            if step is None:
                step, *_ = np.linalg.lstsq(Jf, -r, rcond=1e-10)
            n = math.sqrt(float(step @ step))
            if n > 0.5:
                step *= 0.5 / n
            dv[free_v] = step
            q = pin.integrate(self.model, q, dv)
        # Damped fallback.
        q, lam = np.array(best_q, dtype=float), 1e-3
        r, J = eq(q)
        cost = float(r @ r)
        k = 0
        for k in range(1, 200):
            Jf = J[:, free_v]
            A = Jf.T @ Jf + lam * np.eye(len(free_v))
            step = np.linalg.solve(A, -Jf.T @ r)
            dv = np.zeros(self.model.nv)
            dv[free_v] = step
            q_try = pin.integrate(self.model, q, dv)
            r_try, J_try = eq(q_try)
            c_try = float(r_try @ r_try)
            if c_try < cost:
                q, r, J, cost = q_try, r_try, J_try, c_try
                lam = max(lam / 10, 1e-12)
                if np.max(np.abs(r)) <= tol:
                    return ClosureSolution(q, True, it + k, float(np.max(np.abs(r))), True)
            else:
                lam *= 10
                if lam > 1e8:
                    break
        return ClosureSolution(q, False, it + k, float(np.max(np.abs(r))), True)

    # ------------------------------------------------------------ joint values
    def set_actuated(self, q: Array, values: Array) -> Array:
        """A copy of ``q`` with the actuated joints at ``values`` [rad, m] (continuous joints
        stored as cos, sin)."""
        q = np.array(q, dtype=float)
        values = np.asarray(values, dtype=float)
        if values.shape != (self.n_actuated,):
            raise InputError(f"{values.size} actuated joint values for {self.n_actuated} "
                             f"actuated joints ({', '.join(self.spec.actuated_joints)})",
                             source=self.source)
        if np.all(self.nq_actuated == 1):
            q[self.idx_q_actuated] = values
            return q
        for i, nq, v in zip(self.idx_q_actuated, self.nq_actuated, values):
            if nq == 1:
                q[i] = v
            else:
                q[i], q[i + 1] = math.cos(v), math.sin(v)
        return q

    def actuated(self, q: Array) -> Array:
        """Actuated joint values of ``q`` [rad, m]."""
        q = np.asarray(q)
        if np.all(self.nq_actuated == 1):
            return q[self.idx_q_actuated].copy()
        return np.array([q[i] if nq == 1 else math.atan2(q[i + 1], q[i])
                         for i, nq in zip(self.idx_q_actuated, self.nq_actuated)])

    # ------------------------------------------------------------ kinematics
    def output_placement(self, q: Array) -> pin.SE3:
        """``oMf``: the measured frame's placement in the base frame."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(pin.updateFramePlacement(self.model, self.data, self.measured_frame_id))

    def set_output(self, q: Array, oM_output: pin.SE3) -> Array:
        """A copy of ``q`` with the floating output joint set so that the measured frame is
        at ``oM_output`` (mechanisms with a floating output joint only)."""
        if not self.has_floating_output:
            raise InputError("set_output: the mechanism has no floating output joint",
                             source=self.source)
        q = np.array(q, dtype=float)
        f = self.model.frames[self.measured_frame_id]
        oMjoint = oM_output * f.placement.inverse()
        # The free joint's configuration is its motion after its own placement in its
        # parent (a URDF origin of the platform joint: the 6-RUS's and 6-PUS's home height),
        # and its parent's placement at q (the universe for a platform of a closed chain).
        jid = self.output_joint_id
        parent = self.model.parents[jid]
        oMparent = pin.SE3.Identity()
        if parent > 0:
            data = self.model.createData()
            pin.forwardKinematics(self.model, data, q)
            oMparent = data.oMi[parent]
        jMq = (oMparent * self.model.jointPlacements[jid]).inverse() * oMjoint
        q[self.idx_q_output] = pin.SE3ToXYZQUAT(jMq)
        return q

    def home_configuration(self) -> Array:
        """An assembled configuration at the sidecar's home (joint space, or the floating
        output's pose; without a home, the actuated joints at their neutral values)."""
        if self._home_q is None:
            q0 = pin.neutral(self.model)
            if self.spec.home_joints is not None:
                sol = self.forward(np.array(self.spec.home_joints), q0)
                what = "home joint values"
            elif self.spec.home_output_xyz is not None:
                oM = pin.SE3(
                    pin.rpy.rpyToMatrix(np.array(self.spec.home_output_rpy or (0.0, 0.0, 0.0))),
                    np.array(self.spec.home_output_xyz),
                )
                sol = self.inverse(oM, q0)
                what = "home output pose"
            else:
                sol = self.forward(self.actuated(q0), q0)
                what = "neutral configuration (the sidecar gives no home)"
            if not sol.converged:
                raise InputError(f"the mechanism does not assemble at its {what}: closure "
                                 f"residual {sol.residual:.3g} after {sol.iterations} iterations",
                                 source=self.source)
            self._home_q = sol.q
        return self._home_q.copy()

    def home_actuated(self) -> Array:
        """The actuated joints' values at home [rad, m]."""
        return self.actuated(self.home_configuration())

    def forward(self, actuated: Array, q_guess: Array | None = None, **kw: Any) -> ClosureSolution:
        """Assemble the mechanism for given actuated joint values (forward kinematics)."""
        q = self.home_configuration() if q_guess is None else np.array(q_guess, dtype=float)
        q = self.set_actuated(q, actuated)
        return self.solve_closure(q, self.passive_v_forward, **kw)

    def inverse(self, oM_output: pin.SE3, q_guess: Array | None = None, *,
                position_only: bool = False, **kw: Any) -> ClosureSolution:
        """Assemble the mechanism with the measured frame at ``oM_output`` (inverse kinematics;
        ``position_only``: only the frame's origin is held)."""
        q = self.home_configuration() if q_guess is None else np.array(q_guess, dtype=float)
        if self.has_floating_output and not position_only and \
                len(self.passive_v_inverse) == self.n_constraints:
            # The output's pose fixes the legs' ends: the closures alone, square.
            q = self.set_output(q, oM_output)
            return self.solve_closure(q, self.passive_v_inverse, **kw)
        # Fewer actuators than the output's 6 dof (a Delta), or no floating output: the
        # closures and the pose together, every joint free, from an assembled start.
        rows = np.arange(3) if position_only else np.arange(6)
        return self.solve_closure(q, np.setdiff1d(np.arange(self.model.nv), self.held_v),
                                  equations=self._pose_equations(oM_output, rows), **kw)

    def forward_batch(
        self, actuated: Array, *, warm_start: bool = False, raise_on_failure: bool = True, **kw: Any
    ) -> list[ClosureSolution]:
        """:meth:`forward` for each row of ``actuated`` (from home, or warm-started)."""
        sols: list[ClosureSolution] = []
        q = None
        for row in np.atleast_2d(actuated):
            s = self.forward(row, q if warm_start else None, **kw)
            sols.append(s)
            q = s.q if s.converged else None
        if raise_on_failure:
            bad = [i + 1 for i, s in enumerate(sols) if not s.converged]
            if bad:
                raise ConvergenceError(
                    f"closed-chain forward kinematics did not converge for rows {bad[:10]} "
                    f"(closure residuals {[f'{sols[i - 1].residual:.3g} m' for i in bad[:10]]})",
                    rows=bad,
                )
        return sols

    # ------------------------------------------------------------ placements
    def anchor_placement(self, closure: int, side: int) -> pin.SE3:
        """Placement of a closure's anchor in its joint frame (side 1 or 2)."""
        cm = self.constraint_models[closure]
        return pin.SE3(cm.joint1_placement if side == 1 else cm.joint2_placement)

    def with_placements(
        self,
        joint_placements: Mapping[int, pin.SE3] | None = None,
        anchor_placements: Mapping[tuple[int, int], pin.SE3] | None = None,
    ) -> ClosedChainModel:
        """A copy whose joint placements / closure anchors are replaced.

        ``joint_placements`` maps joint ids to new ``jMi`` (placement of the
        joint in its parent joint's frame); ``anchor_placements`` maps
        ``(closure index, side)`` to new anchor placements in that side's
        joint frame. The copy's closures keep their own anchors.
        """
        model = pin.Model(self.model)
        for j, M in (joint_placements or {}).items():
            model.jointPlacements[j] = pin.SE3(M)
        new = ClosedChainModel.__new__(ClosedChainModel)
        # Copy the structure, not what was derived from the geometry (cached evaluators).
        new.__dict__.update({k: v for k, v in self.__dict__.items() if not k.startswith("_")})
        new.model = model
        new.data = model.createData()
        new.constraint_models = []
        for k, cm in enumerate(self.constraint_models):
            p1 = (anchor_placements or {}).get((k, 1), cm.joint1_placement)
            p2 = (anchor_placements or {}).get((k, 2), cm.joint2_placement)
            c = type(cm)(model, cm.joint1_id, pin.SE3(p1), cm.joint2_id, pin.SE3(p2))
            c.name = cm.name
            new.constraint_models.append(c)
        new.constraint_datas = [c.createData() for c in new.constraint_models]
        new._home_q = None if self._home_q is None else self._home_q.copy()
        return new

    def describe(self) -> dict[str, Any]:
        return {
            "nq": self.model.nq,
            "nv": self.model.nv,
            "closures": len(self.constraint_models),
            "closure_equations": self.n_constraints,
            "actuated": list(self.spec.actuated_joints),
            "output_joint": self.spec.output_joint,
            "measured_frame": self.spec.output_frame,
            "passive_dof": len(self.passive_v_forward),
        }


def weld_correction(c1Mc2: pin.SE3) -> Array:
    """``d log6(c1Mc2) / d(relative twist in frame 1)``: ``Jlog6(M) Ad(M^-1)`` (the
    identity when the weld is closed)."""
    M = pin.SE3(c1Mc2)
    return pin.Jlog6(M) @ M.toActionMatrixInverse()


def frames_of(model: pin.Model, names: Sequence[str]) -> list[pin.Frame]:
    return [model.frames[model.getFrameId(n)] for n in names]
