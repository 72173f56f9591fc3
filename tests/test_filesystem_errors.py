"""Failures at the file system are user errors: one line naming the path and the cause, a
documented exit code, and no partial output. Outputs never replace what is not a regular
file, with or without --force.

CI runs as root, where permissions do not stop a write: the failures are made with
monkeypatched OSErrors, a file-size limit (RLIMIT_FSIZE), device nodes and FIFOs made in
temporary folders, and a dropped user id where one can run Python.
"""

from __future__ import annotations

import errno
import os
import resource
import socket
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from pincal.exceptions import FileSystemError, ResourceError

POSES = "id,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\nA,1,2,3091.2,0.1,0.2,0.3\n" \
        "B,-5,4,3100,1,-1,2\nC,0,0,3080,0,0,-3\n"


@pytest.fixture()
def poses(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_text(POSES)
    return p


def _leftovers(folder: Path) -> list[str]:
    """Temporary files or folders of an atomic write that were not cleaned up."""
    return [p.name for p in folder.iterdir() if p.name.startswith(".")
            and (p.name.endswith(".tmp") or p.name.endswith(".old"))]


def _fail_on(monkeypatch, name: str, code: int, *, when=lambda *a: True):
    """Make ``os.NAME`` raise ``OSError(code)`` whenever ``when(*args)`` holds."""
    real = getattr(os, name)

    def fake(*args, **kwargs):
        if when(*args):
            raise OSError(code, os.strerror(code))
        return real(*args, **kwargs)

    monkeypatch.setattr(os, name, fake)


def _one_line_error(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if "error" in ln]
    assert len(lines) == 1, err
    assert "internal error" not in err and "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ writing a file

@pytest.mark.parametrize("code, words", [
    (errno.ENOSPC, "no space left on device (ENOSPC)"),
    (errno.EDQUOT, "(EDQUOT)"),
    (errno.EIO, "input/output error (EIO)"),
])
def test_a_failing_write_keeps_the_old_file(tmp_path, poses, run_cli, monkeypatch, code, words):
    out = tmp_path / "readings.csv"
    out.write_text("old content\n")
    _fail_on(monkeypatch, "fsync", code)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", out, "--force")
    line = _one_line_error(err)
    assert rc == FileSystemError.exit_code == 5
    assert f"{out}: cannot write: " in line and words in line
    assert out.read_text() == "old content\n" and not _leftovers(tmp_path)


@pytest.mark.parametrize("code, words", [
    (errno.EACCES, "permission denied (EACCES)"),
    (errno.EROFS, "read-only file system (EROFS)"),
])
def test_an_unwritable_folder_is_named(tmp_path, poses, run_cli, monkeypatch, code, words):
    out = tmp_path / "readings.csv"
    _fail_on(monkeypatch, "open", code, when=lambda path, *a: str(path).startswith(
        str(tmp_path / ".readings.csv.")))  # mkstemp's open of the temporary file
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", out)
    line = _one_line_error(err)
    assert rc == 5 and f"{out}: cannot write: {words}" in line
    assert not out.exists() and not _leftovers(tmp_path)


def test_a_missing_output_folder(tmp_path, poses, run_cli):
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "nowhere" / "r.csv")
    assert rc == 5 and "folder" in err and "does not exist" in _one_line_error(err)


def _run_limited(args, fsize: int, cwd: Path) -> subprocess.CompletedProcess:
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

    return subprocess.run([sys.executable, "-m", "pincal", *map(str, args)], cwd=cwd,
                          preexec_fn=limit, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})


