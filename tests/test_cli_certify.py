"""``pincal certify`` end to end: simulate, calibrate, certify; files, report, errors."""

import json

import numpy as np
import pytest

from pincal.calibration import Calibration
from pincal.mechanisms.hexapod.certification import true_pose_errors
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.workflow import read_certificate
from tests.conftest import random_poses


@pytest.fixture(scope="module")
def calibrated_dir(tmp_path_factory):
    """A calibration from points measured with uniformly bounded noise (|error| <= 0.01 mm)."""
    from pincal.cli import main

    d = tmp_path_factory.mktemp("cert")
    assert main(["plan", "seed-hexapod", "--poses", "48", "--design", "random", "--seed", "4",
                 "-o", str(d / "poses.csv")]) == 0
    assert main(["perturb", "seed-hexapod", "--sigma-mm", "0.1", "--seed", "3",
                 "-o", str(d / "actual.yaml")]) == 0
    assert main(["simulate", "seed-hexapod", str(d / "actual.yaml"), str(d / "poses.csv"),
                 "--noise-mm", str(0.01 / np.sqrt(3)), "--noise-distribution", "uniform",
                 "-o", str(d / "meas.csv")]) == 0
    assert main(["calibrate", "seed-hexapod", str(d / "meas.csv"), "-o", str(d / "cal")]) == 0
    return d


@pytest.mark.slow
def test_certify_writes_certificate_record_and_maps(calibrated_dir, run_cli):
    d = calibrated_dir
    cal = d / "cal"
    code, out, err = run_cli("certify", cal, "--instrument", "points", "--instrument-bound-mm",
                             "0.01", "--measurements", d / "meas.csv", "--samples", "150",
                             "--map-resolution", "5", "--proof-time", "600", "--proof-cells", "1000",
                             "--force")
    assert code == 0, err
    assert "guaranteed" in out and "statistical (95 %" in out and "points (4 targets" in out
    # The branch and bound ran (its budget here is short: the gap is reported, whatever it is).
    assert "proven over the whole workspace box" in out and "gap proven/attained" in out
    assert "42 of 42 parameters identifiable" in out and "calibrate: 42 of 42" in out
    cert = json.loads((cal / "certificate.json").read_text())
    assert cert["schema"] == "pincal.certificate/1"
    g, s = cert["guaranteed"], cert["statistical"]
    assert g["status"] == "certified" and s["status"] == "certified"
    assert g["position"]["proven_over_workspace"] and g["search"]["proof"]["cells_evaluated"] > 0
    assert g["position"]["attained"] <= g["position"]["bound"]
    assert g["identifiable"]["rank"] == 42 and "rank of the column-scaled" in \
        g["identifiable"]["definition"]
    assert g["position"]["unit"] == "mm" and g["orientation"]["unit"] == "deg"
    assert g["position"]["bound"] > 0 and g["assumptions"] and s["confidence"] == 0.95
    assert len(g["maps"]["xy"]["position_bound"]) == 5
    for name in cert["maps_png"]:
        assert (cal / name).read_bytes()[:4] == b"\x89PNG"
    back = read_certificate(cal)  # the record reads back as a typed certificate
    assert back.guaranteed.bound("position") == pytest.approx(g["position"]["bound"] * 1e-3,
                                                             rel=1e-12)
    assert back.maps_png == cert["maps_png"] and "maps" not in back.summary["guaranteed"]
    assert Calibration.read(cal).rank == 42  # the calibration's record is untouched
    # The certificate holds for the robot that was simulated, at fresh poses.
    calibrated = load_geometry(cal / "calibrated.yaml")
    actual = load_geometry(d / "actual.yaml")
    Q = random_poses(calibrated, 1000, np.random.default_rng(0))
    Q = Q[hexapod_design_space(calibrated).feasible(Q)]
    e = true_pose_errors(calibrated, actual, Q)
    assert np.max(np.abs(e[:, :3])) * 1e3 <= g["position"]["bound"]
    assert np.degrees(np.max(np.abs(e[:, 3:]))) <= g["orientation"]["bound"]
    # No silent overwrite.
    code, _, err = run_cli("certify", cal, "--measurements", d / "meas.csv")
    assert code == 2 and "--force" in err


