"""The corpus of malformed and hostile files (tests/data/bad/), each with its error."""

import hashlib
import re
from pathlib import Path

import pytest
import yaml

DATA = Path(__file__).resolve().parent / "data"
MANIFEST = yaml.safe_load((DATA / "bad" / "manifest.yaml").read_text())
CASES = [(group, entry) for group, entries in MANIFEST.items() for entry in entries]


def _id(case):
    group, entry = case
    return f"{group}:{Path(entry['file']).name}:{entry.get('cmd', ['check'])[0]}"


@pytest.mark.parametrize("case", CASES, ids=[_id(c) for c in CASES])
def test_bad_input_gives_its_error(case, tmp_path, run_cli):
    group, entry = case
    path = DATA / "bad" / entry["file"]
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    cmd = entry.get("cmd", ["check", "{file}"])
    args = [c.format(file=path, out=tmp_path / "out", good=DATA / "good") for c in cmd]
    code, out, err = run_cli(*args)
    assert code == entry["exit"], (code, out, err)
    if entry["match"]:
        assert re.search(entry["match"], err), err
        assert path.stem in err or "{file}" not in cmd  # the message names the file
        assert "Traceback" not in err
    # Inputs are never modified, and nothing is written on an error.
    assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    if entry["exit"] != 0:
        assert not (tmp_path / "out").exists()


def test_manifest_covers_every_file_in_the_corpus():
    listed = {e["file"] for _, e in CASES}
    on_disk = {str(p.relative_to(DATA / "bad")) for p in (DATA / "bad").rglob("*")
               if p.is_file() and p.name != "manifest.yaml" and not p.name.endswith(".closures.yaml")}
    assert on_disk <= listed, on_disk - listed


def test_huge_file_is_refused_with_a_size_message(tmp_path, run_cli, monkeypatch):
    monkeypatch.setenv("PINCAL_MAX_TABLE_MB", "0.05")
    row = "P1,10,-20,3100,1,-2,3\n"
    (tmp_path / "big.csv").write_text("id,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n" + row * 5000)
    code, _, err = run_cli("ik", "seed-hexapod", tmp_path / "big.csv", "-o", tmp_path / "o.csv")
    assert code == 3 and "above the 0 MB limit" in err and "PINCAL_MAX_TABLE_MB" in err


def test_fk_that_cannot_converge_is_a_numerical_error(tmp_path, run_cli):
    (tmp_path / "g.yaml").write_text(
        (DATA.parent.parent / "pincal" / "presets" / "seed-hexapod.yaml").read_text()
        .replace("stroke: [-900.0, 900.0]\n", ""))
    (tmp_path / "s.csv").write_text("s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm\n0,0,0,0,0,0\n"
                                    "4000,-3000,4000,-3000,4000,-3000\n")
    code, _, err = run_cli("fk", tmp_path / "g.yaml", tmp_path / "s.csv", "-o", tmp_path / "o.csv")
    assert code == 4 and "[2]" in err


def test_warnings_for_duplicated_and_outside_poses(tmp_path, run_cli, seed_geometry, rng):

    from pincal.io.measurement_file import write_measurements
    from pincal.measurements import Measurements
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
    from tests.conftest import random_poses

    poses = random_poses(seed_geometry, 30, rng)
    poses[5] = poses[4]  # a duplicated pose
    poses[7, 2] = seed_geometry.home_pose[2] + 0.27  # 20 mm above the workspace
    s = inverse_kinematics(seed_geometry, poses)
    write_measurements(tmp_path / "m.csv", Measurements(s, forward_kinematics(seed_geometry, s).poses))
    code, _, err = run_cli("calibrate", "seed-hexapod", tmp_path / "m.csv", "-o", tmp_path / "c")
    assert code == 0
    assert "repeat the same readings (row 5 = row 6)" in err
    assert "outside the workspace box: row 8" in err