def test_a_file_size_limit_is_a_user_error(tmp_path, seed_geometry):
    """RLIMIT_FSIZE (``ulimit -f``, prlimit --fsize) makes write() fail with EFBIG."""
    rng = np.random.default_rng(2)
    lim = seed_geometry.workspace_absolute()
    q = rng.uniform(lim[:, 0], lim[:, 1], (3000, 6))
    with open(tmp_path / "poses.csv", "w") as fh:
        fh.write("x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad\n")
        np.savetxt(fh, q, delimiter=",", fmt="%.17g")
    size = (tmp_path / "poses.csv").stat().st_size
    r = _run_limited(["ik", "seed-hexapod", "poses.csv", "-o", "readings.csv"], size // 4,
                     tmp_path)
    line = _one_line_error(r.stderr)
    assert r.returncode == 5, r.stderr
    assert "readings.csv: cannot write: file too large (EFBIG)" in line and "ulimit" in line
    assert not (tmp_path / "readings.csv").exists() and not _leftovers(tmp_path)
    # The same command without the limit works (the limit was the only problem).
    r = _run_limited(["ik", "seed-hexapod", "poses.csv", "-o", "readings.csv"],
                     resource.RLIM_INFINITY, tmp_path)
    assert r.returncode == 0 and (tmp_path / "readings.csv").stat().st_size > size // 4


# ----------------------------------------------------------- what an output may replace

def _make(kind: str, path: Path) -> object:
    if kind == "device":
        try:
            os.mknod(path, stat.S_IFCHR | 0o600, os.makedev(1, 3))  # a copy of /dev/null
        except PermissionError:
            pytest.skip("mknod needs root (CAP_MKNOD)")
    elif kind == "fifo":
        os.mkfifo(path)
    elif kind == "socket":
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(path))
        return s
    elif kind == "folder":
        path.mkdir()
    return None


@pytest.mark.parametrize("force", [False, True], ids=["plain", "force"])
@pytest.mark.parametrize("kind, words", [("device", "a character device"),
                                         ("fifo", "a FIFO (named pipe)"), ("socket", "a socket"),
                                         ("folder", "a folder")])
def test_outputs_never_replace_what_is_not_a_regular_file(tmp_path, poses, run_cli, kind, words,
                                                          force):
    # AF_UNIX paths are limited to ~108 bytes: a short folder for the socket.
    folder = Path(tempfile.mkdtemp(prefix="pc")) if kind == "socket" else tmp_path
    out = folder / "out.csv"
    keep = _make(kind, out)
    try:
        before = os.lstat(out)
        rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", out, *(["--force"] if force else []))
        line = _one_line_error(err)
        assert rc == 5 and f"{out}: is {words}, not a regular file" in line
        after = os.lstat(out)
        assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode)
        assert after.st_ino == before.st_ino and not _leftovers(folder)
    finally:
        if keep is not None:
            keep.close()


def test_a_symbolic_link_to_a_device_is_refused_even_with_force(tmp_path, poses, run_cli):
    dev = tmp_path / "null"
    _make("device", dev)
    (tmp_path / "out.csv").symlink_to(dev)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "out.csv", "--force")
    assert rc == 5 and "is a symbolic link to a character device" in _one_line_error(err)
    assert stat.S_ISCHR(os.lstat(dev).st_mode)


def test_a_dangling_symbolic_link_counts_as_existing(tmp_path, poses, run_cli):
    link = tmp_path / "out.csv"
    link.symlink_to(tmp_path / "missing-target.csv")
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", link)
    assert rc == 2 and "exists (a dangling symbolic link); pass --force" in _one_line_error(err)
    assert link.is_symlink() and not (tmp_path / "missing-target.csv").exists()
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", link, "--force")
    assert rc == 0, err
    # --force replaces the link itself, never writes through it.
    assert not link.is_symlink() and link.read_text().startswith("id,s1_mm")
    assert not (tmp_path / "missing-target.csv").exists()


def test_a_device_given_by_its_real_name_is_refused(poses, run_cli):
    """As root, --force once replaced /dev/null with a regular file."""
    before = os.lstat("/dev/null")
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", "/dev/null", "--force")
    assert rc == 5 and "/dev/null: is a character device" in err
    after = os.lstat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and after.st_ino == before.st_ino


# ------------------------------------------------------------------ reading

