"""CSV tables whose headers carry units: ``x_mm, roll_deg, s1_mm, ...``.

A table has *quantity columns* -- a known quantity name, an underscore and a
unit (``x_mm``) -- and *pass-through columns* (an id, a note) that pincal
copies verbatim to its outputs. Quantity columns come in groups (the position
``x, y, z``; the orientation ``roll, pitch, yaw``; the readings ``s1..s6``);
all columns of a group share one unit. Values are returned in SI (m, rad).

Files are UTF-8 (a byte-order mark is accepted), comma separated, with Unix or
Windows line ends; lines starting with ``#`` are comments. Every error names
the file, the 1-based data row and the column.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError
from pincal.io.atomic import atomic_open, check_writable
from pincal.units import ANGLE_UNITS, LENGTH_UNITS, to_si

__all__ = [
    "ColumnGroup",
    "Table",
    "POSITION",
    "ORIENTATION",
    "READINGS",
    "QUATERNION",
    "ROTATION_MATRIX",
    "ROTATION_VECTOR",
    "readings_group",
    "read_table",
    "write_table",
    "format_number",
    "MAX_TABLE_BYTES",
]

#: Files larger than this are refused with a message (override per call).
MAX_TABLE_BYTES = 512 * 1024 * 1024

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


@dataclass(frozen=True)
class ColumnGroup:
    """Columns that form one quantity and share one unit.

    ``kind`` is ``"length"`` or ``"angle"``; ``units`` lists the accepted unit
    suffixes with their SI size (defaults to the kind's units). A group with a
    custom ``units`` map (an actuator reading in revolutions) converts with
    that map instead.
    """

    name: str
    columns: tuple[str, ...]
    kind: str
    units: dict[str, float] | None = None

    def unit_map(self) -> dict[str, float]:
        if self.units is not None:
            return self.units
        if self.kind == "unitless":
            return {}
        return dict(LENGTH_UNITS) if self.kind == "length" else dict(ANGLE_UNITS)

    @property
    def unitless(self) -> bool:
        """Columns named without a unit suffix (quaternion, rotation matrix entries)."""
        return self.kind == "unitless"


POSITION = ColumnGroup("position", ("x", "y", "z"), "length")
ORIENTATION = ColumnGroup("orientation", ("roll", "pitch", "yaw"), "angle")
READINGS = ColumnGroup("readings", tuple(f"s{i}" for i in range(1, 7)), "length")
#: Orientation as a unit quaternion; the column names say which is which, in any order.
QUATERNION = ColumnGroup("quaternion", ("qw", "qx", "qy", "qz"), "unitless")
#: Orientation as a rotation matrix, row-major entries r11 ... r33.
ROTATION_MATRIX = ColumnGroup("rotation_matrix",
                              tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)), "unitless")
#: Orientation as a rotation vector (axis times angle), as trackers and robot controllers
#: write ``rx, ry, rz`` with an angle unit.
ROTATION_VECTOR = ColumnGroup("rotation_vector", ("rx", "ry", "rz"), "angle")


def readings_group(unit: str) -> ColumnGroup:
    """The readings columns for readings in ``unit``: any length unit for length readings,
    exactly ``unit`` for revolutions, counts and the like."""
    if unit in LENGTH_UNITS or unit == "m":
        return READINGS
    return ColumnGroup("readings", READINGS.columns, "reading", {unit: 1.0})

#: Every quantity name pincal knows, so that a near-miss is an error, not an extra column.
_KNOWN_QUANTITIES = {"x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz", "rx", "ry",
                     "rz"} | {
    f"s{i}" for i in range(1, 13)
} | {f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)}


@dataclass
class Table:
    """A parsed table: SI values per group, pass-through columns, and provenance."""

    source: str
    n_rows: int
    values: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    passthrough: dict[str, list[str]] = field(default_factory=dict)
    header: list[str] = field(default_factory=list)
    #: SHA-256 of the bytes parsed (``None`` for a table given as text).
    checksum: str | None = None

    def passthrough_columns(self) -> list[tuple[str, list[str]]]:
        return list(self.passthrough.items())


def _table_limit() -> int:
    env = os.environ.get("PINCAL_MAX_TABLE_MB")
    if env:
        try:
            return int(float(env) * 1024 * 1024)
        except ValueError:
            raise InputError(
                f"PINCAL_MAX_TABLE_MB={env!r} is not a number of megabytes"
            ) from None
    return MAX_TABLE_BYTES


def _split_column(name: str) -> tuple[str, str] | None:
    if "_" not in name:
        return None
    base, unit = name.rsplit("_", 1)
    return base, unit


def _colspec(g: ColumnGroup) -> list[str]:
    return list(g.columns) if g.unitless else [f"{c}_<unit>" for c in g.columns]


def _near_misses(missing: Sequence[str], header: Sequence[str]) -> str:
    hints = []
    for h in header:
        parts = _split_column(h)
        base = parts[0] if parts else h
        if base.lower() in missing and base not in missing:
            hints.append(f"{h!r} (quantity names are lower case: {base.lower()}_<unit>)")
        elif base in missing and parts is None:
            hints.append(f"{h!r} (the unit is missing: {base}_mm, {base}_deg, ...)")
    return f"; found {', '.join(hints)}" if hints else ""


def _parse_float(text: str, *, source: str, row: int, column: str) -> float:
    s = text.strip()
    if s == "":
        raise InputError("empty value; expected a number", source=source, row=row, column=column)
    if not _NUMBER.match(s):
        low = s.lower()
        if low in {"nan", "+nan", "-nan", "inf", "+inf", "-inf", "infinity", "-infinity"}:
            raise InputError(
                f"value {s!r} is not finite; expected a finite number",
                source=source,
                row=row,
                column=column,
            )
        raise InputError(
            f"value {s!r} is not a number (use '.' as decimal point, no thousands separators)",
            source=source,
            row=row,
            column=column,
        )
    v = float(s)
    if not math.isfinite(v):
        raise InputError(
            f"value {s!r} overflows a double; expected a finite number",
            source=source,
            row=row,
            column=column,
        )
    return v


def _sniff_delimiter_problem(header_line: str) -> str | None:
    if "," in header_line:
        return None
    for delim, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if delim in header_line:
            return name
    return None


def read_table(
    path: str | os.PathLike[str],
    *,
    required: Sequence[ColumnGroup],
    optional: Sequence[ColumnGroup] = (),
    alternatives: Sequence[Sequence[ColumnGroup]] = (),
    max_bytes: int | None = None,
    text: str | None = None,
) -> Table:
    """Read a unit-suffixed CSV file.

    Parameters
    ----------
    path:
        The file to read (used in messages when ``text`` is given instead).
    required:
        Groups that must be present, complete.
    optional:
        Groups that may be present; if one column of a group is present, all are.
    alternatives:
        Sets of groups of which exactly one must be present (orientation as
        RPY angles or as a quaternion, say).
    max_bytes:
        Refuse larger files (default :data:`MAX_TABLE_BYTES`).
    text:
        Parse this string instead of reading ``path``.
    """
    source = str(path)
    limit = _table_limit() if max_bytes is None else max_bytes
    if text is None:
        p = Path(path)
        if not p.exists():
            raise InputError("file not found", source=source)
        if p.is_dir():
            raise InputError("is a directory, expected a CSV file", source=source)
        size = p.stat().st_size
        if size > limit:
            raise InputError(
                f"file is {size / 1e6:.1f} MB, above the {limit / 1e6:.0f} MB limit for a table; "
                "split it or raise the limit (max_bytes / PINCAL_MAX_TABLE_MB)",
                source=source,
            )
        raw = p.read_bytes()
    else:
        raw = text.encode("utf-8")
    try:
        content = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(
            f"not UTF-8 text (byte {err.start}); save the CSV as UTF-8", source=source
        ) from None
    if "\x00" in content:
        raise InputError("contains NUL bytes; not a text CSV file", source=source)

    lines = content.splitlines()
    # Comments and leading blank lines before the header.
    body: list[tuple[int, str]] = [
        (i + 1, ln) for i, ln in enumerate(lines) if not ln.lstrip().startswith("#")
    ]
    while body and body[0][1].strip() == "":
        body.pop(0)
    # Trailing blank lines are tolerated; blank lines inside the data are not.
    while body and body[-1][1].strip() == "":
        body.pop()
    if not body:
        raise InputError("file is empty; expected a header line and data rows", source=source)

    header_line = body[0][1]
    problem = _sniff_delimiter_problem(header_line)
    if problem is not None:
        raise InputError(
            f"header is separated by {problem}; pincal tables are comma-separated "
            f"(header {header_line[:60]!r})",
            source=source,
        )
    groups_all = list(required) + list(optional) + [g for alt in alternatives for g in alt]

    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in body)), skipinitialspace=True)
    rows = list(reader)
    header = [h.strip() for h in rows[0]]
    data_rows = rows[1:]
    line_numbers = [ln for ln, _ in body[1:]]

    # Classify columns.
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        if h == "":
            raise InputError(f"header column {j + 1} is empty; every column needs a name",
                             source=source)
        if h in seen:
            raise InputError(f"column {h!r} appears twice in the header (columns {seen[h] + 1} "
                             f"and {j + 1})", source=source)
        seen[h] = j

    group_cols: dict[str, tuple[ColumnGroup, dict[str, tuple[int, str]]]] = {}
    claimed: set[int] = set()
    for g in groups_all:
        found: dict[str, tuple[int, str]] = {}
        for c in g.columns:
            matches = []
            for j, h in enumerate(header):
                if g.unitless:
                    if h == c:
                        matches.append((j, ""))
                    continue
                parts = _split_column(h)
                if parts is not None and parts[0] == c:
                    matches.append((j, parts[1]))
            if len(matches) > 1:
                names = ", ".join(header[j] for j, _ in matches)
                raise InputError(f"quantity {c!r} is given twice ({names}); keep one column",
                                 source=source)
            if matches:
                found[c] = matches[0]
        if found:
            group_cols[g.name] = (g, found)
            claimed.update(j for j, _ in found.values())

    values: dict[str, NDArray[np.float64]] = {}
    units: dict[str, str] = {}

    def check_group(g: ColumnGroup, must: bool) -> bool:
        if g.name not in group_cols:
            if must:
                missing = ", ".join(_colspec(g))
                raise InputError(
                    f"missing {g.name} columns {missing}; header has {', '.join(header)}"
                    + _near_misses(list(g.columns), header),
                    source=source,
                )
            return False
        _, found = group_cols[g.name]
        missing = [c for c in g.columns if c not in found]
        if missing:
            raise InputError(
                f"{g.name} columns incomplete: missing "
                + ", ".join(c if g.unitless else f"{c}_<unit>" for c in missing)
                + _near_misses(missing, header),
                source=source,
            )
        umap = g.unit_map()
        unit_set = {u for _, u in found.values()}
        if g.unitless:
            return True
        for c, (_, u) in found.items():
            if u not in umap:
                hint = ""
                if g.kind == "reading":
                    hint = (" (the geometry's actuators report readings in "
                            f"{', '.join(umap)}; see its 'actuators:' block)")
                raise InputError(
                    f"column {c}_{u}: unknown {g.kind} unit {u!r}; valid: {', '.join(umap)}{hint}",
                    source=source,
                )
        if len(unit_set) > 1:
            cols = ", ".join(header[j] for j, _ in found.values())
            raise InputError(
                f"{g.name} columns mix units ({cols}); use one unit for the group",
                source=source,
            )
        return True

    present = []
    for g in required:
        check_group(g, True)
        present.append(g)
    for g in optional:
        if check_group(g, False):
            present.append(g)
    for alt in alternatives:
        got = [g for g in alt if g.name in group_cols]
        if len(got) == 0:
            options = " or ".join("(" + ", ".join(_colspec(g)) + ")" for g in alt)
            raise InputError(f"missing columns: expected {options}", source=source)
        if len(got) > 1:
            raise InputError(
                "conflicting columns: give only one of "
                + " or ".join(g.name for g in got),
                source=source,
            )
        check_group(got[0], True)
        present.append(got[0])

    # Anything that looks like a quantity but was not claimed is an error.
    expected_names = {name for g in groups_all for name in _colspec(g)}
    for j, h in enumerate(header):
        if j in claimed:
            continue
        parts = _split_column(h)
        base = parts[0] if parts else h
        if base.lower() in _KNOWN_QUANTITIES or h.lower() in _KNOWN_QUANTITIES:
            valid = ", ".join(sorted(expected_names))
            raise InputError(
                f"column {h!r} is not a valid quantity column here; expected names like "
                f"{valid} (quantity names are lower case, the unit follows an underscore)",
                source=source,
            )

    n_cols = len(header)
    n = len(data_rows)
    if n == 0:
        raise InputError("has a header but no data rows", source=source)
    passthrough: dict[str, list[str]] = {}
    for i, r in enumerate(data_rows):
        if len(r) == 0 or all(x.strip() == "" for x in r):
            raise InputError(
                f"row is empty (line {line_numbers[i]}); remove it or fill in the values",
                source=source,
                row=i + 1,
            )
        if len(r) != n_cols:
            raise InputError(
                f"has {len(r)} fields but the header has {n_cols} (line {line_numbers[i]})",
                source=source,
                row=i + 1,
            )
    for g in present:
        _, found = group_cols[g.name]
        arr = np.empty((n, len(g.columns)))
        unit = next(iter(found.values()))[1]
        for k, c in enumerate(g.columns):
            j, _ = found[c]
            col_name = header[j]
            for i, r in enumerate(data_rows):
                arr[i, k] = _parse_float(r[j], source=source, row=i + 1, column=col_name)
        if g.unitless:
            values[g.name] = arr
        else:
            values[g.name] = to_si(arr, unit) if g.units is None else arr * g.unit_map()[unit]
        units[g.name] = unit

    for j, h in enumerate(header):
        if j in claimed:
            continue
        passthrough[h] = [r[j] for r in data_rows]
    import hashlib

    table = Table(source=source, n_rows=n, values=values, units=units,
                  passthrough=passthrough, header=header,
                  checksum=hashlib.sha256(raw).hexdigest() if text is None else None)
    return table


def format_number(v: float) -> str:
    """Shortest text that reads back as the same double."""
    if v == 0.0:
        return "0"
    return repr(float(v))


def write_table(
    path: str | os.PathLike[str],
    columns: Sequence[tuple[str, Sequence[float] | NDArray[np.float64] | Sequence[str]]],
    *,
    force: bool = True,
    comments: Sequence[str] = (),
    formatter: Callable[[float], str] = format_number,
) -> Path:
    """Write named columns to ``path`` atomically.

    Numeric columns (arrays of floats) are written with full round-trip
    precision; string columns verbatim. ``comments`` become ``# `` lines above
    the header.
    """
    target = check_writable(path, force=force)
    names = [c for c, _ in columns]
    if len(set(names)) != len(names):
        dup = sorted({c for c in names if names.count(c) > 1})
        raise InputError(f"output columns would repeat: {', '.join(dup)}", source=str(path))
    lengths = {len(v) for _, v in columns}
    if len(lengths) > 1:
        raise ValueError(f"columns have different lengths {sorted(lengths)}")
    n = lengths.pop() if lengths else 0
    cols = []
    for _, v in columns:
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            cols.append([formatter(x) for x in v.tolist()])
        elif len(v) and isinstance(v[0], (float, np.floating)):
            cols.append([formatter(float(x)) for x in v])
        else:
            cols.append([str(x) for x in v])
    with atomic_open(target, "w", encoding="utf-8", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        for i in range(n):
            w.writerow([col[i] for col in cols])
    return target
