import numpy as np
import pytest

from pincal.calibration import Calibration
from pincal.io.measurement_file import read_measurements, write_measurements
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error
from tests.conftest import random_poses


@pytest.fixture()
def meas_file(seed_geometry, tmp_path, rng):
    actual = load_error_set("table5").actual(seed_geometry)
    poses = random_poses(seed_geometry, 32, rng)
    s = inverse_kinematics(seed_geometry, poses)
    path = tmp_path / "meas.csv"
    write_measurements(path, Measurements(s, forward_kinematics(actual, s).poses))
    return path, actual


@pytest.mark.parametrize("method", ["linf", "ls", "l1"])
def test_calibrate_writes_a_loadable_geometry_and_report(meas_file, tmp_path, run_cli, method,
                                                          seed_geometry, rng):
    path, actual = meas_file
    out = tmp_path / f"cal-{method}"
    code, stdout, stderr = run_cli("calibrate", "seed-hexapod", path, "--method", method, "-o", out)
    assert code == 0, stderr
    assert "42 of 42" in stdout and "max position [mm]" in stdout
    cal = load_geometry(out / "calibrated.yaml")
    assert cal.equals(actual, atol=1e-9)
    assert cal.metadata["calibration"]["method"] == method
    record = Calibration.read(out)
    assert record.rank == 42 and record.method == method
    assert record.provenance["inputs"]["measurements"]["sha256"] == record.measurements.checksum
    assert len(record.measurements.checksum) == 64
    assert record.after.position_max < 1e-9  # m
    assert record.calibrated.equals(cal, atol=1e-12)  # the yaml and the record agree
    # The calibrated file is used by the other commands: ik with it compensates.
    poses = random_poses(seed_geometry, 5, rng)
    np.testing.assert_allclose(
        pose_error(forward_kinematics(actual, inverse_kinematics(cal, poses)).poses, poses), 0.0,
        rtol=0, atol=1e-9)


def test_calibrate_seed60_reports_what_it_wrote_and_why(meas_file, tmp_path, run_cli):
    path, _ = meas_file
    code, stdout, stderr = run_cli("calibrate", "seed-hexapod", path, "--model", "seed60",
                                   "-o", tmp_path / "s60")
    assert code == 0, stderr
    assert "36 of 60" in stdout and "fit of the linear model" in stdout
    # Table 5 errors: the geometry of its δl, δa, δb makes the robot worse; none is written.
    assert "no calibrated.yaml: the geometry of the identified δl, δa, δb" in stdout
    assert not (tmp_path / "s60" / "calibrated.yaml").exists()
    record = Calibration.read(tmp_path / "s60")
    assert record.calibrated is None and record.after_model == "linear model"
    assert "du3_y" in record.notes["left_out"]


def test_calibrate_options_and_errors(meas_file, tmp_path, run_cli):
    path, _ = meas_file
    out = tmp_path / "c"
    assert run_cli("calibrate", "seed-hexapod", path, "-o", out, "--rot-weight", "1400mm",
                   "--axis-weights", "1,1,1,1,1,0.5", "--solver", "highs")[0] == 0
    record = Calibration.read(out / "calibrated.yaml")
    assert record.rot_weight == pytest.approx(1.4)
    assert record.weights[5] == pytest.approx(0.7)
    assert record.options["solver"] == "highs" and record.options["axis_weights"][5] == 0.5
    code, _, err = run_cli("calibrate", "seed-hexapod", path, "-o", out)
    assert code == 2 and "--force" in err
    code, _, err = run_cli("calibrate", "seed-hexapod", path, "-o", out, "--force", "--rot-weight", "-1")
    assert code == 2 and "--rot-weight" in err
    code, _, err = run_cli("calibrate", "seed-hexapod", path, "-o", out, "--force",
                           "--unknown-frames", "camera")
    assert code == 2 and "instrument, target" in err
    (tmp_path / "bad.csv").write_text("s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm,x_mm,y_mm\n0,0,0,0,0,0,1,2\n")
    code, _, err = run_cli("calibrate", "seed-hexapod", tmp_path / "bad.csv", "-o", out, "--force")
    assert code == 3 and "position columns incomplete: missing z_<unit>" in err


def test_measurement_file_round_trip(meas_file):
    path, _ = meas_file
    m = read_measurements(path)
    assert len(m) == 32 and m.ids[0] == "row 1" and not m.position_only


@pytest.mark.parametrize("instrument", ["points", "pose"])
def test_simulate_then_calibrate_recovers_the_robot(instrument, tmp_path, run_cli, seed_geometry):
    """plan -> perturb -> simulate (noise-free) -> calibrate: the actual robot comes back."""
    assert run_cli("plan", "seed-hexapod", "--poses", "20", "--design", "random", "--seed", "5",
                   "-o", tmp_path / "poses.csv")[0] == 0
    assert run_cli("perturb", "seed-hexapod", "--errors", "table2", "-o", tmp_path / "actual.yaml")[0] == 0
    code, out, err = run_cli("simulate", "seed-hexapod", tmp_path / "actual.yaml", tmp_path / "poses.csv",
                             "--instrument", instrument, "-o", tmp_path / "meas.csv")
    assert code == 0, err
    assert f"({instrument}, noise 0.0 mm)" in out
    code, _, err = run_cli("calibrate", "seed-hexapod", tmp_path / "meas.csv", "--method", "linf",
                           "-o", tmp_path / "cal")
    assert code == 0, err
    actual = load_geometry(tmp_path / "actual.yaml")
    assert load_geometry(tmp_path / "cal" / "calibrated.yaml").equals(actual, atol=1e-9)


def test_simulated_pose_instrument_noise_has_the_stated_size(tmp_path, run_cli, seed_geometry):
    run_cli("plan", "seed-hexapod", "--poses", "400", "--design", "random", "--seed", "6",
            "-o", tmp_path / "poses.csv")
    code, _, err = run_cli("simulate", "seed-hexapod", "seed-hexapod", tmp_path / "poses.csv",
                           "--instrument", "pose", "--noise-mm", "0.05", "--noise-distribution", "uniform",
                           "--seed", "1", "-o", tmp_path / "meas.csv")
    assert code == 0, err
    m = read_measurements(tmp_path / "meas.csv")
    err6 = pose_error(m.poses, forward_kinematics(seed_geometry, m.readings).poses)
    bound = 0.05e-3 * np.sqrt(3)  # uniform on +-sqrt(3) sigma
    assert np.abs(err6[:, :3]).max() <= bound * (1 + 1e-6)
    assert np.abs(err6[:, :3]).max() > 0.9 * bound
    np.testing.assert_allclose(err6[:, :3].std(), 0.05e-3, rtol=0.1)
    radius = seed_geometry.characteristic_length()
    np.testing.assert_allclose(err6[:, 3:].std(), 0.05e-3 / radius, rtol=0.1)


def test_the_exchange_solver_is_named_for_what_it_is(tmp_path, run_cli):
    import pincal

    robot = pincal.load_geometry("seed-hexapod")
    meas = pincal.simulate(robot, pincal.perturb(robot, errors="table4"),
                           pincal.plan(robot, 40, design="random", seed=2).poses,
                           instrument="pose", noise=1e-6, seed=3)
    pincal.write_measurements(tmp_path / "m.csv", meas, robot)
    code, out, err = run_cli("calibrate", "seed-hexapod", tmp_path / "m.csv", "-o", tmp_path / "c")
    assert code == 0, err
    assert pincal.Calibration.read(tmp_path / "c").solver == "exchange"  # the record keeps the key
    assert "solver exchange (pincal's dual simplex on a working set of rows" in out
