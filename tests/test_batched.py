"""The vectorised evaluator of a mechanism's tree against Pinocchio's own per-pose path."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import pincal
from pincal.design import sample_feasible
from pincal.error_models.placement import PlacementModel
from pincal.mechanisms.urdf.calibration import joint_design_space, make_model
from pincal.mechanisms.urdf.kinematics import batched_evaluator, pinocchio_forward_poses
from pincal.model.batched import BatchedConfigurations
from pincal.rotations import pose_error

NAMES = ["seed-hexapod.urdf", "6-rus", "6-pus", "delta", "five-bar"]


@pytest.mark.parametrize("name", NAMES)
def test_placements_closures_and_jacobians_equal_pinocchio(name):
    """At the same configurations -- off the closure too -- every joint placement, the
    closure residuals and Jacobian and the measured frame's Jacobian agree to 1e-12."""
    robot = pincal.load_geometry(name)
    chain = robot.chain
    model, data = chain.model, chain.data
    ev = batched_evaluator(chain)
    assert ev is not None
    readings = sample_feasible(joint_design_space(robot), 6, np.random.default_rng(1))
    _, qs = pinocchio_forward_poses(chain, robot.joint_values(readings))
    rng = np.random.default_rng(2)
    qs = np.array([pin.normalize(model, q + 0.01 * rng.normal(size=model.nq)) for q in qs])
    values = ev.from_q(qs)
    np.testing.assert_allclose(ev.to_q(values), qs, rtol=0, atol=1e-14)
    R, t = ev.placements(values)
    res, J = ev.closure_equations(R, t)
    Jf = ev.measured_jacobian(BatchedConfigurations(values, R, t, np.ones(6, bool), np.zeros(6)))
    for k, q in enumerate(qs):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        for j in range(model.njoints):
            np.testing.assert_allclose(R[j, k], data.oMi[j].rotation, rtol=0, atol=1e-12)
            np.testing.assert_allclose(t[j, k], data.oMi[j].translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jf[k], pin.getFrameJacobian(
            model, data, chain.measured_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED),
            rtol=0, atol=1e-12)
        r_p, J_p = chain.closure_jacobian(q)
        np.testing.assert_allclose(res[k], r_p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(J[k], J_p, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_forward_kinematics_and_placement_jacobian_equal_the_per_pose_path(name):
    robot = pincal.load_geometry(name)
    readings = sample_feasible(joint_design_space(robot), 8, np.random.default_rng(3))
    ev = batched_evaluator(robot.chain)
    q = ev.forward(robot.joint_values(readings))
    assert q.converged.all() and q.residual.max() <= 1e-12
    P, _ = pinocchio_forward_poses(robot.chain, robot.joint_values(readings))
    # Two Newton solves, each to a closure residual of 1e-12: equal to that over the
    # mechanism's sensitivity.
    np.testing.assert_allclose(pose_error(ev.poses(q), P), 0.0, rtol=0, atol=1e-10)
    em = make_model(robot)
    delta = np.random.default_rng(4).normal(0, 1e-3, em.n_params)
    fast = em.jacobian(delta, readings, em.predict(delta, readings))
    slow = PlacementModel.jacobian(em, delta, readings,
                                   PlacementModel.predict(em, delta, readings))
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)


def test_rows_newton_misses_are_solved_per_pose_and_reported():
    robot = pincal.load_geometry("6-pus")
    ev = batched_evaluator(robot.chain)
    # Home; all carriages 5 m up (the platform follows); carriages 2 m apart (no assembly).
    far = np.array([[0.0] * 6, [5.0] * 6, [1.0, -1.0] * 3])
    q = ev.forward(far, raise_on_failure=False)
    assert q.converged[0] and q.converged[1] and not q.converged[2]
    with pytest.raises(pincal.ConvergenceError, match="rows \\[3"):
        ev.forward(far)


@pytest.mark.parametrize("name", ["6-rus", "6-pus", "delta", "seed-hexapod.urdf"])
def test_the_batch_reaches_the_assembly_pinocchio_reaches(name):
    """Far from home two assemblies can be near: the batch takes Pinocchio's own Newton
    iterates (frame-1 closures, same step limit), so a perturbed robot assembles the same
    way on both paths (a chord first step and world-frame closures did not, on the 6-RUS)."""
    import math

    from pincal.mechanisms.urdf.calibration import random_errors

    robot = pincal.load_geometry(name)
    actual, _ = random_errors(robot, 0.0, np.random.default_rng(0), uniform=(1e-4, 1e-3),
                              uniform_angles=(math.radians(0.1), math.radians(1.0)))
    readings = sample_feasible(joint_design_space(robot), 100, np.random.default_rng(1))
    P, _ = pinocchio_forward_poses(actual.chain, actual.joint_values(readings))
    np.testing.assert_allclose(pose_error(pincal.forward_kinematics(actual, readings), P), 0.0,
                               rtol=0, atol=1e-9)
