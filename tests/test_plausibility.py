"""Unit mix-ups are refused before any fit, with their cause named (one test each)."""

from __future__ import annotations

import numpy as np
import pytest

import pincal
from pincal.io.tables import write_table
from pincal.rotations import matrix_to_rpy, rpy_to_matrix, so3_log


@pytest.fixture(scope="module")
def campaign():
    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table4")
    poses = pincal.plan(robot, 30, design="random", seed=3).poses
    return robot, pincal.simulate(robot, actual, poses, instrument="pose", noise=1e-5, seed=4)


def write(path, meas, *, pos_scale=1.0, ang_scale=1.0, read_scale=1.0, pos_unit="mm",
          ang_unit="deg", read_unit="mm", orientation=("roll", "pitch", "yaw"),
          rotation_vector=False):
    """A measurement file whose numbers are ``scale`` times what its headers say."""
    from pincal.units import from_si

    cols: list = [("id", list(meas.ids))]
    cols += [(f"s{k + 1}_{read_unit}", from_si(meas.readings[:, k], read_unit) * read_scale)
             for k in range(6)]
    cols += [(f"{c}_{pos_unit}", from_si(meas.poses[:, k], pos_unit) * pos_scale)
             for k, c in enumerate("xyz")]
    angles = so3_log(rpy_to_matrix(meas.poses[:, 3:])) if rotation_vector else meas.poses[:, 3:]
    cols += [(f"{c}_{ang_unit}", from_si(angles[:, k], ang_unit) * ang_scale)
             for k, c in enumerate(orientation)]
    write_table(path, cols, force=True)
    return path


def refused(robot, path, match, **kw):
    meas = pincal.read_measurements(path, robot)
    with pytest.raises(pincal.InputError, match=match) as err:
        pincal.calibrate(robot, meas, method="ls", **kw)
    assert str(path) in str(err.value)
    return str(err.value)


def test_the_correct_file_is_accepted(campaign, tmp_path):
    robot, meas = campaign
    cal = pincal.calibrate(robot, pincal.read_measurements(write(tmp_path / "ok.csv", meas), robot),
                           method="ls")
    assert cal.after.position_max < 1e-4


def test_metres_under_mm_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "m.csv", meas, pos_scale=1e-3), "factor 1000",
                  unknown_frames=("instrument",))
    assert "x_mm" in msg and "positions" in msg


def test_inches_under_mm_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "in.csv", meas, pos_scale=1 / 25.4),
                  "factor 25.4", unknown_frames=("instrument",))
    assert "inches" in msg


def test_radians_under_deg_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "r.csv", meas, ang_scale=np.pi / 180), "factor 57.3")
    assert "roll_deg" in msg and "radians and degrees" in msg


def test_degrees_under_rad_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "d.csv", meas, ang_unit="rad", ang_scale=180 / np.pi),
                  "orientation columns .roll_rad")
    assert "degrees written as radians (a factor 57.3)" in msg


def test_readings_in_metres_under_mm_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "s.csv", meas, read_scale=1e-3), "factor 1000")
    assert "s1..s6" in msg and "the readings" in msg


def test_revolutions_without_a_gain_are_refused(campaign, tmp_path):
    robot, meas = campaign
    # The actuators report revolutions (5 mm each) but the geometry treats them as mm.
    msg = refused(robot, write(tmp_path / "rev.csv", meas, read_scale=1 / 5.0),
                  "revolutions or encoder counts")
    assert "actuators:" in msg


def test_a_tracker_frame_not_declared_unknown_is_named(campaign, tmp_path):
    robot, meas = campaign
    tracker = np.array([2.0, -1.5, 0.4, 0.1, -0.2, 1.5])
    from pincal.error_models.frames import compose_poses
    from pincal.measurements import Measurements

    seen = Measurements(meas.readings, compose_poses(np.broadcast_to(tracker, meas.poses.shape),
                                                     meas.poses), ids=meas.ids)
    msg = refused(robot, write(tmp_path / "t.csv", seen), "instrument's own frame")
    assert "--unknown-frames instrument" in msg
    # Declared unknown, the same file calibrates.
    cal = pincal.calibrate(robot, pincal.read_measurements(tmp_path / "t.csv", robot),
                           method="ls", unknown_frames=("instrument",))
    assert cal.after.position_max < 1e-4