def test_certify_uses_the_measurements_kept_in_the_record(calibrated_dir, run_cli, monkeypatch,
                                                          tmp_path):
    monkeypatch.chdir(tmp_path)  # from anywhere: the record holds what it was fitted to
    out = calibrated_dir / "cal"
    assert Calibration.read(out).provenance["inputs"]["measurements"]["path"].endswith("meas.csv")
    code, stdout, err = run_cli("certify", out / "calibrated.yaml", "--map-resolution", "0",
                                "--force")
    assert code == 0, err  # statistical only (no instrument bound given)
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["guaranteed"] is None and cert["statistical"]["sigma_estimated_from_residuals"]


@pytest.mark.slow
def test_certify_a_proof_budget_too_small_leaves_the_search_bound_marked_not_proven(
        calibrated_dir, run_cli):
    # A budget spent before every cell is bounded proves nothing: the certificate must not
    # turn that into UNBOUNDED ("the measurements do not determine it") nor call it proven.
    d = calibrated_dir
    code, out, err = run_cli("certify", d / "cal", "--instrument", "points",
                             "--instrument-bound-mm", "0.01", "--samples", "60", "--map-resolution", "0", "--proof-cells", "2",
                             "--proof-time", "600", "--force")
    assert code == 0, err
    assert "UNBOUNDED" not in out
    assert "before it had bounded every cell" in out and "cell limit" in out
    g = json.loads((d / "cal" / "certificate.json").read_text())["guaranteed"]
    for group in ("position", "orientation"):
        assert g[group]["bound"] is not None and g[group]["bound"] > 0
        assert not g[group]["proven_over_workspace"]
        assert g[group]["gap_bound_over_attained"] is None  # no proof, no gap
    assert "not proven between samples" in g["search"]["guarantee"]


def test_certify_reports_an_inconsistent_bound_with_exit_code_3(calibrated_dir, run_cli):
    """An inconsistent bound certifies nothing: nothing is written, and a certificate.json
    already there is not replaced (it was, by one a user could take for a certificate)."""
    import re

    d = calibrated_dir
    record = d / "cal" / "certificate.json"
    record.write_text("an earlier certificate")
    before = sorted(p.name for p in (d / "cal").iterdir())
    code, out, err = run_cli("certify", d / "cal", "--instrument", "points",
                             "--instrument-bound-mm", "0.001", "--measurements", d / "meas.csv",
                             "--map-resolution", "3",
                             "--no-proof", "--force")
    assert code == 3
    assert "inconsistent" in err and "smallest consistent bound" in err
    assert "conflicting" in err and "P0" in err  # names the measurement ids
    assert "nothing was written" in err and f"{record} is unchanged" in err
    assert "wrote" not in out
    assert record.read_text() == "an earlier certificate"
    assert sorted(p.name for p in (d / "cal").iterdir()) == before  # no maps either
    smallest = float(re.search(r"smallest consistent bound ([\d.e+-]+) mm", err).group(1))
    assert 0.001 < smallest < 0.05
    # The front door refuses to write one too.
    import pincal

    cert = pincal.certify(Calibration.read(d / "cal"), 1e-6, instrument="points",
                          confidence=None, samples=0,
                          map_resolution=0, prove=False)
    assert cert.guaranteed.status == "inconsistent"
    with pytest.raises(pincal.InputError, match="not written: the instrument bound is "
                                                "inconsistent"):
        pincal.write_certificate(cert, d / "cal", force=True)
    assert record.read_text() == "an earlier certificate"
    record.unlink()


def test_certify_usage_and_input_errors(calibrated_dir, run_cli, tmp_path):
    d = calibrated_dir
    code, _, err = run_cli("certify", tmp_path / "nowhere", "--instrument-bound-mm", "0.01")
    assert code == 5 and "the folder `pincal calibrate -o DIR` wrote" in err
    code, _, err = run_cli("certify", d / "cal", "--instrument-bound-mm", "-1")
    assert code == 2 and "positive" in err
    code, _, err = run_cli("certify", d / "cal", "--confidence", "1.5")
    assert code == 2 and "probability" in err
    code, _, err = run_cli("certify", d / "cal", "--proof-time", "0")
    assert code == 2 and "--proof-time" in err
    code, _, err = run_cli("certify", d / "cal", "--instrument", "points",
                           "--instrument-bound-mm", "0.01", "--instrument-bound-deg", "0.001")
    assert code == 2 and "--instrument pose" in err
    # Measurements that are not the calibrated ones are refused.
    lines = (d / "meas.csv").read_text().splitlines()
    short = tmp_path / "short.csv"
    short.write_text("\n".join(lines[:-3]) + "\n")
    code, _, err = run_cli("certify", d / "cal", "--measurements", short, "--force")
    assert code == 3 and "not one of the files the calibration was fitted to" in err


