"""Accuracy certificates of URDF robots (pincal.mechanisms.urdf.certification).

What is certified: the deployed robot commanded at joint readings q, its pose error
``pose_error(FK(true, q), FK(calibrated, q))``. The round trips perturb a robot on its
identifiable set, simulate measurements with bounded (uniform) noise, calibrate, certify
with the noise's bound, and check the guaranteed bound against that true error at
hundreds of fresh configurations of the joint-space workspace.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pincal
from pincal.design import sample_feasible
from pincal.mechanisms.urdf.calibration import UrdfPlacementModel, joint_design_space, random_errors
from pincal.mechanisms.urdf.certification import certification_problem, true_pose_errors
from tests.optional_robots import needs_erd

GROUPS = {"position": slice(0, 3), "orientation": slice(3, 6)}


def configurations(robot, n, seed):
    return sample_feasible(joint_design_space(robot), n, np.random.default_rng(seed))


def round_trip(name, sigma, n=40, instrument="points", seed=1):
    """(nominal, actual, calibration, bound): uniform noise of standard deviation ``sigma``
    per coordinate, so every coordinate's error is within ``sqrt(3) sigma``."""
    robot = pincal.load_geometry(name)
    actual, _ = random_errors(robot, 3e-4, np.random.default_rng(seed))
    m = pincal.simulate(robot, actual, readings=configurations(robot, n, 2),
                        instrument=instrument, noise=sigma, distribution="uniform", seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the redundant parameters calibrate leaves at nominal
        cal = pincal.calibrate(robot, m, method="linf", outliers="off")
    return robot, actual, cal, np.sqrt(3.0) * sigma * (1 + 1e-9)


def check_above_truth(cert, cal, actual, n=300, pointwise=100, seed=7):
    """The guaranteed bound above the true deployed error at ``n`` fresh configurations (its
    workspace maximum) and at the first ``pointwise`` of them (the bound at each
    configuration, 12 LPs each); returns the ratios bound / true maximum."""
    g = cert.guaranteed
    assert g.status == "certified", g.message
    q = configurations(cal.calibrated, n, seed)
    e = np.abs(true_pose_errors(cal.calibrated, actual, q))
    ratios = {}
    for group, cols in GROUPS.items():
        worst = float(e[:, cols].max())
        assert worst > 0
        assert g.bound(group) >= worst
        ratios[group] = g.bound(group) / worst
    assert np.all(g.pointwise(q[:pointwise]) >= e[:pointwise])  # every component
    return ratios


@needs_erd
def test_ur5_round_trip_guaranteed_above_the_true_error_statistical_finite():
    robot, actual, cal, eps = round_trip("ur5", 2e-7)
    cert = pincal.certify(cal, eps, instrument="points", samples=200, map_resolution=0)
    ratios = check_above_truth(cert, cal, actual)
    # Not absurdly loose either: the bound is within a factor 10 of the truth here (measured
    # about 3.2 for position and 4.6 for orientation).
    assert max(ratios.values()) < 10
    g, s = cert.guaranteed, cert.statistical
    assert g.identifiable == (26, 42, 16) and g.rank == 26
    assert g.search["remainder"] == "Hessian estimate at sampled poses, doubled"
    assert "no branch and bound" in g.search["guarantee"]
    assert not any(gb.proven for gb in g.groups.values())
    assert "joint space" in g.search["workspace"]
    assert any("Hessian estimate" in a for a in g.to_dict()["assumptions"])
    assert len(g.groups["position"].worst_pose) == 6  # a configuration: six joint readings
    assert s.status == "certified"
    assert all(np.isfinite(s.bound(k)) and s.bound(k) > 0 for k in GROUPS)
    # The record keeps what was certified and how.
    back = type(cert).from_dict(cert.to_dict())
    assert back.guaranteed.assumptions == g.assumptions
    assert back.guaranteed.bound("position") == pytest.approx(g.bound("position"), rel=1e-12)


@pytest.mark.slow  # about 20 s: 48 parameters, 1 500 LPs and Hessians by 96 perturbed models
def test_delta_round_trip_guaranteed_above_the_true_error():
    """A closed chain (3 actuated joints, 6 closures): the consistent set is wide along
    weakly determined combinations (motor offsets against the parallelograms' joints), so
    the Hessian-estimate remainder needs an accurate instrument here (50 nm); at 2 um the
    certificate refuses (status nonlinear) rather than under-bounding."""
    _, actual, cal, eps = round_trip("delta", 5e-8)
    cert = pincal.certify(cal, eps, instrument="points", samples=100, map_resolution=0,
                          confidence=None)
    check_above_truth(cert, cal, actual, pointwise=30)
    g = cert.guaranteed
    assert g.identifiable[0] == cal.rank and g.identifiable[1] == len(cal.parameters)
    assert g.search["structured_poses"] == 8 + 6 + 1  # corners, faces, centre of a 3-D box


def test_directions_are_the_pose_error_of_a_deviation_at_fixed_readings():
    """The problem's directions against the pose error a small parameter deviation makes at
    fixed joint readings (the certificate's definition), to first order; its Hessians
    against the second-order term (exact for the position; the orientation's rotation
    vector differs from the integrated twist by at most ~1/2 theta^2, which the
    certificate adds)."""
    robot, _, cal, _ = round_trip("delta", 1e-6, n=20)
    p = certification_problem(cal.calibrated, cal.fit_measurements, nominal=robot,
                              rot_weight=cal.rot_weight,
                              base_parameters=[q.name for q in cal.parameters if q.identifiable])
    em = UrdfPlacementModel(cal.calibrated)
    index = [em.parameter_names.index(n) for n in p.parameter_names]
    z = np.random.default_rng(4).normal(size=len(index)) * 1e-5
    q = configurations(cal.calibrated, 5, 9)
    C = p.directions(q)
    H = p.direction_hessians(q)
    delta = np.zeros(em.n_params)
    delta[index] = z
    e = true_pose_errors(cal.calibrated, em.geometry(delta), q)
    lin = C @ z
    quad = lin + 0.5 * np.einsum("nijk,j,k->ni", H, z, z)
    first, second = np.abs(e - lin), np.abs(e - quad)
    assert np.max(np.abs(lin)) > 1e-4  # a real deviation ...
    assert np.max(first) < 1e-2 * np.max(np.abs(lin))  # ... linear to first order
    assert np.max(second[:, :3]) < 0.02 * np.max(first[:, :3])  # second order: the Hessian
    theta = np.linalg.norm(e[:, 3:], axis=1)
    assert np.all(second[:, 3:] <= 0.5 * theta[:, None] ** 2 + 0.02 * np.max(first[:, 3:]))


def test_missing_directions_are_unbounded_not_hidden():
    """Measurements at configurations that cannot see every structural direction (the
    five-bar measured in one joint's motion only): the certificate reports UNBOUNDED."""
    robot = pincal.load_geometry("five-bar")
    actual, _ = random_errors(robot, 3e-4, np.random.default_rng(1),
                              components=(True, True, True, False, False, False))
    q = configurations(robot, 12, 2)
    q[:, 1] = q[0, 1]  # the second joint never moves
    m = pincal.simulate(robot, actual, readings=q, instrument="position", noise=1e-6,
                        distribution="uniform", seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = pincal.calibrate(robot, m, method="ls", outliers="off")
    cert = pincal.certify(cal, 4e-6, instrument="position", samples=100, map_resolution=0)
    g = cert.guaranteed
    assert g.status in ("unbounded", "partial")
    assert not np.isfinite(g.bound("position"))
    assert g.identifiable[0] < g.n_parameters  # the structural set has more than were measured


@needs_erd
def test_cli_certifies_a_urdf_calibration_folder(tmp_path, capsys):
    """``pincal certify CAL_FOLDER`` on a serial arm's folder: the guaranteed bound above the
    true error, the note that there is no proof, the record read back, maps over the
    first two joints."""
    from pincal.cli import main

    _, actual, cal, eps = round_trip("ur5", 2e-7, n=30)
    folder = tmp_path / "cal"
    cal.write(folder)
    argv = ["certify", str(folder), "--instrument", "points", "--instrument-bound-mm",
            f"{eps * 1e3:.9g}",
            "--samples", "100", "--map-resolution", "3"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "placement model" in out and "no branch and bound for a URDF robot" in out
    assert "workspace: joint space of 'ur5'" in out
    cert = pincal.read_certificate(folder)
    q = configurations(cal.calibrated, 200, 11)
    e = np.abs(true_pose_errors(cal.calibrated, actual, q))
    assert cert.guaranteed.bound("position") >= e[:, :3].max()
    assert cert.guaranteed.bound("orientation") >= e[:, 3:].max()
    assert "no branch and bound" in cert.guaranteed.search["guarantee"]
    maps = cert.guaranteed.maps
    assert list(maps) == ["shoulder_pan_joint_shoulder_lift_joint_position_worst",
                          "shoulder_pan_joint_shoulder_lift_joint_orientation_worst"]
    m = maps["shoulder_pan_joint_shoulder_lift_joint_position_worst"]
    assert m["axis_units_si"] == ["rad", "rad"]
    axis = m["axis_values_si"][0]
    np.testing.assert_allclose([axis[0], axis[-1]], joint_design_space(cal.calibrated).bounds[0],
                               rtol=0, atol=1e-12)
    assert len(list(folder.glob("certificate_map_*.png"))) == 2
