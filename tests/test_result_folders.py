"""``--force`` replaces a result folder only when everything in it is pincal's.

A folder is replaced when it holds the command's record (checked by content) and no
entry pincal does not write into that kind of folder; otherwise the user's files are
listed and nothing is touched. A symbolic link given as the folder is refused and
leaves nothing behind.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

import pincal
from pincal.calibration import CALIBRATION_FOLDER
from pincal.exceptions import UsageError
from pincal.io.folders import check_folder_target, folder_being_written


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """24 simulated measurements (m.csv) and 10 held-out ones (v.csv)."""
    from pincal.cli import main

    d = tmp_path_factory.mktemp("folders")
    for name, n, seed in (("m", 24, 1), ("v", 10, 2)):
        assert main(["plan", "seed-hexapod", "--poses", str(n), "--design", "random", "--seed",
                     str(seed), "-o", str(d / f"{name}-poses.csv")]) == 0
        assert main(["simulate", "seed-hexapod", "seed-hexapod", str(d / f"{name}-poses.csv"),
                     "-o", str(d / f"{name}.csv")]) == 0
    return d


def test_calibrate_force_keeps_a_folder_with_the_users_files(measured, tmp_path, run_cli):
    # The reviewer's case: one stray report.json was enough to delete thesis.tex.
    results = tmp_path / "results"
    results.mkdir()
    (results / "thesis.tex").write_text("x\n")
    (results / "report.json").write_text("{}\n")
    rc, _, err = run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", results, "--force")
    assert rc == 2, err
    assert "thesis.tex" in err and "report.json (not pincal's report.json)" in err
    assert "not replaced, even with --force" in err and "another folder (-o)" in err
    assert (results / "thesis.tex").read_text() == "x\n"
    assert sorted(p.name for p in results.iterdir()) == ["report.json", "thesis.tex"]
    assert not _hidden(tmp_path)


def test_a_real_calibration_folder_plus_one_user_file_is_not_replaced(measured, tmp_path,
                                                                      run_cli):
    cal = tmp_path / "cal"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal)[0] == 0
    (cal / "notes.md").write_text("mine")
    rc, _, err = run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal, "--force")
    assert rc == 2 and "1 entry pincal does not write into a calibration folder: notes.md" in err
    assert (cal / "notes.md").read_text() == "mine" and (cal / "calibration.json").is_file()


def test_everything_pincal_writes_into_a_calibration_folder_is_replaced(measured, tmp_path,
                                                                        run_cli):
    cal = tmp_path / "cal"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "--validation",
                   measured / "v.csv", "-o", cal)[0] == 0
    assert run_cli("validate", cal, measured / "v.csv", "-o", cal / "validation_day2.json")[0] == 0
    assert run_cli("certify", cal, "--samples", "0", "--map-resolution", "2")[0] == 0
    assert run_cli("report", cal)[0] == 0  # report.html, scene.html, figures/
    names = {p.name for p in cal.iterdir()}
    assert {"validation.json", "validation_day2.json", "certificate.json", "report.html",
            "scene.html", "figures", "certificate_map_xy.png"} <= names
    rc, _, err = run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal, "--force")
    assert rc == 0, err
    assert sorted(p.name for p in cal.iterdir()) == ["calibrated.yaml", "calibration.json",
                                                     "nominal.yaml"]
    assert not _hidden(tmp_path)


def test_report_replaces_an_existing_report_only_with_force(measured, tmp_path, run_cli):
    """It overwrote report.html silently, unlike every other command."""
    cal = tmp_path / "cal"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal)[0] == 0
    (cal / "report.html").write_text("the report I annotated")
    rc, out, err = run_cli("report", cal, "--no-scene")
    assert rc == 2 and f"{cal / 'report.html'}: exists; pass --force" in err and "wrote" not in out
    assert (cal / "report.html").read_text() == "the report I annotated"
    assert not (cal / "figures").exists()  # refused before anything was written
    rc, out, err = run_cli("report", cal, "--no-scene", "--force")
    assert rc == 0 and f"wrote {cal / 'report.html'}" in out, err
    assert "<html" in (cal / "report.html").read_text().lower()


def test_a_json_under_a_pincal_name_pattern_must_be_a_pincal_record(measured, tmp_path, run_cli):
    cal = tmp_path / "cal"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal)[0] == 0
    (cal / "validation_notes.json").write_text('{"my": "notes"}')
    (cal / "figures").mkdir()
    (cal / "figures" / "plot.png").write_bytes(b"png")
    (cal / "figures" / "data.xlsx").write_bytes(b"xlsx")
    with pytest.raises(UsageError) as err:
        check_folder_target(cal, force=True, kind=CALIBRATION_FOLDER)
    assert "2 entries" in str(err.value)
    assert "figures/data.xlsx" in str(err.value) and "validation_notes.json" in str(err.value)


def test_the_legacy_report_json_counts_only_when_it_is_pincals(tmp_path):
    old = tmp_path / "old"
    old.mkdir()
    robot = pincal.load_geometry("seed-hexapod")
    from pincal.mechanisms.hexapod.geometry_file import write_geometry

    write_geometry(old / "calibrated.yaml", robot)
    write_geometry(old / "nominal.yaml", robot)
    # report.json as pincal wrote it before calibration.json (git log -S report.json).
    (old / "report.json").write_text(json.dumps({
        "model": "physical", "method": "linf", "parameters": [],
        "provenance": {"pincal_version": "0.1.0", "inputs": {}},
        "calibrated_geometry": "calibrated.yaml", "nominal_geometry": "nominal.yaml"}))
    assert check_folder_target(old, force=True, kind=CALIBRATION_FOLDER) == old
    for text in ("{}", "[1, 2]", "not json", '{"provenance": {"pincal_version": 1}}'):
        (old / "report.json").write_text(text)
        with pytest.raises(UsageError, match="not pincal's report.json"):
            check_folder_target(old, force=True, kind=CALIBRATION_FOLDER)
    # A calibration.json that is not a pincal record does not make a calibration folder.
    (old / "report.json").unlink()
    (old / "calibration.json").write_text('{"schema": "mine/1"}')
    with pytest.raises(UsageError, match="no calibration.json or report.json written by pincal"):
        check_folder_target(old, force=True, kind=CALIBRATION_FOLDER)


def test_the_message_lists_five_foreign_entries_and_counts_the_rest(measured, tmp_path):
    folder = tmp_path / "f"
    folder.mkdir()
    for k in range(8):
        (folder / f"user{k}.txt").write_text("x")
    with pytest.raises(UsageError) as err:
        check_folder_target(folder, force=True, kind=CALIBRATION_FOLDER)
    msg = str(err.value)
    assert "8 entries" in msg and "user4.txt and 3 more" in msg and "user5.txt" not in msg
    assert "no calibration.json" in msg


def test_a_link_inside_a_result_folder_is_foreign_and_not_followed(measured, tmp_path, run_cli):
    cal = tmp_path / "cal"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal)[0] == 0
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "precious.txt").write_text("p")
    os.symlink(mine, cal / "figures")
    rc, _, err = run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", cal, "--force")
    assert rc == 2 and "figures (a symbolic link)" in err
    assert (mine / "precious.txt").read_text() == "p"


def test_a_file_added_while_the_folder_is_written_is_not_lost(tmp_path):
    target = tmp_path / "cal"
    target.mkdir()  # empty: may be replaced
    with pytest.raises(UsageError, match="thesis.tex"):
        with folder_being_written(target, force=True, kind=CALIBRATION_FOLDER) as tmp:
            (tmp / "calibration.json").write_text("{}")
            (target / "thesis.tex").write_text("written meanwhile")
    assert (target / "thesis.tex").read_text() == "written meanwhile"
    assert not _hidden(tmp_path)


# ------------------------------------------------------------------ symbolic links

@pytest.mark.parametrize("force", [False, True])
def test_a_symlink_as_the_result_folder_is_refused_and_leaves_nothing(measured, tmp_path, run_cli,
                                                                      force):
    real = tmp_path / "real"
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", real)[0] == 0
    before = sorted(p.name for p in real.iterdir())
    link = tmp_path / "link"
    os.symlink(real, link)
    rc, _, err = run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", link,
                         *(["--force"] if force else []))
    assert rc == 2 and "is a symbolic link" in err and f"-o {real.resolve()}" in err, err
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert sorted(p.name for p in real.iterdir()) == before
    assert not _hidden(tmp_path)
    # The folder it points to is replaced as usual.
    assert run_cli("calibrate", "seed-hexapod", measured / "m.csv", "-o", real, "--force")[0] == 0
    assert not _hidden(tmp_path)


def test_a_symlink_is_refused_by_the_front_door_too(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "link")
    with pytest.raises(UsageError, match="symbolic link"):
        with folder_being_written(tmp_path / "link", force=True):
            raise AssertionError("not reached")
    assert _hidden(tmp_path) == [] and (tmp_path / "link").is_symlink()


def test_an_old_folder_that_cannot_be_removed_is_reported(tmp_path, monkeypatch):
    target = tmp_path / "cal"
    target.mkdir()
    monkeypatch.setattr(shutil, "rmtree", lambda *a, **k: None)  # e.g. a busy NFS file
    with pytest.warns(pincal.PincalWarning, match=r"could not be removed completely; remove .*\.old"):
        with folder_being_written(target, force=True) as tmp:
            (tmp / "x").write_text("new")
    assert (target / "x").read_text() == "new"


# ------------------------------------------------------------------ demo

def test_the_demo_folder_is_replaced_only_when_all_of_it_is_the_demos(demo_run, tmp_path,
                                                                      run_cli):
    from pincal.demo import DEMO_FOLDER

    out = tmp_path / "demo"
    shutil.copytree(demo_run[0], out)
    # What a user may add with pincal itself: the report, a validation, in a run folder too.
    assert run_cli("report", out, "--no-scene", "--force")[0] == 0  # the demo wrote one
    assert run_cli("report", out / "linf", "--no-scene")[0] == 0
    assert run_cli("validate", out / "ls", out / "validation_measurements.csv",
                   "-o", out / "ls" / "validation_again.json")[0] == 0
    assert check_folder_target(out, force=True, kind=DEMO_FOLDER) == out
    (out / "export" / "my_controller.cpp").write_text("int main() {}")
    rc, _, err = run_cli("demo", "-o", out, "--force", "--no-report")  # refused before the work
    assert rc == 2 and "export/my_controller.cpp" in err and "demo folder" in err, err
    assert (out / "export" / "my_controller.cpp").is_file()
    (out / "export" / "my_controller.cpp").unlink()
    (out / "ls" / "calibration.json").unlink()
    with pytest.raises(UsageError, match=r"ls/ \(no calibration.json or report.json"):
        check_folder_target(out, force=True, kind=DEMO_FOLDER)
