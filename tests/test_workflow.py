"""The user's workflow end to end: demo, validate, report, export, atomic outputs."""

import importlib.util
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from pincal.calibration import Calibration
from pincal.export import control_model
from pincal.io.atomic import atomic_open, atomic_write
from pincal.io.closures_file import load_closed_chain
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import matrix_to_rpy, pose_error
from tests.conftest import random_poses


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    from pincal.demo import run_demo

    out = tmp_path_factory.mktemp("demo") / "pincal-demo"
    lines = []
    summary = run_demo(out, echo=lines.append)
    return out, summary, "\n".join(lines)


def test_demo_prints_table7_and_writes_everything(demo_dir):
    out, summary, text = demo_dir
    assert "Maximum error" in text and "Root-mean-square error" in text and "after L-infinity" in text
    for name in ("report.html", "scene.html", "measurements.csv", "validation_measurements.csv",
                 "linf/calibrated.yaml", "linf/calibration.json", "linf/validation.json",
                 "ls/calibrated.yaml", "export/calibrated.urdf", "export/calibrated.closures.yaml",
                 "export/control.json", "export/ros2_params.yaml", "export/hexapod_ik.py",
                 "export/hexapod_ik.h", "figures/fig13_position_per_pose.png"):
        assert (out / name).is_file(), name
    before = summary["validation_before"]["position"]["maximum"]
    for m in ("linf", "ls"):
        after = summary["runs"][m]["validation"]["position"]["maximum"]
        assert after < before / 20  # 1.9 mm -> ~0.02 mm with 0.01 mm CMM noise
        assert summary["runs"][m]["rank"] == 42


def test_demo_records_provenance(demo_dir):
    out, _, _ = demo_dir
    rep = Calibration.read(out / "linf")
    prov = rep.provenance
    assert prov["pincal_version"] and prov["options"]["method"] == "linf"
    assert prov["options"]["seed"] == 0 and len(prov["inputs"]["measurements"]["sha256"]) == 64
    assert rep.solver in ("proxsuite", "highs", "lapack", "exchange")


def test_demo_refuses_to_overwrite_without_force(demo_dir, run_cli):
    out, _, _ = demo_dir
    code, _, err = run_cli("demo", "-o", out, "--no-report")
    assert code == 2 and "--force" in err


def test_validate_cli(demo_dir, run_cli, tmp_path):
    out, summary, _ = demo_dir
    code, text, err = run_cli("validate", out / "linf" / "calibrated.yaml",
                              out / "validation_measurements.csv")
    assert code == 0, err
    assert "V01" in text and "maximum" in text and "RMS" in text
    code, text, _ = run_cli("validate", out / "linf" / "calibrated.yaml",
                            out / "validation_measurements.csv", "--json", "-o", tmp_path / "v.json")
    d = json.loads(text)
    assert d == json.loads((tmp_path / "v.json").read_text())
    assert d["after"]["position"]["maximum"] == pytest.approx(
        summary["runs"]["linf"]["validation"]["position"]["maximum"], rel=1e-9)  # through the mm YAML round trip
    assert len(d["per_pose"]) == 24 and d["units"] == {"position": "mm", "orientation": "deg"}


def test_report_cli_and_escaping(demo_dir, run_cli, tmp_path):
    out, _, _ = demo_dir
    work = tmp_path / "r"
    shutil.copytree(out / "linf", work)
    # A hostile robot name must come out escaped.
    record = (work / "calibration.json").read_text().replace('"name": "seed-hexapod"',
                                                             '"name": "<script>alert(1)</script>"')
    (work / "calibration.json").write_text(record)
    code, _, err = run_cli("report", work, "--no-scene")
    assert code == 0, err
    page = (work / "report.html").read_text()
    assert "<script>alert(1)</script>" not in page and "&lt;script&gt;alert(1)" in page
    assert "Identified parameters" in page and "data:image/png;base64," in page


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.mark.skipif(_chromium() is None, reason="headless Chromium is not installed "
                    "(.ci/run installs Debian's chromium)")
def test_report_3d_view_renders_in_headless_chromium(demo_dir, tmp_path):
    from PIL import Image

    out, _, _ = demo_dir
    shot = tmp_path / "shot.png"
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
           "--no-first-run", "--disable-background-networking", "--disable-component-update",
           "--disable-sync", f"--user-data-dir={tmp_path / 'profile'}", "--enable-unsafe-swiftshader",
           "--use-angle=swiftshader", "--window-size=1000,700", "--virtual-time-budget=8000",
           f"--screenshot={shot}", (out / "report.html").as_uri()]
    subprocess.run(cmd, check=True, capture_output=True, timeout=120)
    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    # The 3-D view is the first section, below the header: inspect that region.
    region = img[140:560, 60:940]
    assert region.std() > 10  # not a blank canvas
    dark = np.all(region < 70, axis=-1).mean()  # the legs' dark cylinders
    blue_sky = ((region[..., 2] > 150) & (region[..., 0] < 180)).mean()  # meshcat's background
    assert dark > 0.001 and blue_sky > 0.2


def test_exported_urdf_closed_chain_fk_equals_calibrated_model(demo_dir, rng):
    out, _, _ = demo_dir
    cal = load_geometry(out / "linf" / "calibrated.yaml")
    chain = load_closed_chain(out / "export" / "calibrated.urdf")
    poses = random_poses(cal, 20, rng)
    readings = inverse_kinematics(cal, poses)
    analytic = forward_kinematics(cal, readings).poses
    for s, expect in zip(readings, analytic):
        sol = chain.forward(s)
        assert sol.converged
        oM = chain.output_placement(sol.q)
        got = np.concatenate([oM.translation, matrix_to_rpy(oM.rotation)])
        np.testing.assert_allclose(pose_error(got, expect), 0.0, rtol=0, atol=1e-9)


