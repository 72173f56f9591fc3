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


# ------------------------------------------- check reads a table as calibrate does
def _variants(text: str) -> dict[str, tuple[str, bytes]]:
    """One measurement file written the ways a spreadsheet or an instrument writes it."""
    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    quote = lambda ln: ",".join(f'"{c}"' for c in ln.split(","))  # noqa: E731
    return {
        "semicolons": ("semi.csv", "\n".join(ln.replace(",", ";") for ln in lines).encode()),
        "tabs": ("tabs.txt", "\n".join(ln.replace(",", "\t") for ln in lines).encode()),
        "utf16": ("u16.csv", text.encode("utf-16")),
        "bom": ("bom.csv", text.encode("utf-8-sig")),
        "quoted": ("quoted.csv", "\n".join(quote(ln) for ln in lines).encode()),
        "quoted header": ("qhead.csv", "\n".join([quote(lines[0])] + lines[1:]).encode()),
        "empty": ("empty.csv", b""),
        "header only": ("hdr.csv", (lines[0] + "\n").encode()),
        "other name": ("meas.txt", text.encode()),
    }


@pytest.mark.parametrize("variant", ["semicolons", "tabs", "utf16", "bom", "quoted",
                                     "quoted header", "empty", "header only", "other name"])
def test_check_accepts_and_refuses_what_calibrate_does(small, tmp_path, run_cli, variant):
    robot, meas, _ = small
    pincal.write_measurements(tmp_path / "m.csv", meas, robot)
    name, data = _variants((tmp_path / "m.csv").read_text())[variant]
    path = tmp_path / name
    path.write_bytes(data)
    try:
        calibrate_error = None
        n = len(pincal.read_measurements(path, robot))  # calibrate's reader
    except pincal.InputError as err:
        calibrate_error = str(err)
    for geometry in ((), ("--geometry", "seed-hexapod")):
        code, out, err = run_cli("check", path, *geometry)
        if calibrate_error is None:
            assert code == 0, err
            assert f"{path}: {n} full-pose" in out
        else:
            assert code == 3 and err.strip() == f"pincal check: error: {calibrate_error}", err
    if calibrate_error is not None:  # the calibrate command says the same
        code, _, err = run_cli("calibrate", "seed-hexapod", path, "-o", tmp_path / "cal")
        assert code == 3 and err.strip() == f"pincal calibrate: error: {calibrate_error}"


def test_readings_in_revolutions_say_what_the_geometry_must_declare(small, tmp_path, run_cli):
    import numpy as np

    from pincal.mechanisms.hexapod.geometry_file import write_geometry

    robot, meas, _ = small
    rev = robot.replace(reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    pincal.write_measurements(tmp_path / "rev.csv", pincal.Measurements(
        meas.readings / 0.005, meas.poses, ids=meas.ids), rev)
    assert "s1_rev" in (tmp_path / "rev.csv").read_text()
    for geometry in ((), ("--geometry", "seed-hexapod")):  # none, or one without actuators
        code, _, err = run_cli("check", tmp_path / "rev.csv", *geometry)
        assert code == 3
        assert "'actuators:' block in the geometry file" in err
        assert "`actuators: {reading_unit: rev, gains: [k1, k2, k3, k4, k5, k6]}`" in err
        assert "length change per rev" in err
        assert ("--geometry GEOMETRY" in err) == (not geometry)
    # With the block declared, the same file checks (and is plausible on that geometry).
    write_geometry(tmp_path / "rev.yaml", rev)
    assert "actuators:" in (tmp_path / "rev.yaml").read_text()
    code, out, err = run_cli("check", tmp_path / "rev.csv", "--geometry", tmp_path / "rev.yaml")
    assert code == 0, err
    assert "20 full-pose" in out and "readings in rev" in out and "plausible" in out


def test_check_geometry_takes_a_calibration_in_each_of_its_forms(small, tmp_path, run_cli):
    # A new user gave the folder and calibration.json: "is a directory" and a wall of
    # unknown keys; only calibrated.yaml worked.
    robot, meas, cal = small
    folder = cal.write(tmp_path / "cal")
    pincal.write_measurements(tmp_path / "m.csv", meas, robot)
    for given in (folder, folder / "calibration.json", folder / "calibrated.yaml"):
        code, out, err = run_cli("check", tmp_path / "m.csv", "--geometry", given)
        assert code == 0, f"{given}: {err}"
        assert "plausible" in out


def test_check_names_the_gross_errors_calibrate_flags(tmp_path, run_cli):
    """The README campaign's day 1 has two poses with gross errors (P017, P044, see
    tools/make_example_campaign.py): calibrate warned about them, check said nothing."""
    import json
    import re
    from pathlib import Path

    ex = Path(__file__).resolve().parent.parent / "examples" / "campaign"
    options = ("--unknown-frames", "instrument,target", "--gains")
    code, out, err = run_cli("check", ex / "day1.csv", "--geometry", ex / "hexapod.yaml", *options)
    assert code == 0, err
    line = next(ln for ln in out.splitlines() if "gross errors" in ln)
    flagged_by_check = re.findall(r"(P\d+) \([\d.]+ sigma\)", line)
    assert flagged_by_check == ["P017", "P044"] and "2 outlying pose(s)" in line
    code, _, err = run_cli("calibrate", ex / "hexapod.yaml", ex / "day1.csv", "--method", "linf",
                           *options, "-o", tmp_path / "cal")
    assert code == 0, err
    record = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert record["outliers"]["ids"] == flagged_by_check  # the same poses as calibrate's
    assert "P017" in err and "P044" in err  # which calibrate warned about
    # The clean day has none, and says on what fit it looked.
    code, out, err = run_cli("check", ex / "day2.csv", "--geometry", ex / "hexapod.yaml", *options)
    assert code == 0 and "no gross errors" in out and "robust noise scale 0.04" in out, out + err


def test_check_says_when_gains_or_frames_are_not_used(small, tmp_path, run_cli):
    """--gains and --unknown-frames shape the gross-error screen, which needs --geometry:
    without it check said nothing and did not use them."""
    robot, meas, _ = small
    pincal.write_measurements(tmp_path / "m.csv", meas, robot)
    code, out, err = run_cli("check", tmp_path / "m.csv", "--gains", "--unknown-frames",
                             "instrument")
    assert code == 0, err
    assert "--unknown-frames and --gains only change the checks of a measurement file" in err
    assert "which need --geometry GEOMETRY" in err
    code, out, err = run_cli("check", tmp_path / "m.csv", "--geometry",
                             pincal.load_geometry("seed-hexapod").name, "--gains")
    assert code == 0 and "only change the checks" not in err, err
