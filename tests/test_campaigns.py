"""Calibration of campaigns that look like real ones: gains, frames, outliers, noise."""

import numpy as np
import pytest

from pincal.error_models.frames import compose_poses
from pincal.exceptions import PincalWarning
from pincal.instruments import PoseInstrument
from pincal.io.measurement_file import read_measurements
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error, rpy_to_matrix
from pincal.validation import validate_robot as validate
from tests.conftest import random_poses

INSTRUMENT = np.array([2.0, -1.5, 0.4, np.radians(20), np.radians(-15), np.radians(90)])
TARGET = np.array([0.05, -0.03, 0.06, np.radians(2), np.radians(-3), np.radians(40)])


def rev_geometry(seed_geometry):
    """The preset with motor-revolution readings: 5 mm per revolution, +-180 rev stroke."""
    return seed_geometry.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))


def campaign(nominal, rng, n=80, noise=1e-4, outlier_rows=(), outlier_size=5e-3, gain_error=0.03,
             instrument=INSTRUMENT, target=TARGET):
    actual = load_error_set("table4").actual(nominal)
    actual = actual.replace(gains=nominal.gain_values * (1 + gain_error * rng.choice([-1, 1], 6)
                                                           * rng.uniform(0.33, 1.0, 6)))
    poses = random_poses(nominal, n, rng)
    s = inverse_kinematics(nominal, poses)
    true = forward_kinematics(actual, s).poses
    seen = compose_poses(compose_poses(np.broadcast_to(instrument, true.shape), true),
                         np.broadcast_to(target, true.shape))
    measured = PoseInstrument(noise, nominal.characteristic_length()).measure(seen, rng).poses
    for r in outlier_rows:
        measured[r, :3] += outlier_size * rng.normal(size=3) / np.sqrt(3) * 3
    ids = tuple(f"P{k + 1:03d}" for k in range(n))
    return actual, Measurements(s, measured, ids=ids)


def validation_error(result, nominal, check):
    v = validate(result.calibrated, nominal, check)
    return v.after.position_rms, v.after.position_max


@pytest.mark.parametrize("noise", [1e-4, 1e-3])
def test_realistic_campaign_reaches_the_oracle_within_1_5x(seed_geometry, noise):
    rng = np.random.default_rng(91)
    nominal = rev_geometry(seed_geometry)
    outliers = (7, 41)  # 2 of 80 poses, 2.5 %
    actual, meas = campaign(nominal, rng, noise=noise, outlier_rows=outliers,
                            outlier_size=max(20 * noise, 5e-3))
    _, check = campaign(nominal, np.random.default_rng(92), n=40, noise=noise)
    # Same robot for the validation set: re-simulate its poses on `actual`.
    s = check.readings
    true = forward_kinematics(actual, s).poses
    seen = compose_poses(compose_poses(np.broadcast_to(INSTRUMENT, true.shape), true),
                         np.broadcast_to(TARGET, true.shape))
    check = Measurements(s, seen, ids=check.ids)

    with pytest.warns(PincalWarning, match=r"outlying pose\(s\)"):
        ours = calibrate_hexapod(nominal, meas, method="ls", gains=True,
                                 unknown_frames=("instrument", "target"), outliers="exclude")
    flagged = set(ours.notes["outliers"]["ids"])
    assert {"P008", "P042"} <= flagged  # the gross errors are named
    assert len(flagged) <= 4  # and hardly any good pose is

    # The oracle: the true parameter structure, started from the true frames, the true
    # outliers removed.
    keep = np.ones(len(meas), dtype=bool)
    keep[list(outliers)] = False
    oracle_nominal = nominal.replace(instrument_T_base=INSTRUMENT, output_T_target=TARGET)
    oracle = calibrate_hexapod(oracle_nominal, meas.subset(keep), method="ls", gains=True,
                               unknown_frames=("instrument", "target"), outliers="off")
    rms, mx = validation_error(ours, nominal, check)
    rms_o, mx_o = validation_error(oracle, nominal, check)
    assert rms <= 1.5 * rms_o and mx <= 1.5 * mx_o
    # Gains were recovered; the frames up to the rigid motions the joints absorb (a few mm).
    np.testing.assert_allclose(ours.calibrated.gains, actual.gains, rtol=0, atol=20 * noise / 180)
    if noise <= 1e-4:
        I = ours.calibrated.instrument_T_base
        assert np.degrees(np.abs(pose_error(I, INSTRUMENT)[3:])).max() < 0.2
        assert np.abs(ours.calibrated.output_T_target[:3] - TARGET[:3]).max() < 3e-3