def test_an_unreadable_input_is_named(tmp_path, poses, run_cli, monkeypatch):
    from pincal.io import atomic

    real = open

    def refuse(path, *a, **k):
        if Path(path) == poses:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real(path, *a, **k)

    monkeypatch.setattr(atomic, "open", refuse, raising=False)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "r.csv")
    line = _one_line_error(err)
    assert rc == 5 and f"{poses}: cannot read: permission denied (EACCES)" in line
    assert not (tmp_path / "r.csv").exists()


def test_a_folder_given_as_input_is_an_input_error(tmp_path, run_cli):
    rc, _, err = run_cli("ik", "seed-hexapod", tmp_path, "-o", tmp_path / "r.csv")
    assert rc == 3 and "is a directory, expected a CSV file" in _one_line_error(err)


def test_any_other_os_error_is_still_a_file_system_error(tmp_path, poses, run_cli, monkeypatch):
    import pincal.cli.common as common

    def broken(spec):
        raise OSError(errno.EIO, os.strerror(errno.EIO), "/mnt/nfs/geometry.yaml")

    monkeypatch.setattr(common, "geometry_arg", broken)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "r.csv")
    line = _one_line_error(err)
    assert rc == 5 and "/mnt/nfs/geometry.yaml: cannot read or write: input/output error (EIO)" in line


_AS_NOBODY = """
import os, sys, json
import numpy as np
from pincal.cli import main
from pincal.exceptions import FileSystemError
from pincal.io.tables import ORIENTATION, POSITION, read_table, write_table
folder = sys.argv[1]
os.chdir(folder)
# Every lazy import once while still root (Python itself may be in a root-only folder).
write_table("warm.csv", [(c, np.full(3, 3000.0 if c == "z_mm" else 0.0))
                         for c in ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")])
read_table("warm.csv", required=[POSITION, ORIENTATION])
main(["check", "warm.csv"])
os.setegid(65534)
os.seteuid(65534)  # the kernel now checks permissions as user nobody
out = {}
try:
    write_table("ro/out.csv", [("x_mm", np.zeros(3)), ("y_mm", np.ones(3))])
except FileSystemError as err:
    out["write"] = [str(err), err.exit_code]
try:
    read_table("secret.csv", required=[POSITION])
except FileSystemError as err:
    out["read"] = [str(err), err.exit_code]
out["check"] = main(["check", "secret.csv"])
out["ro_empty"] = os.listdir("ro") == []
print(json.dumps(out))
"""


@pytest.mark.skipif(os.name != "posix" or os.geteuid() != 0, reason="needs root to drop the uid")
def test_permissions_as_an_unprivileged_user(capfd):
    """Real EACCES from the kernel: the process drops its effective uid to nobody (after its
    imports, so that a virtual environment only root can read does not matter)."""
    import json
    import shutil

    d = Path(tempfile.mkdtemp(prefix="pincal-perm-"))
    try:
        os.chmod(d, 0o755)
        (d / "secret.csv").write_text("x_mm,y_mm,z_mm\n1,2,3\n")
        os.chmod(d / "secret.csv", 0o600)
        (d / "ro").mkdir(mode=0o555)
        r = subprocess.run([sys.executable, "-c", _AS_NOBODY, str(d)], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        out = json.loads(r.stdout.strip().splitlines()[-1])
        assert out["write"] == ["ro/out.csv: cannot write: permission denied (EACCES); check the "
                                "permissions or write elsewhere", 5]
        assert out["read"] == ["secret.csv: cannot read: permission denied (EACCES); check the "
                               "permissions", 5]
        assert out["check"] == 5 and "secret.csv: cannot read: permission denied" in r.stderr
        assert out["ro_empty"]  # no temporary file left in the read-only folder
    finally:
        shutil.rmtree(d, ignore_errors=True)


# ------------------------------------------------------------------ memory

def test_out_of_memory_says_how_many_rows_and_what_to_do(tmp_path, poses, run_cli, monkeypatch):
    import pincal.mechanisms.hexapod.kinematics as kin

    def no_memory(*a, **k):
        raise MemoryError

    monkeypatch.setattr(kin, "inverse_kinematics", no_memory)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "r.csv")
    line = _one_line_error(err)
    assert rc == ResourceError.exit_code == 6
    assert f"out of memory while working on 3 rows of {poses}; nothing was written" in line
    assert "Split the input into smaller files" in line and not (tmp_path / "r.csv").exists()