@pytest.fixture(scope="module")
def two_files(calibrated_dir):
    """The 48 measurements split into two files, calibrated together, with 10 held-out
    poses as --validation."""
    from pincal.cli import main

    d = calibrated_dir
    header, *rows = [ln for ln in (d / "meas.csv").read_text().splitlines()
                     if ln and not ln.startswith("#")]
    rows = [r + ",lab" for r in rows]  # one session: the instrument did not move
    (d / "a.csv").write_text("\n".join([header + ",session", *rows[:24]]) + "\n")
    (d / "b.csv").write_text("\n".join([header + ",session", *rows[24:]]) + "\n")
    assert main(["plan", "seed-hexapod", "--poses", "10", "--design", "random", "--seed", "9",
                 "-o", str(d / "vposes.csv")]) == 0
    assert main(["simulate", "seed-hexapod", str(d / "actual.yaml"), str(d / "vposes.csv"),
                 "-o", str(d / "held-out.csv")]) == 0
    assert main(["calibrate", "seed-hexapod", str(d / "a.csv"), str(d / "b.csv"),
                 "--validation", str(d / "held-out.csv"), "-o", str(d / "cal2")]) == 0
    return d


def test_certify_measurements_is_a_check_against_each_fitted_file(two_files, run_cli):
    d = two_files
    assert Calibration.read(d / "cal2").measurements.checksum is None  # several files
    fast = ("--samples", "0", "--map-resolution", "0", "--force")
    code, out, err = run_cli("certify", d / "cal2", "--measurements", d / "b.csv", *fast)
    assert code == 0, err
    # It certifies what the calibration was fitted to (both files), and says so.
    assert f"the 48 measurements {d / 'cal2'} was fitted to ({d / 'a.csv'} + {d / 'b.csv'})" in out
    assert f"--measurements {d / 'b.csv'}: one of the files it was fitted to" in out
    fitted = f"it was fitted to {d / 'a.csv'}, {d / 'b.csv'}"
    # The whole file they were cut from is not one of them (so are the held-out poses).
    code, out, err = run_cli("certify", d / "cal2", "--measurements", d / "meas.csv", *fast)
    assert code == 3 and "not one of the files the calibration was fitted to" in err
    assert fitted in err and "omit --measurements" in err and "wrote" not in out
    code, _, err = run_cli("certify", d / "cal2", "--measurements", d / "held-out.csv", *fast)
    assert code == 3 and "the calibration's held-out validation file" in err and fitted in err


def test_certify_refuses_the_campaigns_validation_file(tmp_path, run_cli):
    # The reviewer's case: the README campaign, certified "with" its 30 validation poses,
    # printed "106 measurements of examples/campaign/check.csv".
    from pathlib import Path

    ex = Path(__file__).resolve().parent.parent / "examples" / "campaign"
    cal = tmp_path / "cal"
    code, _, err = run_cli("calibrate", ex / "hexapod.yaml", ex / "day1.csv", ex / "day2.csv",
                           "--method", "ls", "--gains", "--unknown-frames", "instrument,target",
                           "--exclude-outliers", "-o", cal)
    assert code == 0, err
    code, out, err = run_cli("certify", cal, "--measurements", ex / "check.csv",
                             "--instrument", "pose", "--samples", "0", "--map-resolution", "0")
    assert code == 3 and "check.csv" not in out
    assert "not one of the files the calibration was fitted to" in err
    assert f"{ex / 'day1.csv'}, {ex / 'day2.csv'}" in err
    assert not (cal / "certificate.json").exists()


def test_certify_measurements_without_a_recorded_checksum_cannot_check(calibrated_dir, tmp_path,
                                                                       run_cli):
    import pincal

    robot = pincal.load_geometry("seed-hexapod")
    poses = pincal.plan(robot, 20, design="random", seed=3).poses
    meas = pincal.simulate(robot, pincal.perturb(robot, errors="table4"), poses, seed=4)
    folder = pincal.calibrate(robot, meas).write(tmp_path / "mem")  # fitted in memory
    code, _, err = run_cli("certify", folder, "--measurements", calibrated_dir / "meas.csv")
    assert code == 3 and "cannot be checked" in err and "holds no checksum" in err


# ------------------------------------------------- the instrument follows the data by default
@pytest.fixture(scope="module")
def campaign_cal(tmp_path_factory):
    """The README campaign, calibrated as the README does (poses measured by a 6-D probe)."""
    from pathlib import Path

    from pincal.cli import main

    ex = Path(__file__).resolve().parent.parent / "examples" / "campaign"
    cal = tmp_path_factory.mktemp("campaign") / "cal"
    assert main(["calibrate", str(ex / "hexapod.yaml"), str(ex / "day1.csv"),
                 str(ex / "day2.csv"), "--method", "ls", "--gains", "--unknown-frames",
                 "instrument,target", "--exclude-outliers", "-o", str(cal)]) == 0
    return cal


