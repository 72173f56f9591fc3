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
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import FileSystemError, InputError, MissingFileError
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
    "read_header",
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


def _closest(name: str, valid: Sequence[str]) -> str | None:
    """The valid header nearest to a misspelt ``name`` (``difflib``), or ``None``."""
    import difflib

    def base(h: str) -> str:
        parts = _split_column(h)
        return parts[0] if parts else h

    # The whole name close, and the quantity part too: 'a_deg' is no misspelt 'yaw_deg'
    # however alike the unit makes them.
    for near in difflib.get_close_matches(name, list(valid), n=3, cutoff=0.75):
        if difflib.SequenceMatcher(None, base(name), base(near)).ratio() >= 0.6:
            return near
    return None


def _valid_names(g: ColumnGroup, quantities: Sequence[str], unit: str | None = None) -> list[str]:
    """The headers that would name ``quantities`` of ``g`` (``unit`` first when known)."""
    if g.unitless:
        return list(quantities)
    units = list(g.unit_map())
    if unit in units:
        units.remove(unit)
        units.insert(0, unit)
    return [f"{c}_{u}" for c in quantities for u in units]


def _typo(g: ColumnGroup, missing: Sequence[str], header: Sequence[str], claimed: set[int],
          unit: str | None = None) -> tuple[str, str] | None:
    """``(column, suggestion)``: the first unclaimed header column that reads as a misspelt
    name of one of the ``missing`` quantities of ``g`` (``rolll_deg`` for ``roll_deg``)."""
    valid = _valid_names(g, missing, unit)
    for j, h in enumerate(header):
        if j in claimed:
            continue
        near = _closest(h, valid)
        if near is not None:
            return h, near
    return None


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


def _load_text(path: str | os.PathLike[str], source: str, limit: int,
               text: str | None) -> tuple[bytes | None, str]:
    """The table's bytes (``None`` for a table given as text) and its decoded text."""
    if text is None:
        from pincal.io.atomic import read_bytes

        p = Path(path)
        if not p.exists():
            raise MissingFileError(source=source)
        if p.is_dir():
            raise InputError("is a directory, expected a CSV file", source=source)
        size = p.stat().st_size
        if size > limit:
            raise InputError(
                f"file is {size / 1e6:.1f} MB, above the {limit / 1e6:.0f} MB limit for a table; "
                "split it or raise the limit (max_bytes / PINCAL_MAX_TABLE_MB)",
                source=source,
            )
        raw: bytes | None = read_bytes(p)
        data = raw
    else:
        raw = None
        data = text.encode("utf-8")
    try:
        content = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(
            f"not UTF-8 text (byte {err.start}); save the CSV as UTF-8", source=source
        ) from None
    if "\x00" in content:
        raise InputError("contains NUL bytes; not a text CSV file", source=source)
    return raw, content


@dataclass
class _Layout:
    """What the header says: the groups present and where their columns are."""

    header: list[str]
    present: list[ColumnGroup]
    group_cols: dict[str, tuple[ColumnGroup, dict[str, tuple[int, str]]]]
    claimed: set[int]


