"""The README's shell walkthroughs run as written, in order, in a fresh folder.

Every ```bash block of README.md except the install commands is run with
``bash -e`` in a temporary folder that holds a copy of ``examples/`` (the
campaign example's files), with this Python's ``pincal`` first on the PATH.
A README step that was never run cannot ship again.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def shell_blocks() -> list[tuple[int, str]]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    out = []
    for m in re.finditer(r"```bash\n(.*?)```", text, re.S):
        block = m.group(1)
        if "pip install" in block:  # the install commands: run by .ci/run itself
            continue
        out.append((text[: m.start()].count("\n") + 1, block))
    return out


def test_the_readme_has_walkthroughs():
    assert len(shell_blocks()) >= 3


@pytest.mark.slow
def test_every_readme_shell_block_runs_in_order(tmp_path):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    env = dict(os.environ)
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env.pop("PINCAL_DEBUG", None)
    for line, block in shell_blocks():
        r = subprocess.run(["bash", "-e", "-c", block], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, (f"README.md line {line}: the block failed (exit "
                                   f"{r.returncode}):\n{block}\n--- stderr ---\n{r.stderr[-3000:]}")
        assert "internal error" not in r.stderr, r.stderr
    assert (tmp_path / "cal" / "calibration.json").is_file()
    assert (tmp_path / "cal-linf" / "validation.json").is_file()


@pytest.mark.slow
def test_the_campaign_numbers_the_readme_quotes(tmp_path):
    """The README's campaign paragraph quotes the raw and registered validation RMS and
    how far the tracker moved: they are what the example gives."""
    import numpy as np

    import pincal

    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    m = re.search(r"the raw validation says ([\d.]+) mm RMS — almost all of it the bump of the "
                  r"tracker \(([\d.]+) mm and ([\d.]+)°.*?and the registered one ([\d.]+) mm", text)
    assert m, "the README's campaign paragraph changed: update this test"
    raw, moved, turned, registered = map(float, m.groups())
    ex = ROOT / "examples" / "campaign"
    geometry = pincal.load_geometry(ex / "hexapod.yaml")
    with pytest.warns(pincal.PincalWarning, match="outlier"):
        cal = pincal.calibrate(geometry, [pincal.read_measurements(ex / f, geometry)
                                          for f in ("day1.csv", "day2.csv")],
                               method="ls", gains=True, unknown_frames=("instrument", "target"),
                               outliers="exclude")
    v = pincal.validate(cal, pincal.read_measurements(ex / "check.csv", geometry),
                        register="instrument")
    digits = lambda x: 0.5 * 10 ** -(len(str(x).split(".")[1]))  # noqa: E731
    assert abs(v.after.position_rms * 1e3 - raw) <= digits(raw)
    assert abs(v.after_registered.position_rms * 1e3 - registered) <= digits(registered)
    s = v.registration["sessions"]["day2"]
    assert abs(s["moved_m"] * 1e3 - moved) <= digits(moved)
    assert abs(np.degrees(s["turned_rad"]) - turned) <= digits(turned)