def test_certify_takes_the_instrument_from_the_data(campaign_cal, run_cli, monkeypatch):
    """The campaign's measurements are poses (quaternions): certify without --instrument
    assumed the points instrument (it did, as pincal simulate's default); an explicit
    --instrument still wins. (The computation is stopped once the instrument is chosen:
    the end-to-end run is the slow test below.)"""
    from pincal.exceptions import NumericalError
    from pincal.mechanisms.hexapod.mechanism import HexapodMechanism
    from pincal.workflow import default_instrument

    seen = []

    def stop(self, calibration, measurements, *, instrument, **kw):  # noqa: ANN001
        seen.append(instrument)
        raise NumericalError("stopped by the test")

    monkeypatch.setattr(HexapodMechanism, "certify", stop)
    for given, expected in ((None, "pose"), ("points", "points"), ("pose", "pose")):
        extra = () if given is None else ("--instrument", given)
        code, _, err = run_cli("certify", campaign_cal, *extra, "--force")
        assert code == 4 and "stopped by the test" in err and seen[-1] == expected, (given, err)
    # The front door too; position-only data get the position instrument.
    cal = Calibration.read(campaign_cal)
    with pytest.raises(NumericalError):
        import pincal

        pincal.certify(cal)
    assert seen[-1] == "pose"
    assert default_instrument(cal.measurements) == "pose"
    import dataclasses

    from pincal.measurements import POSITION_ONLY

    positions = dataclasses.replace(cal.measurements, components=POSITION_ONLY)
    assert default_instrument(positions) == "position"
    assert not (campaign_cal / "certificate.json").exists()


@pytest.mark.slow
def test_the_campaign_certified_without_instrument_is_certified_as_poses(campaign_cal, run_cli):
    code, out, err = run_cli("certify", campaign_cal, "--samples", "0", "--map-resolution", "0",
                             "--force")
    assert code == 0, err
    assert "instrument: pose (each pose component measured) (from the measurements" in out
    assert json.loads((campaign_cal / "certificate.json").read_text())["options"]["instrument"] \
        == "pose"


@pytest.mark.slow
def test_certify_of_a_campaign_with_identified_frames_states_its_frame(campaign_cal, run_cli):
    """The README campaign (instrument and target frames identified): by default the pose
    error is certified as the instrument sees the robot; --frame base certifies it in
    calibrate's frames, whose own uncertainty makes it tens of times wider (the 95 % band
    measured: 0.43 mm against 52.8 mm). The record says which."""
    cal = campaign_cal
    bound = {}
    for frame in ("instrument", "base"):
        args = ["certify", cal, "--instrument", "pose", "--samples", "0", "--map-resolution", "0",
                "--no-proof", "--force"] + ([] if frame == "instrument" else ["--frame", frame])
        code, out, err = run_cli(*args)
        assert code == 0, err
        assert ("as the instrument sees it" in out) == (frame == "instrument")
        # the session whose frame is held is named (the campaign has two)
        assert ("of session 'day1' (the first)" in out) == (frame == "instrument")
        cert = json.loads((cal / "certificate.json").read_text())
        assert cert["error_frame"] == frame and cert["options"]["frame"] == frame
        assert cert["error_frame_note"] in out
        bound[frame] = cert["statistical"]["position"]["bound"]
    assert bound["instrument"] < 0.6 and bound["base"] > 20 * bound["instrument"]  # mm


@pytest.mark.slow
def test_a_bound_with_the_instrument_taken_from_pose_data_says_what_it_assumed(campaign_cal,
                                                                              run_cli):
    """Poses may be a 6-D probe's or fits to measured points, and the data cannot tell: a
    guaranteed bound read with the instrument taken from the data says which reading it
    used and how to ask for the other; an explicit --instrument needs no such note."""
    note = "if the poses are fits to measured points"
    for extra, expected in (((), True), (("--instrument", "pose"), False)):
        code, out, err = run_cli("certify", campaign_cal, "--instrument-bound-mm", "0.3",
                                 "--samples", "0", "--map-resolution", "0", "--no-proof",
                                 "--force", *extra)
        assert code in (0, 3, 4), err  # the verdict does not matter here
        assert (note in out) == expected, out