# ------------------------------------------------------------------ result folders

def test_calibrate_on_a_full_disk_leaves_no_folder(tmp_path, run_cli, monkeypatch):
    assert run_cli("plan", "seed-hexapod", "--poses", "24", "--design", "random", "--seed", "1",
                   "-o", tmp_path / "p.csv")[0] == 0
    assert run_cli("simulate", "seed-hexapod", "seed-hexapod", tmp_path / "p.csv",
                   "-o", tmp_path / "m.csv")[0] == 0
    # The disk fills up after the first file of the calibration folder.
    count = {"n": 0}

    def full(fd):
        count["n"] += 1
        if count["n"] > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    rc, _, err = run_cli("calibrate", "seed-hexapod", tmp_path / "m.csv", "-o", tmp_path / "cal")
    line = _one_line_error(err)
    assert rc == 5 and f"{tmp_path / 'cal'}" in line and "(ENOSPC)" in line
    assert ".tmp" not in line  # named by its place in the result, not the temporary folder
    assert not (tmp_path / "cal").exists() and not _leftovers(tmp_path)


@pytest.mark.parametrize("failure", ["interrupt", "no space"])
def test_an_interrupted_study_leaves_no_folder(tmp_path, run_cli, monkeypatch, failure):
    import pincal.cli.study as study_cli

    monkeypatch.setattr(study_cli, "_run", lambda *a: [{"case": 0}])

    def write_some_then_fail(out, *a):
        (out / "study.csv").write_text("case\n0\n")
        if failure == "interrupt":
            raise KeyboardInterrupt
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "summary.csv"))

    monkeypatch.setattr(study_cli, "_write", write_some_then_fail)
    rc, _, err = run_cli("study", "--quick", "-o", tmp_path / "s", "--no-progress")
    if failure == "interrupt":
        assert rc == 130 and "interrupted; no partial output was written" in err
    else:
        assert rc == 5 and f"{tmp_path / 's' / 'summary.csv'}: cannot write" in _one_line_error(err)
    assert not (tmp_path / "s").exists() and not _leftovers(tmp_path)


def test_study_replaces_only_a_previous_study(tmp_path, run_cli, monkeypatch):
    import pincal.cli.study as study_cli

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("my own files")
    monkeypatch.setattr(study_cli, "_run", lambda *a: (_ for _ in ()).throw(AssertionError))
    rc, _, err = run_cli("study", "--quick", "-o", mine, "--force")
    assert rc == 2 and "holds files that are not a pincal result" in err
    assert (mine / "notes.txt").read_text() == "my own files"


# ------------------------------------------------------------------ certify

@pytest.fixture(scope="module")
def certified(tmp_path_factory):
    from pincal.cli import main

    d = tmp_path_factory.mktemp("fs-cert")
    assert main(["plan", "seed-hexapod", "--poses", "48", "--design", "random", "--seed", "4",
                 "-o", str(d / "p.csv")]) == 0
    assert main(["perturb", "seed-hexapod", "--sigma-mm", "0.1", "--seed", "3",
                 "-o", str(d / "actual.yaml")]) == 0
    assert main(["simulate", "seed-hexapod", str(d / "actual.yaml"), str(d / "p.csv"),
                 "--noise-mm", str(0.01 / np.sqrt(3)), "--noise-distribution", "uniform",
                 "-o", str(d / "m.csv")]) == 0
    assert main(["calibrate", "seed-hexapod", str(d / "m.csv"), "-o", str(d / "cal")]) == 0
    args = ["certify", str(d / "cal"), "--instrument", "points", "--instrument-bound-mm", "0.01",
            "--measurements",
            str(d / "m.csv"), "--samples", "100", "--map-resolution", "3", "--no-proof"]
    assert main(args) == 0
    return d, args


