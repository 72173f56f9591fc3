"""``pincal check``: a calibration folder without a geometry, and its option's values."""

from __future__ import annotations

from dataclasses import replace

import pytest

import pincal


@pytest.fixture(scope="module")
def small():
    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table4")
    poses = pincal.plan(robot, 20, design="random", seed=3).poses
    meas = pincal.simulate(robot, actual, poses, instrument="pose", noise=1e-6, seed=4)
    return robot, meas, pincal.calibrate(robot, meas, method="ls")


def test_check_reports_a_calibration_without_a_geometry_and_why(small, tmp_path, run_cli):
    # As a seed60 fit whose geometry failed its gate is recorded: no calibrated robot.
    _, _, cal = small
    reason = "its geometry is worse than the nominal at the held-out poses (test)"
    gate = {"written": False, "reason": reason}
    folder = replace(cal, calibrated=None, geometry_gate=gate).write(tmp_path / "nogeo")
    assert not (folder / "calibrated.yaml").exists()
    for path in (folder, folder / "calibration.json"):
        code, out, err = run_cli("check", path)
        assert code == 0, err
        first = out.splitlines()[0]
        assert f"{path}: calibration (no geometry: {reason})" in first
        assert "(hexapod), fitted to 20 of 20 measurements" in first


def test_check_still_names_the_calibrated_robot(small, tmp_path, run_cli):
    _, _, cal = small
    folder = cal.write(tmp_path / "cal")
    code, out, err = run_cli("check", folder)
    assert code == 0, err
    assert out.startswith(f"{folder}: calibration of 'seed-hexapod' (hexapod), fitted to 20 of 20")


@pytest.mark.parametrize("given, bad", [("instrumnet", "instrumnet"),
                                        ("instrument,tagret", "tagret"),
                                        ("instrument, platform", "platform")])
def test_check_refuses_unknown_frame_names(small, tmp_path, run_cli, given, bad):
    robot, meas, _ = small
    path = tmp_path / "m.csv"
    pincal.write_measurements(path, meas, robot)
    code, _, err = run_cli("check", path, "--geometry", "seed-hexapod", "--unknown-frames", given)
    assert code == 2, err
    assert f"--unknown-frames: unknown {bad!r}" in err and "valid: instrument, target" in err
    code, out, err = run_cli("check", path, "--geometry", "seed-hexapod", "--unknown-frames",
                             "instrument,target")
    assert code == 0 and "plausible" in out, err