def test_pose_and_leg_formulations_agree_on_noise_free_data(seed_geometry):
    rng = np.random.default_rng(5)
    nominal = rev_geometry(seed_geometry)
    actual, meas = campaign(nominal, rng, n=50, noise=0.0)
    kw = dict(method="ls", gains=True, unknown_frames=("instrument", "target"), outliers="off")
    pose = calibrate_hexapod(nominal, meas, residual="pose", **kw)
    leg = calibrate_hexapod(nominal, meas, residual="leg", **kw)
    assert leg.notes["residual"] == "leg" and pose.notes["residual"] == "pose"
    # Both predict every instrument reading exactly (at fresh readings too) ...
    fresh = inverse_kinematics(nominal, random_poses(nominal, 100, rng))
    true = forward_kinematics(actual, fresh).poses
    seen = compose_poses(compose_poses(np.broadcast_to(INSTRUMENT, true.shape), true),
                         np.broadcast_to(TARGET, true.shape))

    def predicted(res, s):
        g = res.calibrated
        P = forward_kinematics(g, s).poses
        return compose_poses(compose_poses(np.broadcast_to(g.instrument_T_base, P.shape), P),
                             np.broadcast_to(g.output_T_target, P.shape))

    for res in (pose, leg):
        np.testing.assert_allclose(pose_error(predicted(res, fresh), seen), 0.0, rtol=0, atol=1e-9)
    # ... and, in the same canonical frames, they are the same robot to 1e-9 m.
    assert pose.calibrated.equals(leg.calibrated, atol=1e-9)
    np.testing.assert_allclose(pose_error(pose.calibrated.instrument_T_base,
                                          leg.calibrated.instrument_T_base), 0.0, rtol=0, atol=1e-9)


@pytest.mark.parametrize("method", ["linf", "l1"])
def test_leg_space_with_every_method(seed_geometry, method):
    rng = np.random.default_rng(6)
    actual, meas = campaign(seed_geometry, rng, n=40, noise=0.0, gain_error=0.0,
                            instrument=np.zeros(6), target=np.zeros(6))
    res = calibrate_hexapod(seed_geometry, meas, method=method, residual="leg", outliers="off")
    assert res.calibrated.equals(actual, atol=1e-9)
    assert res.notes["leg_residuals"]["after_max_mm"] < 1e-6


def test_large_frame_offsets_converge_from_the_closed_form_start(seed_geometry):
    rng = np.random.default_rng(7)
    inst = np.array([-3.0, 2.0, 1.0, np.radians(-60), np.radians(30), np.radians(170)])
    targ = np.array([0.08, 0.02, -0.05, 0.0, np.radians(10), np.radians(-90)])
    actual, meas = campaign(seed_geometry, rng, n=40, noise=0.0, gain_error=0.0,
                            instrument=inst, target=targ)
    res = calibrate_hexapod(seed_geometry, meas, unknown_frames=("instrument", "target"),
                            outliers="off")
    assert res.converged and res.after.position_max < 1e-9 and res.after.orientation_max < 1e-9
    # Up to the rigid motion the base joints absorb (their own errors, ~0.1 mm here).
    e = pose_error(res.calibrated.instrument_T_base, inst)
    assert np.abs(e[:3]).max() < 2e-3 and np.abs(e[3:]).max() < 1e-3
    assert "gauge" in res.notes


def test_gains_trade_off_with_offsets_when_a_leg_never_moves(seed_geometry):
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.identify.problem import build_problem, row_weights
    from pincal.mechanisms.hexapod.calibration import make_model

    g = rev_geometry(seed_geometry)
    # Poses that keep leg 1's reading at zero: find them by projecting random poses.
    poses = random_poses(g, 60, np.random.default_rng(8))
    m = make_model(g, "physical", gains=True)
    s = inverse_kinematics(g, poses)
    s[:, 0] = 0.0  # pretend leg 1 never moved
    J = m.jacobian(m.zero(), s, forward_kinematics(g, s).poses)
    prob = build_problem(np.zeros((60, 6)), J, weights=row_weights(1.4), parameter_names=m.parameter_names)
    ident = analyse_identifiability(prob.A, m.parameter_names)
    assert "k_1" in ident.dropped
    assert "no effect" in ident.relation_text("k_1")