def test_rx_ry_rz_columns_are_a_rotation_vector(campaign, tmp_path):
    robot, meas = campaign
    path = write(tmp_path / "rv.csv", meas, orientation=("rx", "ry", "rz"), rotation_vector=True)
    read = pincal.read_measurements(path, robot)
    assert not read.position_only and read.units["orientation_format"] == "rotation_vector"
    np.testing.assert_allclose(rpy_to_matrix(read.poses[:, 3:]), rpy_to_matrix(meas.poses[:, 3:]),
                               rtol=0, atol=1e-9)
    assert matrix_to_rpy(rpy_to_matrix(read.poses[:, 3:])).shape == (30, 3)


def test_orientation_columns_pincal_does_not_know_are_an_error(campaign, tmp_path):
    robot, meas = campaign
    path = write(tmp_path / "abc.csv", meas, orientation=("a", "b", "c"))  # KUKA-style A, B, C
    with pytest.raises(pincal.InputError, match="a_deg, b_deg, c_deg: an angle") as err:
        pincal.read_measurements(path, robot)
    assert "roll_<unit>" in str(err.value) and "rx_<unit>" in str(err.value)


def test_readings_far_beyond_the_stroke_name_the_factor(campaign, tmp_path):
    robot, meas = campaign
    path = write(tmp_path / "big.csv", meas, read_unit="m", read_scale=1e3)  # mm under _m
    msg = refused(robot, path, "readings outside the stroke")
    assert "factor 1000" in msg


def test_check_runs_the_same_plausibility_check(campaign, tmp_path, run_cli):
    robot, meas = campaign
    good = write(tmp_path / "ok.csv", meas)
    code, out, err = run_cli("check", good, "--geometry", "seed-hexapod")
    assert code == 0 and "plausible" in out, err
    bad = write(tmp_path / "bad.csv", meas, pos_scale=1e-3)
    code, out, err = run_cli("check", bad, "--geometry", "seed-hexapod", "--unknown-frames",
                             "instrument")
    assert code == 3 and "factor 1000" in err and "internal error" not in err


@pytest.fixture(scope="module")
def bracket():
    """A probe on a bracket 0.3-0.4 m off the platform's origin, measured by a tracker
    somewhere else, on a design that turns more than it moves (±20 mm, ±8°)."""
    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table4")
    rng = np.random.default_rng(0)
    poses = robot.home_pose + np.c_[rng.uniform(-0.02, 0.02, (40, 3)),
                                    rng.uniform(-0.14, 0.14, (40, 3))]
    T = np.array([0.0, 0.3, 0.3, 0.0, 0.0, 0.0])
    I = np.array([1.5, -0.5, 0.3, 0.1, -0.05, 2.0])
    meas = pincal.simulate(robot, actual.replace(output_T_target=T, instrument_T_base=I), poses,
                           instrument="pose", noise=1e-5, seed=2)
    return robot, T, meas


def position_only(meas):
    from dataclasses import replace

    poses = meas.poses.copy()
    poses[:, 3:] = 0.0
    return replace(meas, poses=poses, components=(True,) * 3 + (False,) * 3)


@pytest.mark.parametrize("points", [False, True], ids=["poses", "points"])
@pytest.mark.parametrize("target_known", [True, False])
def test_a_target_far_off_the_platform_origin_is_plausible(bracket, target_known, points):
    from pincal.mechanisms.hexapod.input_checks import check_plausibility

    robot, T, meas = bracket
    meas = position_only(meas) if points else meas
    if target_known:
        check_plausibility(robot.replace(output_T_target=T), meas, unknown_frames=("instrument",))
    else:
        check_plausibility(robot, meas, unknown_frames=("instrument", "target"))