@pytest.mark.parametrize("failing", ["certificate.json", "map"])
def test_certify_writes_each_file_atomically_and_the_record_last(certified, run_cli, monkeypatch,
                                                                 failing):
    d, args = certified
    cal = d / "cal"
    record = (cal / "certificate.json").read_bytes()
    maps = {p.name: p.read_bytes() for p in cal.glob("*.png")}
    assert maps  # the first run wrote maps
    seen = []

    def replace(src, dst, *, real=os.replace):
        name = Path(dst).name
        seen.append(name)
        if (failing == "map" and name.endswith(".png")) or name == failing:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    rc, _, err = run_cli(*args[:1], *args[1:], "--force")
    line = _one_line_error(err)
    assert rc == 5 and "(ENOSPC)" in line
    # The record is the last file: when anything failed it is the old one, byte for byte.
    assert (cal / "certificate.json").read_bytes() == record
    if failing == "map":
        assert "certificate.json" not in seen
    else:
        assert all(n.endswith(".png") for n in seen[:-1]) and len(seen) == len(maps) + 1
    assert not _leftovers(cal)


def test_exit_codes_are_documented_in_help_and_readme(run_cli):
    from pincal.cli import EXIT_CODES

    code, out, _ = run_cli("--help")
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    text = " ".join(out.split())
    assert code == 0 and " ".join(EXIT_CODES.split()) in text
    for n, cls in ((5, FileSystemError), (6, ResourceError)):
        assert cls.exit_code == n and f" {n} " in EXIT_CODES
        assert f" {n} a file could not" in readme or f" {n} out" in readme.replace("\n", " ")


def test_a_200000_digit_field_is_an_input_error(tmp_path, run_cli):
    """It was an "internal error" (the csv module's field size limit)."""
    p = tmp_path / "huge.csv"
    p.write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1,2,3091,0,0,0\n"
                 "1," + "7" * 200_000 + ",3091,0,0,0\n")
    for cmd in (["ik", "seed-hexapod", p, "-o", tmp_path / "r.csv"], ["check", p]):
        rc, _, err = run_cli(*cmd)
        assert rc == 3 and f"{p}, row 2" in _one_line_error(err), err
    assert not (tmp_path / "r.csv").exists()


def test_out_of_memory_while_reading_names_the_file_and_its_size(tmp_path, poses, run_cli,
                                                                monkeypatch):
    import numpy as np

    def no_memory(*a, **k):
        raise MemoryError

    monkeypatch.setattr(np, "loadtxt", no_memory)
    rc, _, err = run_cli("ik", "seed-hexapod", poses, "-o", tmp_path / "r.csv")
    line = _one_line_error(err)
    assert rc == 6 and f"out of memory while reading {poses} (0 MB); nothing was written" in line


def test_a_missing_input_file_exits_5_naming_it(tmp_path, poses, run_cli):
    """The README's exit codes: 5 when a file could not be read, a missing one included
    (it exited 3, the code of a file whose content is invalid)."""
    seed = Path(__file__).resolve().parent.parent / "pincal" / "presets" / "seed-hexapod.yaml"
    meas, cal, geometry = (tmp_path / n for n in ("no-meas.csv", "no-cal", "no-geometry.yaml"))
    for missing, args in (
            (meas, ("calibrate", "seed-hexapod", meas, "-o", tmp_path / "cal")),
            (meas, ("check", meas)),
            (meas, ("validate", seed, meas, "--nominal", "seed-hexapod")),
            (cal, ("certify", cal)),
            (cal / "calibration.json", ("validate", cal / "calibration.json", poses)),
            (geometry, ("calibrate", geometry, poses, "-o", tmp_path / "cal")),
            (geometry, ("check", geometry)),
            (cal, ("report", cal))):
        rc, _, err = run_cli(*args)
        line = _one_line_error(err)
        assert rc == 5 and f"{missing}: " in line and "not found" in line, (args, rc, line)
    assert not (tmp_path / "cal").exists()
