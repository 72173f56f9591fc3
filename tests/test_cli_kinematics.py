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
    assert code == 3 and "seed-hexapod" in err  # lists the presets


def test_console_script_runs(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "pincal", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("pincal ")
