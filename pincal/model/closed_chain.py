"""A closed-chain mechanism: a URDF tree plus loop closures, on Pinocchio.

URDF describes trees only, so the loops are kept in a *sidecar* YAML next to
the URDF (``<robot>.closures.yaml``, schema ``pincal.closures/1``, read by
:mod:`pincal.io.closures_file` into a :class:`~pincal.model.closures.ClosureSpec`),
in the spirit of the Extended-URDF convention::

    schema: pincal.closures/1
    robot: seed-hexapod
    urdf: seed-hexapod.urdf
    output_joint: platform_joint          # floating joint: the output pose
    actuated_joints: [leg1_prismatic, ...]
    closures:
      - {name: leg1_spherical, type: spherical, frame1: leg1_tip, frame2: platform_anchor1}
    home: {output_xyz: [0, 0, 3.0912], output_rpy: [0, 0, 0]}   # SI: m, rad

A ``spherical`` closure makes the origins of two frames coincide (a 3-D point
constraint, :class:`pinocchio.PointAnchorConstraintModel`). Each closure frame
is converted to its parent joint and placement, so geometric errors can be
injected either in the joint placements (``model.jointPlacements``) or in the
closure anchors (the constraint models' ``joint1_placement`` /
``joint2_placement``).

Notation follows Pinocchio: ``oMi`` is the placement of frame ``i`` in the
world (base) frame ``o``; ``q`` a configuration, ``v`` a tangent vector.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.linalg.lapack import dgesv as _dgesv

from pincal.exceptions import ConvergenceError, InputError
from pincal.model.closures import ClosureSpec

__all__ = ["ClosedChainModel", "ClosureSolution", "frames_of"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ClosureSolution:
    """Result of solving the closure equations."""

    q: Array
    converged: bool
    iterations: int
    residual: float  # largest closure error [m]
    damped: bool


class ClosedChainModel:
    """A Pinocchio model with loop closures, actuated joints and an output joint.

    Parameters
    ----------
    model:
        The tree model (from a URDF).
    spec:
        Closures, actuated joints and output joint (from the sidecar).
    """

    def __init__(self, model: pin.Model, spec: ClosureSpec, *, source: str = "<model>") -> None:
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
        for n, j in zip(spec.actuated_joints, self.actuated_joint_ids):
            if model.joints[j].nq != 1 or model.joints[j].nv != 1:
                raise InputError(f"actuated joint {n!r} must have one degree of freedom",
                                 source=source)
        self.idx_q_actuated = np.array([model.joints[j].idx_q for j in self.actuated_joint_ids])
        self.idx_v_actuated = np.array([model.joints[j].idx_v for j in self.actuated_joint_ids])
        self.output_joint_id = joint_id(spec.output_joint, "output_joint")
        out = model.joints[self.output_joint_id]
        if out.shortname() != "JointModelFreeFlyer":
            raise InputError(
                f"output_joint {spec.output_joint!r} must be a floating joint, got {out.shortname()}",
                source=source,
            )
        self.idx_q_output = np.arange(out.idx_q, out.idx_q + out.nq)
        self.idx_v_output = np.arange(out.idx_v, out.idx_v + out.nv)

        self.constraint_models: list[pin.PointAnchorConstraintModel] = []
        for c in spec.closures:
            f1, f2 = self._frame(c.frame1, c.name), self._frame(c.frame2, c.name)
            cm = pin.PointAnchorConstraintModel(
                model, f1.parentJoint, pin.SE3(f1.placement), f2.parentJoint, pin.SE3(f2.placement)
            )
            cm.name = c.name
            self.constraint_models.append(cm)
        self.constraint_datas = [cm.createData() for cm in self.constraint_models]
        self.n_constraints = 3 * len(self.constraint_models)

        all_v = np.arange(model.nv)
        self.passive_v_forward = np.setdiff1d(all_v, self.idx_v_actuated)
        self.passive_v_inverse = np.setdiff1d(all_v, self.idx_v_output)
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

    # ------------------------------------------------------------- equations
    def closure_residual(self, q: Array) -> Array:
        """Stacked closure errors (3 per closure) at ``q`` [m], each in its frame 1."""
        pin.forwardKinematics(self.model, self.data, q)
        out = np.empty(self.n_constraints)
        for k, (cm, cd) in enumerate(zip(self.constraint_models, self.constraint_datas)):
            cm.calc(self.model, self.data, cd)
            out[3 * k : 3 * k + 3] = cd.constraint_position_error
        return out

    def closure_jacobian(self, q: Array) -> tuple[Array, Array]:
        """``(residual, d residual / dv)`` at ``q``: shapes (3c,), (3c, nv)."""
        pin.computeJointJacobians(self.model, self.data, q)  # also runs forward kinematics
        res = np.empty(self.n_constraints)
        J = np.empty((self.n_constraints, self.model.nv))
        for k, (cm, cd) in enumerate(zip(self.constraint_models, self.constraint_datas)):
            cm.calc(self.model, self.data, cd)
            res[3 * k : 3 * k + 3] = cd.constraint_position_error
            J[3 * k : 3 * k + 3] = cm.jacobian(self.model, self.data, cd)
        return res, J

    def solve_closure(
        self,
        q0: Array,
        free_v: NDArray[np.int64],
        *,
        tol: float = 1e-12,
        max_iter: int = 30,
    ) -> ClosureSolution:
        """Solve the closure equations over the tangent directions ``free_v``.

        Newton steps (least squares when the system is not square); if Newton
        stalls, a Levenberg-Marquardt iteration from the best point found.
        """
        q = np.array(q0, dtype=float)
        best_q, best_r = q.copy(), np.inf
        square = len(free_v) == self.n_constraints
        dv = np.zeros(self.model.nv)
        it = 0
        for it in range(1, max_iter + 1):
            r, J = self.closure_jacobian(q)
            err = float(np.abs(r).max())
            if err < best_r:
                best_q, best_r = q, err  # q is never modified in place: no copy needed
            if err <= tol:
                return ClosureSolution(q, True, it - 1, err, False)
            if err > 10 * best_r and it > 3:
                break  # diverging
            Jf = J[:, free_v]
            step = None
            if square:
                # A square system (forward kinematics): LAPACK's LU directly, ~10x cheaper
                # than the SVD of lstsq and without numpy.linalg's per-call overhead.
                _, _, sol, info = _dgesv(Jf, -r)
                if info == 0 and math.isfinite(float(sol @ sol)):
                    step = sol
            if step is None:
                step, *_ = np.linalg.lstsq(Jf, -r, rcond=None)
            n = math.sqrt(float(step @ step))
            if n > 0.5:
                step *= 0.5 / n
            dv[free_v] = step
            q = pin.integrate(self.model, q, dv)
        # Damped fallback.
        q, lam = np.array(best_q, dtype=float), 1e-3
        r, J = self.closure_jacobian(q)
        cost = float(r @ r)
        for k in range(1, 200):
            Jf = J[:, free_v]
            A = Jf.T @ Jf + lam * np.eye(len(free_v))
            step = np.linalg.solve(A, -Jf.T @ r)
            dv = np.zeros(self.model.nv)
            dv[free_v] = step
            q_try = pin.integrate(self.model, q, dv)
            r_try, J_try = self.closure_jacobian(q_try)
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

    # ------------------------------------------------------------ kinematics
    def output_placement(self, q: Array) -> pin.SE3:
        """``oM_output``: the output joint's placement in the base frame."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMi[self.output_joint_id])

    def set_output(self, q: Array, oM_output: pin.SE3) -> Array:
        """A copy of ``q`` with the output (floating) joint set to ``oM_output``."""
        q = np.array(q, dtype=float)
        q[self.idx_q_output] = pin.SE3ToXYZQUAT(oM_output)
        return q

    def actuated(self, q: Array) -> Array:
        """Actuated joint values of ``q``."""
        return np.asarray(q)[self.idx_q_actuated].copy()

    def home_configuration(self) -> Array:
        """An assembled configuration at the sidecar's home output pose."""
        if self._home_q is None:
            if self.spec.home_output_xyz is None:
                raise InputError("the closure sidecar has no 'home' output pose", source=self.source)
            oM = pin.SE3(
                pin.rpy.rpyToMatrix(np.array(self.spec.home_output_rpy)),
                np.array(self.spec.home_output_xyz),
            )
            sol = self.inverse(oM, pin.neutral(self.model))
            self._home_q = sol.q
        return self._home_q.copy()

    def forward(self, actuated: Array, q_guess: Array | None = None, **kw: Any) -> ClosureSolution:
        """Assemble the mechanism for given actuated joint values (forward kinematics)."""
        q = self.home_configuration() if q_guess is None else np.array(q_guess, dtype=float)
        q[self.idx_q_actuated] = actuated
        return self.solve_closure(q, self.passive_v_forward, **kw)

    def inverse(self, oM_output: pin.SE3, q_guess: Array | None = None, **kw: Any) -> ClosureSolution:
        """Assemble the mechanism for a given output placement (inverse kinematics)."""
        q = self.home_configuration() if q_guess is None else np.array(q_guess, dtype=float)
        q = self.set_output(q, oM_output)
        return self.solve_closure(q, self.passive_v_inverse, **kw)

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
        new.__dict__.update(self.__dict__)
        new.model = model
        new.data = model.createData()
        new.constraint_models = []
        for k, cm in enumerate(self.constraint_models):
            p1 = (anchor_placements or {}).get((k, 1), cm.joint1_placement)
            p2 = (anchor_placements or {}).get((k, 2), cm.joint2_placement)
            c = pin.PointAnchorConstraintModel(model, cm.joint1_id, pin.SE3(p1), cm.joint2_id,
                                               pin.SE3(p2))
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
            "actuated": list(self.spec.actuated_joints),
            "output_joint": self.spec.output_joint,
        }


def frames_of(model: pin.Model, names: Sequence[str]) -> list[pin.Frame]:
    return [model.frames[model.getFrameId(n)] for n in names]
