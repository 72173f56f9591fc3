"""The skip mark of tests that need example-robot-data's URDFs (the ur5 and panda presets)."""

from __future__ import annotations

from importlib import metadata

import pytest


def _erd_installed() -> bool:
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        return False
    return True


needs_erd = pytest.mark.skipif(not _erd_installed(), reason="example-robot-data is not installed "
                               "(pip install 'pincal[robots]')")
