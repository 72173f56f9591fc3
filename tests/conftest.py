"""Shared fixtures: the seed geometry, seeded random poses, a CLI runner."""

from __future__ import annotations

import numpy as np
import pytest

from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.geometry_file import load_geometry


@pytest.fixture(scope="session")
def seed_geometry() -> HexapodGeometry:
    return load_geometry("seed-hexapod")


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory):
    """``pincal demo`` (seed 0, no HTML report) run once per session: (folder, summary)."""
    from pincal.demo import run_demo

    out = tmp_path_factory.mktemp("golden") / "demo"
    summary = run_demo(out, echo=lambda *a: None, report=False)
    return out, summary


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


def random_poses(geometry: HexapodGeometry, n: int, rng: np.random.Generator) -> np.ndarray:
    """Uniform random poses inside the geometry's workspace box [m, rad]."""
    lim = geometry.workspace_absolute()
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))


@pytest.fixture()
def run_cli(capsys):
    """Run ``pincal ARGS`` in-process; return (exit code, stdout, stderr)."""
    from pincal.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse usage errors
            code = int(exc.code or 0)
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