@pytest.mark.parametrize("points", [False, True], ids=["poses", "points"])
@pytest.mark.parametrize("scale, words", [(1e3, "factor 1000"), (1e-3, "factor 1000"),
                                          (25.4, "factor 25.4")])
def test_wrong_position_units_are_refused_with_the_target_unknown(bracket, scale, words, points):
    from dataclasses import replace

    from pincal.mechanisms.hexapod.input_checks import check_plausibility

    robot, _, meas = bracket
    meas = position_only(meas) if points else meas
    poses = meas.poses.copy()
    poses[:, :3] *= scale
    with pytest.raises(pincal.InputError, match=words):
        check_plausibility(robot, replace(meas, poses=poses),
                           unknown_frames=("instrument", "target"))


def test_poses_in_the_instrument_frame_are_refused_when_only_the_target_is_unknown(bracket):
    from pincal.mechanisms.hexapod.input_checks import check_plausibility

    robot, _, meas = bracket  # measured by a tracker 1.6 m away, declared at the base
    with pytest.raises(pincal.InputError, match="instrument's own frame"):
        check_plausibility(robot, meas, unknown_frames=("target",))


def test_a_probe_off_the_platform_not_declared_is_named(bracket):
    from pincal.mechanisms.hexapod.input_checks import check_plausibility

    robot, _, meas = bracket  # the target 0.42 m off the platform's origin, not declared
    with pytest.raises(pincal.InputError, match="--unknown-frames target"):
        check_plausibility(robot, meas, unknown_frames=("instrument",))


def test_degrees_under_rad_rotation_vector_headers_name_degrees(campaign, tmp_path):
    robot, meas = campaign
    msg = refused(robot, write(tmp_path / "rv.csv", meas, orientation=("rx", "ry", "rz"),
                               rotation_vector=True, ang_unit="rad", ang_scale=180 / np.pi),
                  "orientation columns .rx_rad")
    assert "degrees written as radians" in msg and "centimetres" not in msg


def test_revolutions_under_a_metre_header_suggest_declaring_the_actuators(campaign, tmp_path):
    robot, meas = campaign
    # Revolutions of a 5 mm lead screw written under s*_m headers.
    msg = refused(robot, write(tmp_path / "rev_m.csv", meas, read_unit="m", read_scale=200.0),
                  "outside the stroke")
    assert "reading_unit: rev" in msg


# ------------------------------------------------------------ orientation conventions
def _with(meas, angles, positions=None):
    """The same measurements with other pose columns: ``angles`` (N, 3) are written to the
    file as they are, whatever convention they follow."""
    from pincal.measurements import Measurements

    poses = np.array(meas.poses, dtype=float)
    poses[:, 3:] = angles
    if positions is not None:
        poses[:, :3] = positions
    return Measurements(meas.readings, poses, ids=meas.ids)


def _euler_file(path, meas, angles):
    return write(path, _with(meas, angles))


@pytest.mark.parametrize("case, words", [
    ("intrinsic", "moving axes"),
    ("reversed", "other order"),
    ("yaw_sign", "opposite sign"),
    ("inverse", "inverse rotations"),
])
def test_orientations_in_another_convention_are_refused_naming_it(campaign, tmp_path, case,
                                                                  words):
    from scipy.spatial.transform import Rotation

    robot, meas = campaign
    R = rpy_to_matrix(meas.poses[:, 3:])
    if case == "intrinsic":
        angles = Rotation.from_matrix(R).as_euler("XYZ")
    elif case == "reversed":
        angles = meas.poses[:, 3:][:, ::-1]
    elif case == "yaw_sign":
        angles = meas.poses[:, 3:] * np.array([1.0, 1.0, -1.0])
    else:
        angles = matrix_to_rpy(np.swapaxes(R, 1, 2))
    msg = refused(robot, _euler_file(tmp_path / f"{case}.csv", meas, angles),
                  "implausible orientations", unknown_frames=("instrument", "target"))
    assert words in msg and "roll_deg" in msg and "Convert the orientations" in msg


