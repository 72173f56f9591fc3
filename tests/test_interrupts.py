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


def _run_and_kill(big_poses, out, sig):
    """Start `pincal ik`, send `sig` as soon as its temporary output file appears."""
    proc = subprocess.Popen([sys.executable, "-m", "pincal", "ik", "seed-hexapod", str(big_poses),
                             "-o", str(out), "--force"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    seen_tmp = False
    while proc.poll() is None and time.time() < deadline:
        if any(p.name.startswith(f".{out.name}.") and p.name.endswith(".tmp") for p in out.parent.iterdir()):
            seen_tmp = True
            proc.send_signal(sig)
            break
        time.sleep(0.001)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err.decode(), seen_tmp


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_killed_mid_write_leaves_old_or_complete_output(big_poses, tmp_path, sig):
    out = tmp_path / "readings.csv"
    out.write_text("old content\n")
    code, err, seen_tmp = _run_and_kill(big_poses, out, sig)
    assert seen_tmp, "the run finished before its output was being written"
    text = out.read_text()
    if text != "old content\n":
        # Only possible if the rename happened before the signal: then the file is complete.
        lines = text.strip().splitlines()
        assert lines[0].startswith("s1_m") and len(lines) == ROWS + 1
    if sig == signal.SIGINT:
        assert code == 130 and "interrupted" in err
        leftovers = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers  # an interrupt also removes the temporary file


def test_a_complete_run_replaces_the_file(big_poses, tmp_path):
    out = tmp_path / "readings.csv"
    out.write_text("old content\n")
    r = subprocess.run([sys.executable, "-m", "pincal", "ik", "seed-hexapod", str(big_poses),
                        "-o", str(out), "--force"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(out.read_text().strip().splitlines()) == ROWS + 1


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