def _classify_header(header: list[str], source: str, required: Sequence[ColumnGroup],
                     optional: Sequence[ColumnGroup],
                     alternatives: Sequence[Sequence[ColumnGroup]]) -> _Layout:
    """Check the header's names and units against the groups; raise the first problem."""
    groups_all = list(required) + list(optional) + [g for alt in alternatives for g in alt]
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

    def typo_error(g: ColumnGroup, missing: list[str], what: str,
                   unit: str | None = None) -> InputError | None:
        """A misspelt header named first, with the nearest valid one, then ``what``."""
        if _near_misses(missing, header):
            return None  # a case or missing-unit slip, said by its own hint
        typo = _typo(g, missing, header, claimed, unit)
        if typo is None:
            return None
        return InputError(f"column {typo[0]!r} is not a header pincal knows; did you mean "
                          f"{typo[1]!r}? ({what})", source=source)

    def check_group(g: ColumnGroup, must: bool) -> bool:
        if g.name not in group_cols:
            if must:
                missing = ", ".join(_colspec(g))
                err = typo_error(g, list(g.columns), f"missing {g.name} columns {missing}")
                if err is not None:
                    raise err
                raise InputError(
                    f"missing {g.name} columns {missing}; header has {', '.join(header)}"
                    + _near_misses(list(g.columns), header),
                    source=source,
                )
            return False
        _, found = group_cols[g.name]
        missing = [c for c in g.columns if c not in found]
        if missing:
            what = (f"{g.name} columns incomplete: missing "
                    + ", ".join(c if g.unitless else f"{c}_<unit>" for c in missing))
            units = [u for _, u in found.values()]
            err = typo_error(g, missing, what, units[0] if units else None)
            if err is not None:
                raise err
            raise InputError(what + _near_misses(missing, header), source=source)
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
                # The unit the group's other columns use is what was meant; else the
                # nearest spelling.
                others = [v for _, v in found.values() if v in umap]
                near = (f"{c}_{max(set(others), key=others.count)}" if others
                        else _closest(f"{c}_{u}", _valid_names(g, [c])))
                if near is not None:
                    hint = f"; did you mean {near!r}?" + hint
                elif g.name == READINGS.name and g.kind == "length":
                    # Readings in an actuator's own unit (rev, count, deg of a motor): the
                    # geometry must say how far a leg moves per unit.
                    hint = (f"; readings in {u!r} need a geometry that declares them: an "
                            f"'actuators:' block in the geometry file, e.g. `actuators: "
                            f"{{reading_unit: {u}, gains: [k1, k2, k3, k4, k5, k6]}}`, each "
                            f"gain the leg's length change per {u} (a screw's lead per "
                            "revolution) in the geometry's length unit")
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

    # A misspelt column of an optional group none of whose columns is present (all three
    # orientation names misspelt) would pass through unread: a position-only reading of a
    # full-pose file. Said with the nearest valid name.
    absent = [g for g in optional if g.name not in group_cols]
    if not any(g.name in group_cols for g in optional):
        for g in absent:
            err = typo_error(g, list(g.columns), "as spelt, it would pass through unread, "
                             f"and no {g.name} would be read")
            if err is not None:
                raise err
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
    return _Layout(header, present, group_cols, claimed)


def _to_si(layout: _Layout, columns: dict[int, NDArray[np.float64]], n: int
           ) -> tuple[dict[str, NDArray[np.float64]], dict[str, str]]:
    """The groups' values in SI units from the parsed numeric columns (by column index)."""
    values: dict[str, NDArray[np.float64]] = {}
    units: dict[str, str] = {}
    for g in layout.present:
        _, found = layout.group_cols[g.name]
        arr = np.empty((n, len(g.columns)))
        unit = next(iter(found.values()))[1]
        for k, c in enumerate(g.columns):
            arr[:, k] = columns[found[c][0]]
        if g.unitless:
            values[g.name] = arr
        else:
            values[g.name] = to_si(arr, unit) if g.units is None else arr * g.unit_map()[unit]
        units[g.name] = unit
    return values, units


def _numeric_columns(layout: _Layout) -> list[int]:
    return sorted(layout.group_cols[g.name][1][c][0] for g in layout.present for c in g.columns)


#: Line breaks other than "\n" that ``str.splitlines`` honours (the careful path splits there).
_ODD_BREAKS = "\r\v\f\x1c\x1d\x1e"
_ODD_BREAKS_UNICODE = "\x85\u2028\u2029"
#: A comment line or a blank line inside the data (searched from the newline before it).
_COMMENT_OR_BLANK = re.compile(r"\n[^\S\n]*(?:#|\n)")

#: Set to False to parse every table the careful (pure Python) way (tests compare the two).
FAST_PARSE = True


