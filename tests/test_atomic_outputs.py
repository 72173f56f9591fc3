"""Every output of certify, report and export appears whole or not at all, and a previous
version of a result folder left behind by an incomplete replacement is named."""

from __future__ import annotations

import errno
import os
import warnings

import pytest

import pincal


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    robot = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(robot, errors="table4")
    poses = pincal.plan(robot, 20, design="random", seed=3).poses
    meas = pincal.simulate(robot, actual, poses, instrument="pose", noise=1e-6, seed=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        return pincal.calibrate(robot, meas, method="ls")


def _no_space(fd):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("command, outputs", [
    (("report", "{cal}", "--no-scene"), ["report.html"]),
    (("export", "{cal}", "--urdf", "{tmp}/robot.urdf", "--control", "{tmp}/control.json"),
     ["../robot.urdf", "../robot.closures.yaml", "../control.json"]),
    (("certify", "{cal}", "--samples", "200", "--no-proof", "--map-resolution", "8"),
     ["certificate.json", "certificate_map_xy.png"]),
])
def test_a_full_disk_leaves_no_partial_output(calibration, tmp_path, run_cli, monkeypatch,
                                              command, outputs):
    """Every file is written to a temporary sibling, fsynced, renamed: a write that fails at
    the fsync (no space left) leaves neither the file nor a temporary beside it."""
    folder = calibration.write(tmp_path / "cal")
    before = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}
    monkeypatch.setattr(os, "fsync", _no_space)
    args = [a.format(cal=folder, tmp=tmp_path) for a in command]
    code, _, err = run_cli(*args)
    assert code == 5 and "no space left" in err.lower(), err
    for name in outputs:
        assert not (folder / name).resolve().exists(), name
    after = {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}
    # report makes its (empty) figures folder before the first figure fails.
    figures = {p for p in after - before if p.name == "figures" and not any((tmp_path / p).iterdir())}
    assert after - before - figures == set(), sorted(map(str, after - before))
    # With the disk back, the same command writes them whole.
    monkeypatch.undo()
    code, _, err = run_cli(*args)
    assert code == 0, err
    for name in outputs:
        assert (folder / name).resolve().stat().st_size > 0, name


def test_a_previous_folder_left_behind_is_named(calibration, tmp_path, run_cli):
    folder = calibration.write(tmp_path / "cal")
    old = tmp_path / ".cal.0123456789ab.old"
    old.mkdir()
    (old / "calibration.json").write_text("{}")
    with pytest.warns(pincal.PincalWarning, match=r"\.cal\.0123456789ab\.old: a previous "
                                                  r"version of cal left behind"):
        pincal.Calibration.read(folder)
    # Writing the folder again says it too (and leaves the user's decision to them).
    with pytest.warns(pincal.PincalWarning, match=r"rm -r .*\.cal\.0123456789ab\.old"):
        calibration.write(folder, force=True)
    assert old.is_dir()
    # Nothing else is mistaken for one.
    (tmp_path / ".calx.0123456789ab.old").mkdir()
    (tmp_path / ".cal.notrandom.old").mkdir()
    from pincal.io.folders import leftover_folders

    assert leftover_folders(folder) == [old]
