"""Killing a run mid-write leaves the old output or the new one, never a partial file;
no command opens a network listener."""

import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

ROWS = 30_000


@pytest.fixture(scope="module")
def big_poses(tmp_path_factory, seed_geometry):
    rng = np.random.default_rng(1)
    lim = seed_geometry.workspace_absolute()
    q = rng.uniform(lim[:, 0], lim[:, 1], (ROWS, 6))
    path = tmp_path_factory.mktemp("big") / "poses.csv"
    with open(path, "w") as fh:
        fh.write("x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad\n")
        np.savetxt(fh, q, delimiter=",", fmt="%.17g")
    return path


def _run_and_kill(cmd, out, sig):
    """Start ``cmd``; send ``sig`` as soon as it starts writing ``out``: its temporary file
    appears, or ``out`` itself changes (a writer that is not atomic)."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    seen_write = False
    while proc.poll() is None and time.time() < deadline:
        tmp = any(p.name.startswith(f".{out.name}.") and p.name.endswith(".tmp")
                  for p in out.parent.iterdir())
        if tmp or out.stat().st_size != len(OLD):
            seen_write = True
            proc.send_signal(sig)
            break
        time.sleep(0.0005)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.decode(), seen_write


OLD = "old content\n"


def _outcome(out) -> str:
    """"old", "complete" (the header and every row) or "partial"."""
    text = out.read_text()
    if text == OLD:
        return "old"
    lines = text.splitlines()
    complete = (text.endswith("\n") and len(lines) == ROWS + 1 and lines[0].startswith("s1_m")
                and all(ln.count(",") == 5 for ln in lines[1:]))
    return "complete" if complete else "partial"


def _ik(big_poses, out):
    return [sys.executable, "-m", "pincal", "ik", "seed-hexapod", str(big_poses), "-o", str(out),
            "--force"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_killed_mid_write_leaves_old_or_complete_output(big_poses, tmp_path, sig):
    out = tmp_path / "readings.csv"
    out.write_text(OLD)
    code, err, seen_write = _run_and_kill(_ik(big_poses, out), out, sig)
    assert seen_write, "the run finished before its output was being written"
    outcome = _outcome(out)
    assert outcome in ("old", "complete"), outcome
    if sig == signal.SIGINT:
        if outcome == "old":
            assert code == 130 and "interrupted" in err
        else:
            # The rename happened before the signal landed: the new file is whole, and the
            # run either finished (0) or was interrupted on its way out (130).
            assert code in (0, 130), (code, err)
        leftovers = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers  # an interrupt also removes the temporary file


def test_the_kill_harness_catches_a_writer_that_is_not_atomic(tmp_path):
    """The test above is not vacuous: the same harness, on a writer that writes its output in
    place, finds a partial file."""
    out = tmp_path / "readings.csv"
    out.write_text(OLD)
    writer = (f"import time\nwith open({str(out)!r}, 'w') as fh:\n"
              "    fh.write('s1_m,s2_m,s3_m,s4_m,s5_m,s6_m\\n')\n"
              f"    for k in range({ROWS}):\n"
              "        fh.write('1,2,3,4,5,6\\n'); fh.flush()\n")
    _, _, seen_write = _run_and_kill([sys.executable, "-c", writer], out, signal.SIGKILL)
    assert seen_write and _outcome(out) == "partial"


def test_a_complete_run_replaces_the_file(big_poses, tmp_path):
    out = tmp_path / "readings.csv"
    out.write_text("old content\n")
    r = subprocess.run([sys.executable, "-m", "pincal", "ik", "seed-hexapod", str(big_poses),
                        "-o", str(out), "--force"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(out.read_text().strip().splitlines()) == ROWS + 1


@pytest.mark.slow
def test_report_and_demo_open_no_network_listener(tmp_path, monkeypatch):
    """meshcat's server binds every interface: pincal must never start it."""
    calls = []
    real_bind, real_listen = socket.socket.bind, socket.socket.listen

    def bind(self, address):
        calls.append(("bind", address))
        return real_bind(self, address)

    def listen(self, *args):
        calls.append(("listen", args))
        return real_listen(self, *args)

    monkeypatch.setattr(socket.socket, "bind", bind)
    monkeypatch.setattr(socket.socket, "listen", listen)
    started = []
    import meshcat.servers.zmqserver as zs

    monkeypatch.setattr(zs, "start_zmq_server_as_subprocess",
                        lambda *a, **k: started.append(a) or (_ for _ in ()).throw(RuntimeError))
    from pincal.demo import run_demo

    run_demo(tmp_path / "d", echo=lambda *a: None)
    listening = [c for c in calls if c[0] == "listen"]
    non_loopback = [c for c in calls if c[0] == "bind" and isinstance(c[1], tuple)
                    and c[1][0] not in ("127.0.0.1", "::1", "localhost")]
    assert not listening and not non_loopback and not started
    assert (tmp_path / "d" / "scene.html").stat().st_size > 100_000