def _file_state(path: str | os.PathLike[str]) -> tuple[int, int, int]:
    st = os.stat(path)
    return st.st_size, st.st_mtime_ns, st.st_ino


def _read_fast(content: str, path: str | os.PathLike[str] | None, source: str,
               required: Sequence[ColumnGroup], optional: Sequence[ColumnGroup],
               alternatives: Sequence[Sequence[ColumnGroup]]
               ) -> tuple[_Layout, int, dict[str, NDArray[np.float64]], dict[str, str],
                          dict[str, list[str]]] | None:
    """Parse a well-formed table with numpy's C reader, or return ``None`` so that the
    careful path parses it (and names the row and column of the first problem).

    The fast path takes only files the careful path reads the same way: "\\n" or "\\r\\n"
    line ends, no comment or blank line after the header, no quote character, the same
    number of fields on every row and finite numbers in every quantity column.
    Header problems raise here exactly as in the careful path.
    """
    if "\r" in content:
        content = content.replace("\r\n", "\n")
    if any(c in content for c in _ODD_BREAKS) or (
            not content.isascii() and any(c in content for c in _ODD_BREAKS_UNICODE)):
        return None
    # The header: the first line that is neither blank nor a comment.
    pos, skipped = 0, 0
    while True:
        nl = content.find("\n", pos)
        line = content[pos:] if nl < 0 else content[pos:nl]
        if line.strip() and not line.lstrip().startswith("#"):
            break
        if nl < 0:
            return None  # empty: the careful path says so
        pos, skipped = nl + 1, skipped + 1
    if nl < 0 or '"' in content:
        return None
    header_line = line
    if _sniff_delimiter_problem(header_line) is not None:
        return None
    header = [h.strip() for h in next(csv.reader([header_line], skipinitialspace=True))]
    layout = _classify_header(header, source, required, optional, alternatives)
    # The data: up to the last line that is not blank (trailing blank lines are tolerated).
    start = nl + 1
    end = len(content)
    while end > start:
        k = content.rfind("\n", start, end)
        if content[k + 1:end].strip():
            break
        end = max(k, start)
    if end <= start or _COMMENT_OR_BLANK.search(content, start - 1, end):
        return None
    n = content.count("\n", start, end) + 1
    n_cols = len(header)
    numeric = _numeric_columns(layout)
    others = [j for j in range(n_cols) if j not in layout.claimed]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # numpy reads a file by name in large blocks (fastest); text line by line.
            src = path if path is not None else content.split("\n")
            arr = np.loadtxt(src, delimiter=",", comments=None, skiprows=skipped + 1,
                             max_rows=n, usecols=numeric if others else None, dtype=float,
                             ndmin=2, encoding="utf-8-sig")
    except (ValueError, IndexError):
        return None
    except OSError as err:
        raise FileSystemError.from_os_error(err, source, "read") from None
    if arr.shape != (n, len(numeric) if others else n_cols) or not np.isfinite(arr).all():
        return None
    passthrough: dict[str, list[str]] = {}
    if others:
        # Pass-through fields as the csv module reads them (spaces after a comma dropped),
        # from lines that have exactly the header's number of fields.
        parts = []
        for j in range(n_cols):
            parts.append(r" *([^,\n]*)" if j in others else r"[^,\n]*")
        pattern = re.compile("\n" + ",".join(parts) + r"(?![^\n])")
        found = pattern.findall(content, start - 1, end)
        if len(found) != n:
            return None
        if len(others) == 1:
            passthrough[header[others[0]]] = found
        else:
            for j, col in zip(others, zip(*found)):
                passthrough[header[j]] = list(col)
        cols = {j: arr[:, k] for k, j in enumerate(numeric)}
    else:
        cols = {j: arr[:, j] for j in numeric}
    values, units = _to_si(layout, cols, n)
    return layout, n, values, units, passthrough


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

    Well-formed files are parsed by numpy's C reader; a file it does not take is read
    again the careful way, which names the row and column of the first problem.
    """
    import hashlib

    source = str(path)
    limit = _table_limit() if max_bytes is None else max_bytes
    state = _file_state(path) if text is None and os.path.isfile(path) else None
    raw, content = _load_text(path, source, limit, text)
    checksum = hashlib.sha256(raw).hexdigest() if raw is not None else None
    fast = None
    if FAST_PARSE:
        # numpy re-reads a regular file by name (fastest); a pipe can be read only once.
        fast = _read_fast(content, path if state is not None else None, source, required,
                          optional, alternatives)
        if fast is not None and state is not None and _file_state(path) != state:
            raise InputError("the file changed while it was being read; read it again once "
                             "it is complete", source=source)
    if fast is not None:
        layout, n, values, units, passthrough = fast
        return Table(source=source, n_rows=n, values=values, units=units,
                     passthrough=passthrough, header=layout.header, checksum=checksum)
    return _read_careful(content, source, checksum, required, optional, alternatives)


def _body(content: str, source: str) -> list[tuple[int, str]]:
    """The numbered lines from the header on (comments and surrounding blank lines dropped);
    an empty file or a header not separated by commas is refused."""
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
    return body


def read_header(path: str | os.PathLike[str], *, max_bytes: int | None = None) -> list[str]:
    """The column names of the table in ``path``, read as :func:`read_table` reads them: a
    file it refuses before the header (not found, a directory, too large, not UTF-8, NUL
    bytes, empty, not comma-separated) is refused here with the same message, and quoted
    names are unquoted. For deciding what a file holds before reading it (``pincal check``)."""
    source = str(path)
    limit = _table_limit() if max_bytes is None else max_bytes
    _, content = _load_text(path, source, limit, None)
    header_line = _body(content, source)[0][1]
    try:
        names = next(csv.reader([header_line], skipinitialspace=True))
    except csv.Error as err:
        raise InputError(f"cannot read the header as CSV ({err})", source=source) from None
    return [h.strip() for h in names]


def _read_careful(content: str, source: str, checksum: str | None,
                  required: Sequence[ColumnGroup], optional: Sequence[ColumnGroup],
                  alternatives: Sequence[Sequence[ColumnGroup]]) -> Table:
    """The pure-Python parser: every cell checked, the first problem named by row and column."""
    body = _body(content, source)
    reader = csv.reader(io.StringIO("\n".join(ln for _, ln in body)), skipinitialspace=True)
    rows: list[list[str]] = []
    try:
        for r in reader:
            rows.append(r)
    except csv.Error as err:
        where = "the header" if not rows else "the row"
        raise InputError(f"cannot read {where} as CSV ({err}); a field longer than "
                         f"{csv.field_size_limit()} characters is not a number pincal can use",
                         source=source, row=len(rows) or None) from None
    header = [h.strip() for h in rows[0]]
    data_rows = rows[1:]
    line_numbers = [ln for ln, _ in body[1:]]
    layout = _classify_header(header, source, required, optional, alternatives)

    n_cols = len(header)
    n = len(data_rows)
    if n == 0:
        raise InputError("has a header but no data rows", source=source)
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
    cols: dict[int, NDArray[np.float64]] = {}
    for g in layout.present:
        _, found = layout.group_cols[g.name]
        for c in g.columns:
            j = found[c][0]
            col_name = header[j]
            cols[j] = np.array([_parse_float(r[j], source=source, row=i + 1, column=col_name)
                                for i, r in enumerate(data_rows)], dtype=float)
    values, units = _to_si(layout, cols, n)
    passthrough: dict[str, list[str]] = {}
    for j, h in enumerate(header):
        if j in layout.claimed:
            continue
        passthrough[h] = [r[j] for r in data_rows]
    return Table(source=source, n_rows=n, values=values, units=units,
                 passthrough=passthrough, header=header, checksum=checksum)


def format_number(v: float) -> str:
    """Shortest text that reads back as the same double."""
    if v == 0.0:
        return "0"
    return repr(float(v))


#: Rows formatted and written at a time (bounds the memory of a large write).
WRITE_CHUNK_ROWS = 32768

#: Characters that make the csv module quote a field.
_NEEDS_QUOTES = re.compile(r'[,"\r\n]')


def _format_block_repr(block: NDArray[np.float64]) -> str:
    """Rows of ``block`` (n, k) as comma-separated :func:`format_number` texts, one line a
    row, ``"\n"`` between them (none after the last).

    ``repr`` of a nested list formats every float in C, with the same shortest
    round-trip digits as ``repr(float)``; zeros are written ``0`` as
    :func:`format_number` does.
    """
    rows = block.tolist()
    zi, zj = np.nonzero(block == 0.0)
    for i, j in zip(zi.tolist(), zj.tolist()):
        rows[i][j] = 0
    if not rows:
        return ""
    return repr(rows)[2:-2].replace(", ", ",").replace("],[", "\n")


#: orjson writes the shortest round-trip digits too (~25x faster than ``repr``), in a
#: notation of its own for a few numbers: positional for 1e-6 <= |x| < 1e-4 (``repr``:
#: ``4.5e-05``), one-digit exponents (``1.5e-7``; ``repr``: ``1.5e-07``) and ``0.0`` for
#: zero. These patterns rewrite those tokens to ``repr``'s (and zero to ``0``).
# Each pattern starts with a literal (the regex engine then scans with a fast search); the
# callback keeps a match that does not start a number ("10.00001", "100.0") as it is.
_OJ_SMALL = re.compile(rb"0\.0000\d+")
_OJ_EXP = re.compile(rb"e-(\d)(?!\d)")
_OJ_ZERO = re.compile(rb"0\.0(?!\d)")
_OJ_NEG_ZERO = re.compile(rb"-0\.0(?!\d)")


def _starts_number(m: re.Match[bytes]) -> bool:
    return m.start() == 0 or m.string[m.start() - 1] in b"[,-"


def _small_repr(m: re.Match[bytes]) -> bytes:
    return repr(float(m.group())).encode("ascii") if _starts_number(m) else m.group()


def _zero(m: re.Match[bytes]) -> bytes:
    return b"0" if m.start() == 0 or m.string[m.start() - 1] in b"[," else m.group()


#: Numbers whose notation the rewrite is checked on before orjson is trusted.
_OJ_CHECK = (0.1, 1.0, -2.5, 100.0, 1e15, 1e16, 1.2345678901234567e16, 9999999999999998.0,
             1e22, 1e-4, 9.999999999999999e-05, 4.5e-05, -4.038204824413954e-05, 1e-05,
             1.5e-07, 5.889142309065749e-07, 1e-10, 2.2250738585072014e-308, 5e-324,
             1.7976931348623157e308, 123456.789, 3091.2000000000003, -0.00012)
_orjson_state: list[Any] = []


def _orjson() -> Any:
    """The orjson module if it is installed and its numbers, after the rewrite, are
    ``repr``'s on :data:`_OJ_CHECK`; else ``None`` (the ``repr`` path is used)."""
    if not _orjson_state:
        try:
            import orjson
        except ImportError:
            orjson = None
        if orjson is not None:
            a = np.array(_OJ_CHECK, dtype=float).reshape(1, -1)
            try:
                ok = _format_block_orjson(orjson, a) == _format_block_repr(a)
            except Exception:  # noqa: BLE001 - any failure means: do not use it
                ok = False
            if not ok:
                orjson = None
        _orjson_state.append(orjson)
    return _orjson_state[0]