def test_roll_pitch_yaw_under_rotation_vector_headers_are_refused(campaign, tmp_path):
    robot, meas = campaign
    path = write(tmp_path / "rv.csv", meas, orientation=("rx", "ry", "rz"))  # rpy values
    msg = refused(robot, path, "implausible orientations", unknown_frames=("instrument",))
    assert "roll, pitch, yaw" in msg and "rx_deg" in msg


def test_quaternions_written_scalar_last_are_refused(campaign, tmp_path):
    from scipy.spatial.transform import Rotation

    from pincal.units import from_si

    robot, meas = campaign
    q = Rotation.from_matrix(rpy_to_matrix(meas.poses[:, 3:])).as_quat()  # x y z w
    cols: list = [("id", list(meas.ids))]
    cols += [(f"s{k + 1}_mm", from_si(meas.readings[:, k], "mm")) for k in range(6)]
    cols += [(f"{c}_mm", from_si(meas.poses[:, k], "mm")) for k, c in enumerate("xyz")]
    cols += [(h, q[:, k]) for k, h in enumerate(("qw", "qx", "qy", "qz"))]  # scalar last
    write_table(tmp_path / "q.csv", cols, force=True)
    msg = refused(robot, tmp_path / "q.csv", "implausible orientations",
                  unknown_frames=("instrument",))
    assert "scalar-last" in msg


def test_a_rotated_tracker_and_orientation_noise_are_not_a_convention_error(campaign, tmp_path):
    # Right conventions leave hundredths of a degree with any frames; 0.5 deg of noise
    # on every rotation leaves ~0.7 deg, and no other convention fits better.
    import warnings

    from pincal.rotations import so3_exp

    robot, meas = campaign
    rng = np.random.default_rng(7)
    R_I = so3_exp(np.array([[0.4, -0.3, 1.9]]))[0]
    noise = so3_exp(rng.normal(scale=np.radians(0.5), size=(len(meas), 3)))
    noisy = _with(meas, matrix_to_rpy(R_I[None] @ noise @ rpy_to_matrix(meas.poses[:, 3:])),
                  meas.poses[:, :3] @ R_I.T + np.array([1.0, -2.0, 0.3]))
    path = write(tmp_path / "noisy.csv", noisy)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = pincal.calibrate(robot, pincal.read_measurements(path, robot), method="ls",
                               unknown_frames=("instrument",), outliers="off")
    assert not [w for w in caught if "convention" in str(w.message)]
    assert cal.after.orientation_max < np.radians(3)


def test_a_calibration_moving_a_joint_implausibly_far_warns_naming_it():
    # A nominal geometry 60 mm wrong at one base joint: the fit recovers it exactly, and
    # says that a correction this large is more likely a wrong nominal, frame or unit.
    import warnings

    robot = pincal.load_geometry("seed-hexapod")
    b = np.array(robot.b_base)
    b[2, 1] += 0.06
    wrong = robot.replace(b_base=b)
    poses = pincal.plan(robot, 40, design="random", seed=3).poses
    meas = pincal.simulate(robot, robot, poses, instrument="pose", noise=0.0, seed=4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = pincal.calibrate(wrong, meas, method="linf")
    msg = [str(w.message) for w in caught if "moved" in str(w.message)]
    assert len(msg) == 1 and "base joint b3 by 60 mm" in msg[0] and "nominal geometry" in msg[0]
    assert any("moved" in w for w in cal.warnings)
    np.testing.assert_allclose(cal.calibrated.b_base, robot.b_base, atol=1e-8)
    # The paper's error tables (up to 3 mm) say nothing.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pincal.calibrate(robot, pincal.simulate(robot, pincal.perturb(robot, errors="table5"),
                                                poses, instrument="pose", noise=0.0, seed=4),
                         method="linf")
    assert not [w for w in caught if "moved" in str(w.message)]


