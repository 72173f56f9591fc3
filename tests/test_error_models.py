"""Every error model's Jacobian against central finite differences, and model agreement."""

import numpy as np
import pytest

from pincal.error_models.base import finite_difference_jacobian
from pincal.error_models.frames import WithMeasurementFrames
from pincal.error_models.placement import PlacementModel, all_placement_parameters
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.kinematics import inverse_kinematics
from pincal.mechanisms.hexapod.placement import HexapodPlacementModel
from pincal.mechanisms.hexapod.urdf import PHYSICAL_NAME_OF
from pincal.rotations import pose_error, rpy_to_matrix, so3_exp
from tests.conftest import random_poses


def fd_jacobian(model, delta, readings, h=1e-7, initial=None):
    """Central differences of the predicted pose, along the model's own update rule."""
    base = model.predict(delta, readings, initial=initial)
    return finite_difference_jacobian(model, delta, readings, h=h, poses=base), base


@pytest.fixture()
def setup(seed_geometry, rng):
    poses = random_poses(seed_geometry, 4, rng)
    return seed_geometry, inverse_kinematics(seed_geometry, poses), rng


def test_physical_jacobian_matches_finite_differences(setup):
    g, s, rng = setup
    m = PhysicalModel(g)
    delta = rng.normal(0, 1e-3, m.n_params)
    J_fd, poses = fd_jacobian(m, delta, s)
    np.testing.assert_allclose(m.jacobian(delta, s, poses), J_fd, rtol=0, atol=2e-8)


def test_placement_jacobian_matches_finite_differences_on_all_components(setup):
    g, s, rng = setup
    hp = HexapodPlacementModel(g)
    # Every joint placement component (translations and rotations) and every anchor.
    sel = all_placement_parameters(hp.chain)
    sel = [sel[k] for k in sorted(rng.choice(len(sel), 40, replace=False))]
    m = PlacementModel(hp.chain, sel)
    delta = rng.normal(0, 1e-4, m.n_params)
    J_fd, poses = fd_jacobian(m, delta, s[:2])
    np.testing.assert_allclose(m.jacobian(delta, s[:2], poses), J_fd, rtol=0, atol=5e-8)


def test_placement_equals_physical_on_corresponding_parameters(setup):
    g, s, rng = setup
    pm, lm = PhysicalModel(g), HexapodPlacementModel(g)
    d_place = rng.normal(0, 1e-3, lm.n_params)
    idx = pm.index([PHYSICAL_NAME_OF[n] for n in lm.parameter_names])
    d_phys = np.zeros(pm.n_params)
    d_phys[idx] = d_place
    p_phys, p_place = pm.predict(d_phys, s), lm.predict(d_place, s)
    np.testing.assert_allclose(pose_error(p_phys, p_place), 0.0, rtol=0, atol=1e-12)
    J_phys = pm.jacobian(d_phys, s, p_phys)[:, :, idx]
    np.testing.assert_allclose(lm.jacobian(d_place, s, p_place), J_phys, rtol=0, atol=1e-9)
    assert lm.geometry(d_place).equals(pm.geometry(d_phys), atol=1e-15)


def _residual_fd_jacobian(m, delta, s, measured, h=1e-7):
    """Central differences of minus the residuals (the loop's sign convention)."""
    J = np.empty((len(s), 6, m.n_params))
    for j in range(m.n_params):
        e = np.zeros(m.n_params)
        e[j] = h
        plus, _ = m.residuals(m.update(delta, e), s, measured)
        minus, _ = m.residuals(m.update(delta, -e), s, measured)
        J[:, :, j] = -(plus - minus) / (2 * h)
    return J


@pytest.mark.parametrize("sessions", [1, 3])
def test_measurement_frames_jacobian_matches_finite_differences(setup, sessions):
    """The Jacobian of the base-frame residuals, at an exact fit (where the residual
    rotation's own derivative, which multiplies the residual, vanishes)."""
    g, s, rng = setup
    I = np.array([[1.0, -2.0, 0.5, 0.3, -0.2, 1.2]]) + rng.normal(0, 0.3, (sessions, 6))
    m = WithMeasurementFrames(PhysicalModel(g), instrument_T_base=I,
                              output_T_target=[0.05, 0.02, 0.1, 0.2, 0.1, -0.3],
                              session_names=[f"day{k}" for k in range(sessions)],
                              session_index=np.arange(len(s)) % sessions)
    delta = rng.normal(0, 1e-3, m.n_params)
    measured = m.predict(delta, s)
    np.testing.assert_allclose(m.residuals(delta, s, measured)[0], 0.0, rtol=0, atol=1e-12)
    J_fd = _residual_fd_jacobian(m, delta, s, measured)
    np.testing.assert_allclose(m.jacobian(delta, s, measured), J_fd, rtol=0, atol=2e-8)
    # The residuals do not depend on where the instrument stands: moving every session's
    # instrument frame (and what it measured) by a rigid motion leaves them unchanged.
    from pincal.error_models.frames import compose_poses, to_base_frame

    off = m.predict(delta + rng.normal(0, 1e-4, m.n_params), s)
    move = np.array([0.3, -1.0, 2.0, 0.5, -0.4, 2.0])
    m2 = WithMeasurementFrames(PhysicalModel(g), instrument_T_base=compose_poses(
                                   np.broadcast_to(move, I.shape), I),
                               output_T_target=m.output_T_target,
                               session_names=m.session_names, session_index=m.session_index)
    d0 = delta.copy()
    d0[42 : 42 + 6 * sessions] = 0.0  # (an instrument parameter is a perturbation in its frame)
    r1, _ = m.residuals(d0, s, off)
    r2, _ = m2.residuals(d0, s, compose_poses(np.broadcast_to(move, off.shape), off))
    np.testing.assert_allclose(r2, r1, rtol=0, atol=1e-12)
    assert to_base_frame(r1, None) is r1
    assert m.for_rows(np.arange(4)).session_index.tolist() == (np.arange(4) % sessions).tolist()


