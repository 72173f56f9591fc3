"""Versioned JSON records: one file per result (calibration, validation, certificate).

A record is a JSON object whose ``schema`` names its kind and version
(``pincal.calibration/1``). :func:`write_record` writes it atomically, with no
NaN or infinity (JSON has none: a missing value is ``null``);
:func:`read_record` reads it back and refuses a file of another kind or
version with a message that names both.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pincal.exceptions import InputError, MissingFileError
from pincal.io.atomic import atomic_write

__all__ = ["write_record", "read_record", "MAX_RECORD_BYTES"]

#: Records larger than this are refused (a calibration of 100,000 poses is ~30 MB).
MAX_RECORD_BYTES = 512 * 1024 * 1024


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as JSON numbers and lists."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def write_record(path: str | os.PathLike[str], schema: str, content: Mapping[str, Any]) -> Path:
    """Write ``{"schema": schema, **content}`` to ``path`` atomically."""
    data = {"schema": schema, **content}
    try:
        text = json.dumps(data, indent=1, allow_nan=False, default=_plain)
    except ValueError as err:  # a NaN or infinity: a bug in the caller, not the user's data
        raise ValueError(f"{path}: record {schema} holds a non-finite number ({err})") from err
    return atomic_write(path, text + "\n")


def read_record(path: str | os.PathLike[str], schema: str) -> dict[str, Any]:
    """The record at ``path``, which must have ``schema`` (kind and version)."""
    p = Path(path)
    if not p.is_file():
        if not p.exists():
            raise MissingFileError(source=str(p))
        raise InputError("is not a file", source=str(p))
    size = p.stat().st_size
    if size > MAX_RECORD_BYTES:
        raise InputError(f"file is {size / 1e6:.0f} MB, above the {MAX_RECORD_BYTES / 1e6:.0f} MB "
                         "limit of a record", source=str(p))
    try:
        from pincal.io.atomic import read_bytes

        data = json.loads(read_bytes(p).decode("utf-8"))
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text (byte {err.start})", source=str(p)) from None
    except json.JSONDecodeError as err:
        raise InputError(f"not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})",
                         source=str(p)) from None
    if not isinstance(data, dict):
        raise InputError(f"expected a JSON object with schema {schema!r}", source=str(p))
    found = data.get("schema")
    if found != schema:
        kind = schema.split("/")[0]
        if isinstance(found, str) and found.split("/")[0] == kind:
            raise InputError(f"schema {found!r}: this pincal reads {schema!r} (a record written by "
                             "another pincal version); recompute it with this version",
                             source=str(p))
        raise InputError(f"schema {found!r}: expected a {schema!r} record", source=str(p))
    return data