def _format_block_orjson(orjson: Any, block: NDArray[np.float64]) -> str:
    """:func:`_format_block_repr`'s text, formatted by orjson (finite numbers only)."""
    b = orjson.dumps(np.ascontiguousarray(block, dtype=np.float64),
                     option=orjson.OPT_SERIALIZE_NUMPY)
    mag = np.abs(block)
    if (mag < 1e-4).any():
        if (block == 0.0).any():
            b = _OJ_ZERO.sub(_zero, _OJ_NEG_ZERO.sub(_zero, b))
        if ((mag < 1e-4) & (mag > 0.0)).any():
            b = _OJ_EXP.sub(rb"e-0\g<1>", _OJ_SMALL.sub(_small_repr, b))
    return b[2:-2].replace(b"],[", b"\n").decode("ascii")


def _format_block(block: NDArray[np.float64]) -> str:
    """Rows of ``block`` (n, k) as comma-separated :func:`format_number` texts, one line a
    row, ``"\n"`` between them: by orjson where it is installed and every number is finite
    (it writes no ``nan``/``inf``), else by ``repr``. Both give the same bytes."""
    if len(block) == 0:
        return ""
    oj = _orjson()
    if oj is not None and np.isfinite(block).all():
        mag = np.abs(block)
        # Each number below 1e-4 is rewritten in Python (~1.4 us): past ~40 %, repr is faster.
        if np.count_nonzero((mag < 1e-4) & (mag > 0.0)) <= block.size // 4:
            return _format_block_orjson(oj, block)
    return _format_block_repr(block)