def test_quaternion_and_revolution_files(seed_geometry, tmp_path):
    g = rev_geometry(seed_geometry)
    poses = random_poses(g, 5, np.random.default_rng(9))
    s = inverse_kinematics(g, poses)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rpy_to_matrix(poses[:, 3:])).as_quat()  # scalar last: x, y, z, w
    lines = ["id,qx,qy,qz,qw,x_mm,y_mm,z_mm," + ",".join(f"s{i}_rev" for i in range(1, 7))]
    for k in range(5):
        vals = [f"A{k}"] + [repr(float(v)) for v in q[k]] + [repr(float(v) * 1e3) for v in poses[k, :3]] + \
               [repr(float(v)) for v in s[k]]
        lines.append(",".join(vals))
    (tmp_path / "m.csv").write_text("\n".join(lines) + "\n")
    m = read_measurements(tmp_path / "m.csv", geometry=g)
    np.testing.assert_allclose(pose_error(m.poses, poses), 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.readings, s, rtol=0, atol=0)
    # Readings in mm where the geometry reads revolutions: refused, naming the expected unit.
    (tmp_path / "bad.csv").write_text("\n".join(lines).replace("_rev", "_mm") + "\n")
    from pincal.exceptions import InputError

    with pytest.raises(InputError, match=r"unknown reading unit 'mm'; valid: rev"):
        read_measurements(tmp_path / "bad.csv", geometry=g)
    # A quaternion that is not unit length names its row.
    bad = lines[:]
    bad[3] = bad[3].replace(bad[3].split(",")[1], "0.9", 1)
    (tmp_path / "q.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(InputError, match=r"row 3: quaternion .* has norm"):
        read_measurements(tmp_path / "q.csv", geometry=g)


def test_rotation_matrix_columns(seed_geometry, tmp_path):
    poses = random_poses(seed_geometry, 3, np.random.default_rng(10))
    s = inverse_kinematics(seed_geometry, poses)
    R = rpy_to_matrix(poses[:, 3:])
    head = ["x_m", "y_m", "z_m"] + [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)] + \
           [f"s{i}_m" for i in range(1, 7)]
    rows = [",".join(repr(float(v)) for v in [*poses[k, :3], *R[k].ravel(), *s[k]]) for k in range(3)]
    (tmp_path / "m.csv").write_text(",".join(head) + "\n" + "\n".join(rows) + "\n")
    m = read_measurements(tmp_path / "m.csv")
    np.testing.assert_allclose(pose_error(m.poses, poses), 0.0, rtol=0, atol=1e-12)
    rows[1] = rows[1].replace(repr(float(R[1, 0, 0])), repr(float(R[1, 0, 0]) * 1.01), 1)
    (tmp_path / "b.csv").write_text(",".join(head) + "\n" + "\n".join(rows) + "\n")
    from pincal.exceptions import InputError

    with pytest.raises(InputError, match=r"row 2: r11..r33 is not a rotation matrix"):
        read_measurements(tmp_path / "b.csv")


def _write_quaternion_measurements(path, meas, unit="rev"):
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rpy_to_matrix(meas.poses[:, 3:])).as_quat()  # x, y, z, w
    head = ["id"] + [f"s{i}_{unit}" for i in range(1, 7)] + ["x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz"]
    lines = [",".join(head)]
    for k in range(len(meas)):
        vals = [meas.ids[k]] + [repr(float(v)) for v in meas.readings[k]]
        vals += [repr(float(v) * 1e3) for v in meas.poses[k, :3]]
        vals += [repr(float(q[k, 3])), repr(float(q[k, 0])), repr(float(q[k, 1])), repr(float(q[k, 2]))]
        lines.append(",".join(vals))
    path.write_text("\n".join(lines) + "\n")