def test_exported_urdf_numbers_are_exact_to_12_significant_digits(demo_dir):
    import xml.etree.ElementTree as ET

    out, _, _ = demo_dir
    cal = load_geometry(out / "linf" / "calibrated.yaml")
    root = ET.parse(out / "export" / "calibrated.urdf").getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    for i in range(6):
        b = [float(v) for v in joints[f"leg{i + 1}_u1"].find("origin").get("xyz").split()]
        a = [float(v) for v in joints[f"platform_anchor{i + 1}_joint"].find("origin").get("xyz").split()]
        l0 = float(joints[f"leg{i + 1}_prismatic"].find("origin").get("xyz").split()[2])
        for got, want in zip(b + a + [l0], list(cal.b_base[i]) + list(cal.a_platform[i]) + [cal.leg_offsets[i]]):
            assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_python_reference_ik_matches_pincal(demo_dir, rng):
    out, _, _ = demo_dir
    cal = load_geometry(out / "linf" / "calibrated.yaml")
    spec = importlib.util.spec_from_file_location("hexapod_ik", out / "export" / "hexapod_ik.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    src = (out / "export" / "hexapod_ik.py").read_text()
    assert "import numpy" not in src and "pincal" not in src.split('"""', 2)[2]
    poses = random_poses(cal, 200, rng)
    want = inverse_kinematics(cal, poses)
    got = np.array([mod.inverse_kinematics(*p) for p in poses])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="outside the stroke"):
        mod.inverse_kinematics(0, 0, 5.0, 0, 0, 0)


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                    reason="no C compiler")
def test_c_header_reference_ik_matches_pincal(demo_dir, rng, tmp_path):
    out, _, _ = demo_dir
    cal = load_geometry(out / "linf" / "calibrated.yaml")
    poses = random_poses(cal, 50, rng)
    src = tmp_path / "main.c"
    src.write_text(f'''#include <stdio.h>
#include "{(out / "export" / "hexapod_ik.h").as_posix()}"
int main(void) {{
    double pose[6], s[6];
    while (scanf("%lf %lf %lf %lf %lf %lf", &pose[0], &pose[1], &pose[2], &pose[3], &pose[4], &pose[5]) == 6) {{
        int st = pincal_inverse_kinematics(pose, s);
        printf("%d %.17g %.17g %.17g %.17g %.17g %.17g\\n", st, s[0], s[1], s[2], s[3], s[4], s[5]);
    }}
    return 0;
}}
''')
    exe = tmp_path / "ik"
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Werror", str(src), "-o", str(exe), "-lm"],
                   check=True, capture_output=True)
    stdin = "\n".join(" ".join(repr(float(v)) for v in p) for p in poses) + "\n"
    res = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True)
    rows = np.array([[float(v) for v in line.split()] for line in res.stdout.strip().splitlines()])
    assert np.all(rows[:, 0] == 0)
    np.testing.assert_allclose(rows[:, 1:], inverse_kinematics(cal, poses), rtol=0, atol=1e-12)


def test_control_json_and_ros2_params(demo_dir):
    import yaml

    out, _, _ = demo_dir
    cal = Calibration.read(out / "linf").calibrated  # exported from the record, exactly
    assert cal.equals(load_geometry(out / "linf" / "calibrated.yaml"), atol=1e-12)  # 15 digits
    d = json.loads((out / "export" / "control.json").read_text())
    assert d["schema"] == "pincal.control/1" and d["units"] == {"length": "m", "angle": "rad"}
    np.testing.assert_array_equal(np.array(d["base_joints"]), cal.b_base)
    assert d == json.loads(json.dumps(control_model(cal), default=str))
    params = yaml.safe_load((out / "export" / "ros2_params.yaml").read_text())
    p = params["hexapod_controller"]["ros__parameters"]
    np.testing.assert_array_equal(np.array(p["platform_joints"]).reshape(6, 3), cal.a_platform)
    assert len(p["leg_offsets"]) == 6


def test_export_cli(demo_dir, tmp_path, run_cli):
    out, _, _ = demo_dir
    cal = out / "linf" / "calibrated.yaml"
    code, text, err = run_cli("export", cal, "--urdf", tmp_path / "x.urdf", "--control",
                              tmp_path / "c.json", "--python", tmp_path / "ik.py", "--c-header",
                              tmp_path / "ik.h", "--ros2", tmp_path / "p.yaml")
    assert code == 0, err
    assert (tmp_path / "x.closures.yaml").exists()
    code, _, err = run_cli("export", cal, "--control", tmp_path / "c.json")
    assert code == 2 and "--force" in err
    code, _, err = run_cli("export", cal)
    assert code == 2 and "nothing to export" in err


def test_atomic_write_leaves_old_or_new_never_partial(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write(target, "old content\n")
    with pytest.raises(RuntimeError):
        with atomic_open(target, "w", encoding="utf-8") as fh:
            fh.write("half of the new")
            raise RuntimeError("crash mid-write")
    assert target.read_text() == "old content\n"
    with pytest.raises(KeyboardInterrupt):
        with atomic_open(target, "w", encoding="utf-8") as fh:
            fh.write("x" * 10000)
            raise KeyboardInterrupt
    assert target.read_text() == "old content\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temporary left behind
    atomic_write(target, "new\n")
    assert target.read_text() == "new\n"


def test_console_demo_runs_in_a_fresh_process(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pincal", "demo", "-o", str(tmp_path / "d"), "--no-report"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "Maximum error" in r.stdout
