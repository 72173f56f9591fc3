"""End-to-end tests of `pincal urdf`, `pincal ik`, `pincal fk`."""

import numpy as np
import pytest

from pincal.io.tables import ORIENTATION, POSITION, READINGS, read_table, write_table
from pincal.io.yaml_safe import dump_yaml
from pincal.mechanisms.hexapod.geometry_file import geometry_to_dict
from pincal.rotations import pose_error
from tests.conftest import random_poses


def write_poses(path, poses, lu="mm", au="deg", ids=True):
    from pincal.units import from_si

    cols = [("id", [f"P{i}" for i in range(len(poses))])] if ids else []
    cols += [(f"{c}_{lu}", from_si(poses[:, k], lu)) for k, c in enumerate(POSITION.columns)]
    cols += [(f"{c}_{au}", from_si(poses[:, 3 + k], au)) for k, c in enumerate(ORIENTATION.columns)]
    return write_table(path, cols)


def read_poses(path):
    t = read_table(path, required=[POSITION, ORIENTATION])
    return np.hstack([t.values["position"], t.values["orientation"]]), t


def test_ik_then_fk_reproduces_the_poses(seed_geometry, tmp_path, rng, run_cli):
    poses = random_poses(seed_geometry, 200, rng)
    write_poses(tmp_path / "poses.csv", poses)
    code, out, err = run_cli("ik", "seed-hexapod", tmp_path / "poses.csv", "-o", tmp_path / "s.csv")
    assert code == 0, err
    readings = read_table(tmp_path / "s.csv", required=[READINGS])
    assert readings.units["readings"] == "mm" and readings.passthrough["id"][0] == "P0"
    code, out, err = run_cli("fk", "seed-hexapod", tmp_path / "s.csv", "-o", tmp_path / "back.csv")
    assert code == 0, err
    back, t = read_poses(tmp_path / "back.csv")
    assert t.units == {"position": "mm", "orientation": "deg"}
    assert t.passthrough["id"] == [f"P{i}" for i in range(200)]
    e = pose_error(back, poses)
    np.testing.assert_allclose(e, 0.0, rtol=0, atol=1e-9)


def test_pinocchio_solver_from_the_cli_agrees(seed_geometry, tmp_path, rng, run_cli):
    poses = random_poses(seed_geometry, 5, rng)
    write_poses(tmp_path / "p.csv", poses, "m", "rad")
    assert run_cli("ik", "seed-hexapod", tmp_path / "p.csv", "-o", tmp_path / "s.csv")[0] == 0
    code, _, err = run_cli("fk", "seed-hexapod", tmp_path / "s.csv", "-o", tmp_path / "b.csv",
                           "--solver", "pinocchio", "--units", "m,rad")
    assert code == 0, err
    back, t = read_poses(tmp_path / "b.csv")
    assert t.units == {"position": "m", "orientation": "rad"}
    np.testing.assert_allclose(pose_error(back, poses), 0.0, rtol=0, atol=1e-9)


def test_mm_deg_and_m_rad_geometry_files_give_identical_cli_results(seed_geometry, tmp_path, rng,
                                                                       run_cli):
    (tmp_path / "mm.yaml").write_text(dump_yaml(geometry_to_dict(seed_geometry, units=("mm", "deg"))))
    (tmp_path / "m.yaml").write_text(dump_yaml(geometry_to_dict(seed_geometry, units=("m", "rad"))))
    poses = random_poses(seed_geometry, 30, rng)
    write_poses(tmp_path / "p.csv", poses)
    for g in ("mm", "m"):
        assert run_cli("ik", tmp_path / f"{g}.yaml", tmp_path / "p.csv", "-o", tmp_path / f"s_{g}.csv",
                       "--units", "m,rad")[0] == 0
    a = read_table(tmp_path / "s_mm.csv", required=[READINGS]).values["readings"]
    b = read_table(tmp_path / "s_m.csv", required=[READINGS]).values["readings"]
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


