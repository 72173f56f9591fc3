import numpy as np
import pinocchio as pin
import pytest

from pincal.mechanisms.hexapod.closed_chain import HexapodClosedChain
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error
from tests.conftest import random_poses


@pytest.fixture(scope="module")
def chain(seed_geometry):
    return HexapodClosedChain(seed_geometry)


def test_model_dimensions_and_closures(chain):
    m = chain.chain.model
    assert (m.nq, m.nv) == (25, 24)
    assert len(chain.chain.constraint_models) == 6
    assert all(isinstance(c, pin.PointAnchorConstraintModel) for c in chain.chain.constraint_models)


def test_pinocchio_fk_equals_analytic_fk(seed_geometry, chain, rng):
    poses = random_poses(seed_geometry, 40, rng)
    readings = inverse_kinematics(seed_geometry, poses)
    pin_poses, residual = chain.forward_kinematics(readings)
    analytic = forward_kinematics(seed_geometry, readings).poses
    err = pose_error(pin_poses, analytic)
    np.testing.assert_allclose(err[:, :3], 0.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(err[:, 3:], 0.0, rtol=0, atol=1e-9)
    assert residual.max() < 1e-10


def test_closure_residual_of_fk_solutions_is_below_1e_10(seed_geometry, chain, rng):
    poses = random_poses(seed_geometry, 10, rng)
    readings = inverse_kinematics(seed_geometry, poses)
    for s in readings:
        sol = chain.chain.forward(s)
        assert sol.converged
        # Re-evaluate with Pinocchio's own constraint models.
        assert np.max(np.abs(chain.chain.closure_residual(sol.q))) < 1e-10
        # The prismatic joints hold the readings.
        np.testing.assert_allclose(chain.chain.actuated(sol.q), s, rtol=0, atol=0)


def test_pinocchio_ik_equals_analytic_ik(seed_geometry, chain, rng):
    poses = random_poses(seed_geometry, 20, rng)
    np.testing.assert_allclose(chain.inverse_kinematics(poses), inverse_kinematics(seed_geometry, poses),
                               rtol=0, atol=1e-9)


def test_closure_jacobian_matches_finite_differences(seed_geometry, chain, rng):
    pose = random_poses(seed_geometry, 1, rng)[0]
    q = chain.chain.forward(inverse_kinematics(seed_geometry, pose)[0]).q
    _, J = chain.chain.closure_jacobian(q)
    h = 1e-6
    Jn = np.zeros_like(J)
    for k in range(chain.chain.model.nv):
        dv = np.zeros(chain.chain.model.nv)
        dv[k] = h
        plus = chain.chain.closure_residual(pin.integrate(chain.chain.model, q, dv))
        minus = chain.chain.closure_residual(pin.integrate(chain.chain.model, q, -dv))
        Jn[:, k] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(J, Jn, rtol=0, atol=1e-8)


def test_damped_fallback_recovers_from_a_poor_guess(seed_geometry, chain, rng):
    pose = random_poses(seed_geometry, 1, rng)[0]
    s = inverse_kinematics(seed_geometry, pose)[0]
    q = chain.chain.home_configuration()
    q[chain.chain.idx_q_actuated] = s
    sol = chain.chain.solve_closure(q, chain.chain.passive_v_forward, max_iter=1)
    # One Newton step is not enough; the damped iteration must finish the job.
    assert sol.converged and sol.damped
    np.testing.assert_allclose(pose_error(chain.pose_of(sol.q), pose), 0.0, rtol=0, atol=1e-9)