def test_seed60_jacobian_is_the_least_squares_solution_of_the_vector_chains(setup):
    """Eq. 23 is the derivative of argmin_Ω Σ_i |R a_i + t - b_i - l_i u_i|² (eqs. 3, 7-22)
    with δl, δu, δa, δb as parameters; check it by solving that problem numerically."""
    g, s, rng = setup
    m = Seed60Model(g)
    pose = m.predict(m.zero(), s[:1])[0]
    R0 = rpy_to_matrix(pose[3:])
    v0 = g.a_platform @ R0.T + pose[:3] - g.b_base
    l0 = np.linalg.norm(v0, axis=1)
    u0 = v0 / l0[:, None]

    def chains(omega, p):
        p = p.reshape(6, 10)
        R = so3_exp(omega[3:]) @ R0
        t = pose[:3] + omega[:3]
        a = g.a_platform + p[:, 4:7]
        b = g.b_base + p[:, 7:10]
        u = np.einsum("nij,nj->ni", so3_exp(p[:, 1:4]), u0)
        lu = (l0 + p[:, 0])[:, None] * u
        return (a @ R.T + t - b - lu).ravel()

    def solve(p):
        # Gauss-Newton to the exact stationary point of the 18-equation least squares.
        w = np.zeros(6)
        for _ in range(30):
            F = chains(w, p)
            Jw = np.column_stack([(chains(w + e, p) - chains(w - e, p)) / 2e-7
                                  for e in np.eye(6) * 1e-7])
            dw = np.linalg.lstsq(Jw, -F, rcond=None)[0]
            w = w + dw
            if np.abs(dw).max() < 1e-16:
                break
        return w

    J = m.jacobian(m.zero(), s[:1], pose[None])[0]
    h = 1e-5
    J_fd = np.zeros((6, 60))
    for j in range(60):
        p = np.zeros(60)
        p[j] = h
        plus = solve(p)
        p[j] = -h
        J_fd[:, j] = (plus - solve(p)) / (2 * h)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-8)
    assert np.abs(J).max() > 0.1  # not trivially zero


def test_seed60_rank_is_36_of_60_on_random_pose_sets(seed_geometry, rng):
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.identify.problem import build_problem, row_weights

    for n in (32, 200):
        poses = random_poses(seed_geometry, n, rng)
        s = inverse_kinematics(seed_geometry, poses)
        for model, rank in ((Seed60Model(seed_geometry), 36), (PhysicalModel(seed_geometry), 42)):
            J = model.jacobian(model.zero(), s, poses)
            prob = build_problem(np.zeros((n, 6)), J, weights=row_weights(1.4),
                                 parameter_names=model.parameter_names)
            assert analyse_identifiability(prob.A, model.parameter_names).rank == rank


def test_placement_gains_equal_physical_gains_and_finite_differences(seed_geometry, rng):
    """Actuator gains in the generic placement model (implicit-function-theorem sensitivity
    of the closures to the actuated joints) against the hexapod's physical gain columns."""
    from pincal.mechanisms.hexapod.actuators import WithGains

    g = seed_geometry.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    s = inverse_kinematics(g, random_poses(g, 4, rng))
    pm = WithGains(PhysicalModel(g))
    lm = HexapodPlacementModel(g, estimate_gains=True)
    assert list(lm.parameter_names[-6:]) == list(f"{n}.gain" for n in lm.chain.spec.actuated_joints)
    assert {p.unit for p in lm.parameters[-6:]} == {"m/rev"}
    n_geo = lm.n_params - 6
    d_place = np.concatenate([rng.normal(0, 1e-3, n_geo), rng.normal(0, 2e-5, 6)])
    idx = pm.index([PHYSICAL_NAME_OF[n] for n in lm.parameter_names[:n_geo]] +
                   [f"k_{i}" for i in range(1, 7)])
    d_phys = np.zeros(pm.n_params)
    d_phys[idx] = d_place
    p_phys, p_place = pm.predict(d_phys, s), lm.predict(d_place, s)
    np.testing.assert_allclose(pose_error(p_phys, p_place), 0.0, rtol=0, atol=1e-11)
    J_place = lm.jacobian(d_place, s, p_place)
    np.testing.assert_allclose(J_place, pm.jacobian(d_phys, s, p_phys)[:, :, idx], rtol=0, atol=1e-8)
    J_fd, _ = fd_jacobian(lm, d_place, s[:2], h=1e-8)
    np.testing.assert_allclose(J_place[:2, :, n_geo:], J_fd[:, :, n_geo:], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(lm.geometry(d_place).gains, g.gain_values + d_place[n_geo:],
                               rtol=0, atol=1e-15)