@pytest.mark.parametrize("factor, words", [(1e3, "millimetres written as metres"),
                                           (1e-3, "metres written as millimetres")])
def test_a_geometry_file_in_the_wrong_length_unit_is_refused(tmp_path, factor, words):
    import yaml

    from pincal.presets import __file__ as presets  # noqa: F401  (the folder of the presets)

    src = (__import__("pathlib").Path(presets).parent / "seed-hexapod.yaml").read_text()
    data = yaml.safe_load(src)
    for key in ("platform_joints", "base_joints"):
        data[key] = [[v * factor for v in row] for row in data[key]]
    path = tmp_path / "wrong.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(pincal.InputError, match=words) as err:
        pincal.load_geometry(path)
    assert "wrong.yaml" in str(err.value) and "units.length" in str(err.value)


def test_a_long_list_of_repeated_poses_says_how_many_it_leaves_out(seed_geometry):
    """Twelve repeated pairs: the message lists eight and says four more, so that it does not
    read as complete (nor end in an ellipsis that reads like truncated output)."""
    import warnings

    from pincal.measurements import Measurements
    from pincal.mechanisms.hexapod.input_checks import check_measurements

    poses = pincal.plan(seed_geometry, 12, design="random", seed=8).poses
    meas = pincal.simulate(seed_geometry, seed_geometry, np.vstack([poses, poses]),
                           instrument="pose", seed=9)
    meas = Measurements(meas.readings, meas.poses, ids=[f"P{k:02d}" for k in range(24)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        msgs = check_measurements(seed_geometry, meas)
    dup = next(m for m in msgs if "repeat the same readings" in m)
    assert dup.startswith("24 poses repeat the same readings (P")
    assert dup.count(" = ") == 8 and "; and 4 more group(s) of the same kind)" in dup
    assert "..." not in dup


def test_validate_runs_the_same_plausibility_checks_as_calibrate(campaign, tmp_path):
    # A new user's validation of metres under _mm, scipy's "XYZ" Euler angles or a moved
    # tracker got indicators (3 m, 2 deg, 1.7 m) and exit 0: a confident wrong verdict.
    from scipy.spatial.transform import Rotation

    robot, meas = campaign
    cal = pincal.calibrate(robot, pincal.read_measurements(write(tmp_path / "ok.csv", meas),
                                                           robot), method="ls")
    ok = pincal.validate(cal, pincal.read_measurements(tmp_path / "ok.csv", robot))
    assert ok.after.position_max < 1e-4
    m_file = write(tmp_path / "m.csv", meas, pos_scale=1e-3)
    with pytest.raises(pincal.InputError, match="factor 1000") as err:
        pincal.validate(cal, pincal.read_measurements(m_file, robot))
    assert "m.csv" in str(err.value)
    angles = Rotation.from_matrix(rpy_to_matrix(meas.poses[:, 3:])).as_euler("XYZ")
    e_file = _euler_file(tmp_path / "e.csv", meas, angles)
    with pytest.raises(pincal.InputError, match="moving axes"):
        pincal.validate(cal, pincal.read_measurements(e_file, robot))
    moved = _with(meas, meas.poses[:, 3:], meas.poses[:, :3] + np.array([1.5, 0.0, 0.0]))
    t_file = write(tmp_path / "t.csv", moved)
    with pytest.raises(pincal.InputError, match="--register instrument") as err:
        pincal.validate(cal, pincal.read_measurements(t_file, robot))
    assert "--unknown-frames" not in str(err.value)
    # Registered, the moved tracker is what --register is for: accepted.
    reg = pincal.validate(cal, pincal.read_measurements(t_file, robot), register="instrument")
    assert reg.registered is not None