def _columns_kind(values: Any) -> str:
    """``"float"`` for a numeric column written by :func:`format_number`, else ``"text"``."""
    if isinstance(values, np.ndarray):
        return "float" if values.dtype.kind == "f" else "text"
    if len(values) and isinstance(values[0], (float, np.floating)):
        return "float"
    return "text"


def _write_fast(fh: IO[str], names: list[str], columns: Sequence[Any], kinds: list[str],
                n: int) -> None:
    """The rows, formatted a chunk at a time: runs of numeric columns by :func:`_format_block`,
    text columns as they are (only called when none of them needs quoting)."""
    blocks: list[tuple[str, Any]] = []  # ("float", (n, k) array) or ("text", list of str)
    for v, kind in zip(columns, kinds):
        if kind == "float":
            col = np.asarray(v, dtype=float)
            if blocks and blocks[-1][0] == "float":
                blocks[-1][1].append(col)
            else:
                blocks.append(("float", [col]))
        else:
            blocks.append(("text", v))
    arrays = [(kind, np.column_stack(b) if kind == "float" else b) for kind, b in blocks]
    for lo in range(0, n, WRITE_CHUNK_ROWS):
        hi = min(n, lo + WRITE_CHUNK_ROWS)
        if len(arrays) == 1 and arrays[0][0] == "float":
            fh.write(_format_block(arrays[0][1][lo:hi]))
        else:
            parts = [_format_block(a[lo:hi]).split("\n") if kind == "float"
                     else [str(x) for x in a[lo:hi]] for kind, a in arrays]
            fh.write("\n".join(map(",".join, zip(*parts))))
        fh.write("\n")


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
    values = [v for _, v in columns]
    kinds = [_columns_kind(v) for v in values]
    texts = [v if k == "float" else [str(x) for x in v] for v, k in zip(values, kinds)]
    fast = (FAST_WRITE and formatter is format_number and len(columns) > 1
            and not any(k == "text" and _NEEDS_QUOTES.search("\x00".join(t))
                        for t, k in zip(texts, kinds)))
    with atomic_open(target, "w", encoding="utf-8", newline="") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(names)
        if fast:
            _write_fast(fh, names, texts, kinds, n)
        else:
            cols = [[formatter(float(x)) for x in (t.tolist() if isinstance(t, np.ndarray) else t)]
                    if k == "float" else t for t, k in zip(texts, kinds)]
            for i in range(n):
                w.writerow([col[i] for col in cols])
    return target


#: Set to False to write every table through the csv module (tests compare the two).
FAST_WRITE = True