def test_cli_campaign_with_revolutions_quaternions_frames_outliers(seed_geometry, tmp_path, run_cli):
    import json

    from pincal.mechanisms.hexapod.geometry_file import load_geometry, write_geometry

    nominal = rev_geometry(seed_geometry)
    write_geometry(tmp_path / "rev.yaml", nominal)
    rng = np.random.default_rng(12)
    actual, meas = campaign(nominal, rng, n=60, noise=1e-4, outlier_rows=(3,), outlier_size=6e-3)
    _write_quaternion_measurements(tmp_path / "meas.csv", meas)
    _, val = campaign(nominal, np.random.default_rng(13), n=20, noise=1e-4)
    true = forward_kinematics(actual, val.readings).poses
    seen = compose_poses(compose_poses(np.broadcast_to(INSTRUMENT, true.shape), true),
                         np.broadcast_to(TARGET, true.shape))
    _write_quaternion_measurements(tmp_path / "val.csv", Measurements(val.readings, seen, ids=val.ids))
    for residual in ("pose", "leg"):
        out = tmp_path / f"cal-{residual}"
        code, text, err = run_cli("calibrate", tmp_path / "rev.yaml", tmp_path / "meas.csv",
                                  "--method", "ls", "--gains", "--unknown-frames", "instrument,target",
                                  "--residual", residual, "--exclude-outliers",
                                  "--validation", tmp_path / "val.csv", "-o", out)
        assert code == 0, err
        assert "P004" in err and "P004" in text  # the outlier is named
        assert f"residuals: {residual} space" in text and "validation at 20 poses" in text
        cal = load_geometry(out / "calibrated.yaml")
        assert cal.reading_unit == "rev" and cal.instrument_T_base is not None
        np.testing.assert_allclose(cal.gains, actual.gains, rtol=0, atol=2e-5)
        v = json.loads((out / "validation.json").read_text())
        assert v["after"]["position"]["maximum"] < 0.5  # mm, against 5+ mm before
        assert v["before"]["position"]["maximum"] > 2 * v["after"]["position"]["maximum"]
    # ik / fk in the instrument frame apply the calibrated frames and gains.
    cal = out / "calibrated.yaml"
    (tmp_path / "s.csv").write_text("s1_rev,s2_rev,s3_rev,s4_rev,s5_rev,s6_rev\n"
                                    + ",".join(repr(float(v)) for v in meas.readings[10]) + "\n")
    code, _, err = run_cli("fk", cal, tmp_path / "s.csv", "-o", tmp_path / "p.csv", "--frame", "instrument",
                           "--units", "m,rad")
    assert code == 0, err
    from pincal.io.tables import ORIENTATION, POSITION, read_table

    t = read_table(tmp_path / "p.csv", required=[POSITION, ORIENTATION])
    got = np.hstack([t.values["position"], t.values["orientation"]])[0]
    assert np.abs(pose_error(got, meas.poses[10])[:3]).max() < 1e-3  # noise 0.1 mm
    code, _, err = run_cli("ik", cal, tmp_path / "p.csv", "-o", tmp_path / "s2.csv", "--frame", "instrument")
    assert code == 0, err
    assert "s1_rev" in (tmp_path / "s2.csv").read_text()
    code, _, err = run_cli("fk", tmp_path / "rev.yaml", tmp_path / "s.csv", "-o", tmp_path / "x.csv",
                           "--frame", "instrument")
    assert code == 2 and "no measurement_frames" in err


def test_placement_model_recovers_gains_noise_free(seed_geometry):
    """--model placement --gains: the generic closed-chain model identifies the gains too."""
    rng = np.random.default_rng(17)
    nominal = rev_geometry(seed_geometry)
    actual, meas = campaign(nominal, rng, n=40, noise=0.0, instrument=np.zeros(6), target=np.zeros(6))
    res = calibrate_hexapod(nominal, meas, model="placement", method="ls", gains=True, outliers="off")
    np.testing.assert_allclose(res.calibrated.gains, actual.gains, rtol=0, atol=1e-12)
    assert np.abs(res.residuals_after).max() < 1e-10


def test_simulation_measures_in_the_actual_robots_frames(seed_geometry):
    """An actual geometry with instrument / target frames is seen through them."""
    from pincal.mechanisms.hexapod.simulate import simulate_measurements

    actual = load_error_set("table2").actual(seed_geometry).replace(
        instrument_T_base=INSTRUMENT, output_T_target=TARGET)
    poses = random_poses(seed_geometry, 10, np.random.default_rng(3))
    sim = simulate_measurements(seed_geometry, actual, poses, PoseInstrument(0.0, 1.0),
                                np.random.default_rng(4))
    expected = compose_poses(compose_poses(np.broadcast_to(INSTRUMENT, poses.shape), sim.true_poses),
                             np.broadcast_to(TARGET, poses.shape))
    np.testing.assert_allclose(pose_error(sim.measurements.poses, expected), 0.0, rtol=0, atol=1e-12)
    # and the robot's own pose, in the base frame, is what forward kinematics says
    np.testing.assert_allclose(pose_error(sim.true_poses, forward_kinematics(actual, sim.readings).poses),
                               0.0, rtol=0, atol=1e-12)


def test_distance_instrument_in_a_rotated_instrument_frame(seed_geometry):
    """The distance solver starts from the commanded pose in the instrument's frame."""
    from pincal.instruments import DistanceInstrument
    from pincal.mechanisms.hexapod.simulate import simulate_measurements

    actual = load_error_set("table2").actual(seed_geometry).replace(
        instrument_T_base=np.array([0.0, 0.0, 0.0, np.pi, 0.0, 0.0]))
    poses = random_poses(seed_geometry, 5, np.random.default_rng(3))
    inst = DistanceInstrument.default(seed_geometry.characteristic_length(),
                                      0.5 * float(seed_geometry.home_pose[2]), 0.0)
    sim = simulate_measurements(seed_geometry, actual, poses, inst, np.random.default_rng(4))
    expected = compose_poses(np.broadcast_to(actual.instrument_T_base, poses.shape), sim.true_poses)
    np.testing.assert_allclose(sim.measurements.poses[:, :3], expected[:, :3], rtol=0, atol=1e-9)