def test_urdf_command_writes_urdf_and_sidecar(tmp_path, run_cli):
    code, out, _ = run_cli("urdf", "seed-hexapod", "-o", tmp_path / "r.urdf")
    assert code == 0
    assert (tmp_path / "r.urdf").exists() and (tmp_path / "r.closures.yaml").exists()
    # Existing outputs are not overwritten silently.
    code, _, err = run_cli("urdf", "seed-hexapod", "-o", tmp_path / "r.urdf")
    assert code == 2 and "--force" in err
    assert run_cli("urdf", "seed-hexapod", "-o", tmp_path / "r.urdf", "--force")[0] == 0


def test_readings_outside_the_stroke_are_refused(tmp_path, run_cli):
    (tmp_path / "s.csv").write_text("s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm\n0,0,0,0,0,0\n0,0,950,0,0,0\n")
    code, _, err = run_cli("fk", "seed-hexapod", tmp_path / "s.csv", "-o", tmp_path / "p.csv")
    assert code == 3
    assert "row 2" in err and "'s3'" in err and "stroke [-900.000, 900.000 mm]" in err
    assert not (tmp_path / "p.csv").exists()


def test_poses_needing_readings_outside_the_stroke_are_refused(tmp_path, run_cli):
    (tmp_path / "p.csv").write_text(
        "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n0,0,3091.2,0,0,0\n0,0,4600,0,0,0\n")
    code, _, err = run_cli("ik", "seed-hexapod", tmp_path / "p.csv", "-o", tmp_path / "s.csv")
    assert code == 3 and "outside the stroke" in err and "row 2" in err
    assert "outside the workspace" in err  # the warning comes first


def test_fk_non_convergence_names_row_and_condition(tmp_path, run_cli, seed_geometry):
    # A geometry without stroke, readings that no assembly can meet.
    d = geometry_to_dict(seed_geometry)
    d.pop("stroke")
    (tmp_path / "g.yaml").write_text(dump_yaml(d))
    (tmp_path / "s.csv").write_text(
        "s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm\n0,0,0,0,0,0\n3000,-3000,3000,-3000,3000,-3000\n")
    code, _, err = run_cli("fk", tmp_path / "g.yaml", tmp_path / "s.csv", "-o", tmp_path / "p.csv")
    assert code == 4
    assert "[2]" in err and "condition" in err


def test_usage_errors_exit_2(tmp_path, run_cli):
    (tmp_path / "p.csv").write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n0,0,3091.2,0,0,0\n")
    code, _, err = run_cli("ik", "seed-hexapod", tmp_path / "p.csv", "-o", tmp_path / "s.csv",
                           "--units", "inch,deg")
    assert code == 2 and "--units" in err
    code, _, _ = run_cli("nosuchcommand")
    assert code == 2


@pytest.mark.parametrize("geometry", ["nosuch-preset", "missing/file.yaml"])
def test_unknown_geometry_is_an_input_error(tmp_path, run_cli, geometry):
    (tmp_path / "p.csv").write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n0,0,3091.2,0,0,0\n")
    code, _, err = run_cli("ik", geometry, tmp_path / "p.csv", "-o", tmp_path / "s.csv")
    # An unknown preset name is an invalid value (3); a geometry file that is not there could
    # not be read (5, as every missing input file). Both list the presets.
    assert code == (5 if "/" in geometry else 3) and "seed-hexapod" in err


