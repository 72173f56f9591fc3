"""What produced a result: pincal version, inputs' checksums, options, time."""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pincal import __version__

__all__ = ["sha256_file", "provenance"]


def sha256_file(path: str | os.PathLike[str]) -> str:
    from pincal.exceptions import FileSystemError

    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError as err:
        raise FileSystemError.from_os_error(err, path, "read") from None
    return h.hexdigest()


def provenance(inputs: Mapping[str, str | os.PathLike[str] | Mapping[str, Any] | None] | None = None,
               **options: Any) -> dict[str, Any]:
    """A JSON-able record: version, platform, time, each input's path and SHA-256, options.

    An input is a path (hashed now) or a mapping ``{"path": ..., "sha256": ...}`` (the
    checksum of the bytes that were parsed, as :class:`~pincal.measurements.Measurements`
    keeps it).
    """
    files: dict[str, Any] = {}
    for role, path in (inputs or {}).items():
        if path is None:
            continue
        if isinstance(path, Mapping):
            files[role] = {"path": str(path.get("path")), "sha256": path.get("sha256")}
            continue
        p = Path(path)
        files[role] = {"path": str(p), "sha256": sha256_file(p) if p.is_file() else None}
    import numpy
    import pinocchio

    return {
        "pincal_version": __version__,
        "python": sys.version.split()[0],
        "numpy": numpy.__version__,
        "pinocchio": pinocchio.__version__,
        "platform": platform.platform(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "inputs": files,
        "options": {k: v for k, v in options.items()},
    }