def test_console_script_runs(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "pincal", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("pincal ")


# ------------------------------------------------- a calibration (and its sessions) as GEOMETRY
@pytest.fixture(scope="module")
def two_session_calibration(tmp_path_factory):
    """A noise-free calibration of two sessions (instrument moved between them), written."""
    import warnings

    import pincal
    from pincal.measurements import Measurements, combine_sessions

    nominal = pincal.load_geometry("seed-hexapod")
    truth = pincal.perturb(nominal, errors="table4")
    trackers = {"mon": np.array([2.1, -1.4, 0.35, 0.026, -0.035, 1.66]),
                "tue": np.array([-1.8, 2.6, 0.2, -0.017, 0.014, -2.27])}
    parts = []
    for k, (name, tracker) in enumerate(trackers.items()):
        poses = pincal.plan(nominal, 30, design="random", seed=k + 1).poses
        m = pincal.simulate(nominal, truth.replace(instrument_T_base=tracker), poses,
                            instrument="pose", seed=k + 10)
        parts.append(Measurements(m.readings, m.poses, ids=m.ids, sessions=(name,) * len(m)))
    meas = combine_sessions(parts, list(trackers))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        cal = pincal.calibrate(nominal, meas, method="ls", unknown_frames=("instrument",))
    folder = tmp_path_factory.mktemp("sessions") / "cal"
    cal.write(folder)
    return folder, cal, parts


def test_fk_ik_take_a_calibration_folder_and_a_session(two_session_calibration, tmp_path,
                                                       run_cli):
    folder, cal, (mon, tue) = two_session_calibration
    (tmp_path / "s.csv").write_text("s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm\n" + "\n".join(
        ",".join(repr(float(v * 1e3)) for v in row) for row in tue.readings[:5]) + "\n")
    # Default: platform poses of the calibrated robot in the base frame, and it says so,
    # naming the sessions one could ask for.
    for geometry in (folder, folder / "calibrated.yaml"):
        code, out, err = run_cli("fk", geometry, tmp_path / "s.csv", "-o", tmp_path / "b.csv",
                                 "--units", "m,rad", "--force")
        assert code == 0, err
        assert "in the base frame" in out and "'mon', 'tue'" in out
        base, _ = read_poses(tmp_path / "b.csv")
        from pincal.mechanisms.hexapod.kinematics import forward_kinematics

        np.testing.assert_allclose(
            pose_error(base, forward_kinematics(cal.calibrated, tue.readings[:5]).poses), 0.0,
            rtol=0, atol=1e-9)
    # --session tue: the instrument readings of that session (noise-free: the measured ones).
    code, out, err = run_cli("fk", folder, tmp_path / "s.csv", "-o", tmp_path / "i.csv",
                             "--units", "m,rad", "--session", "tue")
    assert code == 0, err
    assert "session 'tue'" in out
    seen, _ = read_poses(tmp_path / "i.csv")
    np.testing.assert_allclose(pose_error(seen, tue.poses[:5]), 0.0, rtol=0, atol=1e-7)
    # ... and ik of them in the same session gives back the readings.
    code, out, err = run_cli("ik", folder, tmp_path / "i.csv", "-o", tmp_path / "s2.csv",
                             "--units", "mm,deg", "--session", "tue")
    assert code == 0, err
    back = read_table(tmp_path / "s2.csv", required=[READINGS]).values["readings"]
    np.testing.assert_allclose(back, tue.readings[:5], rtol=0, atol=1e-9)
    # The other session's frame is a different answer (the instrument moved).
    code, _, err = run_cli("fk", folder, tmp_path / "s.csv", "-o", tmp_path / "m.csv",
                           "--units", "m,rad", "--session", "mon")
    assert code == 0, err
    assert np.abs(read_poses(tmp_path / "m.csv")[0] - seen)[:, :3].max() > 0.1


def test_fk_session_usage_errors_list_the_sessions(two_session_calibration, tmp_path, run_cli):
    folder, _, (mon, _) = two_session_calibration
    (tmp_path / "s.csv").write_text("s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm\n0,0,0,0,0,0\n")
    code, _, err = run_cli("fk", folder, tmp_path / "s.csv", "-o", tmp_path / "p.csv",
                           "--session", "wed")
    assert code == 2 and "'wed'" in err and "valid: 'mon', 'tue'" in err
    # --frame instrument alone is ambiguous with two instrument frames: refused, not guessed.
    code, _, err = run_cli("ik", folder, tmp_path / "s.csv", "-o", tmp_path / "p.csv",
                           "--frame", "instrument")
    assert code == 2 and "--session" in err and "'mon', 'tue'" in err
    # A geometry without sessions: --session says why it does not apply.
    code, _, err = run_cli("fk", "seed-hexapod", tmp_path / "s.csv", "-o", tmp_path / "p.csv",
                           "--session", "mon")
    assert code == 2 and "not a calibration of several measurement sessions" in err
    assert not (tmp_path / "p.csv").exists()
