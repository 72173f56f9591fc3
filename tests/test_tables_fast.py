"""The C-speed table reader and writer against the careful pure-Python ones: the same
values, pass-through columns and checksum for every file the fast path takes, the same
error (file, row, column) for every file it hands back, and byte-identical output."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pincal.exceptions import InputError
from pincal.io import tables
from pincal.io.tables import ORIENTATION, POSITION, QUATERNION, READINGS, read_table, write_table
from pincal.units import to_si

GROUPS = dict(required=[POSITION], optional=[ORIENTATION, QUATERNION])
COMMON = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                    HealthCheck.too_slow])


def _read(path, fast, **groups):
    old = tables.FAST_PARSE
    tables.FAST_PARSE = fast
    try:
        return read_table(path, **(groups or GROUPS))
    except InputError as err:
        return str(err)
    finally:
        tables.FAST_PARSE = old


def _same(a, b):
    if isinstance(a, str) or isinstance(b, str):
        assert a == b
        return
    assert a.n_rows == b.n_rows and a.header == b.header and a.units == b.units
    assert a.passthrough == b.passthrough and a.checksum == b.checksum
    assert a.values.keys() == b.values.keys()
    for k in a.values:
        np.testing.assert_array_equal(a.values[k], b.values[k])  # bit for bit


NUMBER = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False, width=64).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.floats(-1e3, 1e3).map(lambda v: f"{v:.3f}"),
    st.floats(-1e3, 1e3).map(lambda v: f"{v:.6e}"),
    st.sampled_from(["0", "-0", "+.5", "5.", "1E3", "1e-400", " 7", "7 ", "\t3"]),
)
BAD = st.sampled_from(["", " ", "nan", "inf", "-Infinity", "1e400", "1,5", "abc", "1_0", "0x10",
                       '"1"', "1 2", "\ufeff1", "١"])
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=5)
COLUMNS = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"]


@st.composite
def tables_text(draw):
    cols = list(COLUMNS) if draw(st.booleans()) else COLUMNS[:3]
    extra = draw(st.lists(st.sampled_from(["id", "note"]), unique=True, max_size=2))
    if draw(st.integers(0, 20)) == 0:
        extra.append("qw")  # an incomplete quaternion: a header error
    header = draw(st.permutations(cols + extra))
    n = draw(st.integers(1, 6))
    rows = []
    for _ in range(n):
        cells = []
        for h in header:
            if h in ("id", "note"):
                plain = st.sampled_from(["P1", " a b ", "", "x#y", "é"])
                cells.append(draw(plain if draw(st.integers(0, 5)) else TEXT))
            else:
                cells.append(draw(NUMBER) if draw(st.integers(0, 40)) else draw(BAD))
        if draw(st.integers(0, 15)) == 0:
            cells = cells[:-1] if draw(st.booleans()) else cells + ["9"]
        rows.append(",".join(cells))
    if draw(st.integers(0, 10)) == 0:
        rows.insert(draw(st.integers(0, len(rows))), draw(st.sampled_from(["", "  ", "# c", ",,"])))
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    top = draw(st.lists(st.sampled_from(["# comment", "", "  # indented"]), max_size=2))
    tail = draw(st.sampled_from(["", eol, eol + eol, eol + "  " + eol]))
    text = eol.join(top + [",".join(header)] + rows) + tail
    bom = "\ufeff" if draw(st.integers(0, 5)) == 0 else ""
    return bom + text


@settings(max_examples=400, **COMMON)
@given(text=tables_text())
def test_fast_and_careful_readers_agree(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_bytes(text.encode("utf-8"))
    _same(_read(p, True), _read(p, False))


@settings(max_examples=150, **COMMON)
@given(text=st.text(max_size=200))
def test_fast_and_careful_readers_agree_on_random_text(tmp_path, text):
    p = tmp_path / "t.csv"
    p.write_bytes(("x_mm,y_mm,z_mm\n" + text).encode("utf-8"))
    _same(_read(p, True), _read(p, False))


def test_fast_reader_takes_the_common_files(tmp_path, monkeypatch):
    """The fast path must actually run on what pincal writes (else the test above is vacuous)."""
    calls = []
    real = tables._read_careful
    monkeypatch.setattr(tables, "_read_careful", lambda *a, **k: calls.append(1) or real(*a, **k))
    rng = np.random.default_rng(3)
    cols = [("id", [f"P{k}" for k in range(50)])] + [
        (c, rng.normal(size=50) * 100) for c in COLUMNS]
    write_table(tmp_path / "w.csv", cols, comments=("made by a test",))
    t = read_table(tmp_path / "w.csv", **GROUPS)
    assert not calls and t.n_rows == 50 and t.passthrough["id"][7] == "P7"
    np.testing.assert_array_equal(t.values["position"][:, 0], to_si(cols[1][1], "mm"))
    (tmp_path / "bad.csv").write_text("x_mm,y_mm,z_mm\n1,2,3\n4,nan,6\n")
    assert "row 2, column 'y_mm': value 'nan' is not finite" in _read(tmp_path / "bad.csv", True)
    assert calls  # the bad file went to the careful path, which named the cell


def test_checksum_is_of_the_bytes_read(tmp_path):
    data = b"\xef\xbb\xbfid,x_mm,y_mm,z_mm\r\nA,1,2,3\r\n"
    (tmp_path / "c.csv").write_bytes(data)
    t = read_table(tmp_path / "c.csv", **GROUPS)
    assert t.checksum == hashlib.sha256(data).hexdigest() and t.passthrough == {"id": ["A"]}


def test_a_huge_field_is_an_input_error_naming_the_row(tmp_path):
    (tmp_path / "h.csv").write_text("x_mm,y_mm,z_mm\n1,2,3\n1," + "9" * 200_000 + ",3\n")
    for fast in (True, False):
        msg = _read(tmp_path / "h.csv", fast)
        assert isinstance(msg, str) and "row 2" in msg and "h.csv" in msg, msg


def test_a_file_that_changes_while_read_is_refused(tmp_path, monkeypatch):
    p = tmp_path / "m.csv"
    p.write_text("x_mm,y_mm,z_mm\n1,2,3\n")
    real = np.loadtxt

    def loadtxt_then_append(*a, **k):
        out = real(*a, **k)
        with open(p, "a") as fh:
            fh.write("4,5,6\n")
        return out

    monkeypatch.setattr(np, "loadtxt", loadtxt_then_append)
    with pytest.raises(InputError, match="changed while it was being read"):
        read_table(p, **GROUPS)


# ----------------------------------------------------------------------------- writing

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, **COMMON)
@given(n=st.integers(0, 5), data=st.data())
def test_fast_and_csv_writers_write_the_same_bytes(tmp_path, n, data):
    kinds = data.draw(st.lists(st.sampled_from(["float", "list", "text", "int"]), min_size=1,
                               max_size=5))
    cols = []
    for k, kind in enumerate(kinds):
        if kind == "float":
            v = np.array(data.draw(st.lists(FLOATS, min_size=n, max_size=n)), dtype=float)
        elif kind == "list":
            v = [float(x) for x in data.draw(st.lists(FLOATS, min_size=n, max_size=n))]
        elif kind == "int":
            v = data.draw(st.lists(st.integers(-5, 5), min_size=n, max_size=n))
        else:
            v = data.draw(st.lists(st.one_of(TEXT, st.sampled_from(["a,b", 'say "x"', "", " s"])),
                                   min_size=n, max_size=n))
        cols.append((f"c{k}", v))
    out = {}
    for fast in (True, False):
        tables.FAST_WRITE = fast
        try:
            write_table(tmp_path / f"{fast}.csv", cols, comments=("c",))
        finally:
            tables.FAST_WRITE = True
        out[fast] = (tmp_path / f"{fast}.csv").read_bytes()
    assert out[True] == out[False]


def test_written_numbers_read_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(11)
    v = rng.normal(size=(3 * tables.WRITE_CHUNK_ROWS // 2, 6)) * 10.0 ** rng.integers(-12, 12, (1, 6))
    v[5, 2] = 0.0
    v[6, 3] = -0.0
    cols = [(f"s{k + 1}_m", v[:, k]) for k in range(6)]
    write_table(tmp_path / "r.csv", cols)
    text = (tmp_path / "r.csv").read_text()
    assert text.splitlines()[6].split(",")[2] == "0" and text.splitlines()[7].split(",")[3] == "0"
    t = read_table(tmp_path / "r.csv", required=[READINGS])
    np.testing.assert_array_equal(t.values["readings"], v)


def _hard_floats(rng, n):
    """Numbers whose text is easy to get wrong: random bit patterns (subnormals, huge, tiny),
    decimal boundaries and their neighbours, the 1e-4 and 1e16 notation switches, zeros."""
    bits = rng.integers(0, 2**63, n, dtype=np.uint64) | (
        rng.integers(0, 2, n, dtype=np.uint64) << np.uint64(63))
    x = bits.view(np.float64)
    dec = np.array([float(f"{m}e{p}") for m in (1, 5, 9, 99, 9999999999999999) for p in
                    range(-325, 309, 3)])
    edges = np.concatenate([dec, np.nextafter(dec, np.inf), np.nextafter(dec, -np.inf)])
    scaled = rng.uniform(-10, 10, n) * 10.0 ** rng.integers(-9, 18, n)
    tiny = rng.normal(0, 3e-5, n)
    v = np.concatenate([x, edges, -edges, scaled, tiny, [0.0, -0.0, 1e-4, 1e16, 5e-324]])
    v = v[np.isfinite(v)]
    return v[: len(v) // 6 * 6].reshape(-1, 6)


def test_orjson_text_is_repr_text():
    """The orjson formatter's text, after its rewrite, is repr's (format_number's) digit for
    digit: shortest round-trip digits, the same notation, zeros as 0."""
    pytest.importorskip("orjson")
    oj = tables._orjson()
    assert oj is not None, "orjson failed the notation check: the writer fell back to repr"
    rng = np.random.default_rng(5)
    v = _hard_floats(rng, 60_000)
    v[3, :] = 0.0
    v[4, 2] = -0.0
    assert tables._format_block_orjson(oj, v) == tables._format_block_repr(v)
    # Blocks of many zeros or small numbers, and the mixes _format_block routes either way.
    for block in (np.zeros((50, 6)), rng.normal(0, 3e-5, (50, 6)),
                  np.column_stack([rng.normal(0, 3e-5, 50), rng.normal(0, 50, (50, 5))])):
        assert tables._format_block(block) == tables._format_block_repr(block)
        assert tables._format_block_orjson(oj, block) == tables._format_block_repr(block)
    lines = tables._format_block(v).split("\n")
    assert [float(x) for x in lines[7].split(",")] == v[7].tolist()


def test_writer_without_orjson_and_with_a_wrong_one(tmp_path, monkeypatch):
    """Without orjson, or with one whose notation the rewrite does not know, the writer uses
    repr and writes the same bytes."""
    rng = np.random.default_rng(6)
    v = _hard_floats(rng, 3000)
    cols = [("id", [f"P{k}" for k in range(len(v))])] + [(f"c{k}", v[:, k]) for k in range(6)]
    write_table(tmp_path / "a.csv", cols)

    class WrongNotation:
        OPT_SERIALIZE_NUMPY = 0

        @staticmethod
        def dumps(a, option=0):
            return repr(a.tolist()).replace(" ", "").replace("e-", "E-").encode()

    for fake in (None, WrongNotation):
        monkeypatch.setitem(__import__("sys").modules, "orjson", fake)
        monkeypatch.setattr(tables, "_orjson_state", [])
        assert tables._orjson() is None
        write_table(tmp_path / "b.csv", cols)
        assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()


def test_a_pipe_is_read_once(tmp_path):
    """``pincal fk g <(make readings)``: the fast path must not open the pipe a second time."""
    import os
    import threading

    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    text = "id,x_mm,y_mm,z_mm\n" + "".join(f"P{k},{k},{2 * k},3\n" for k in range(1000))
    writer = threading.Thread(target=lambda: fifo.write_text(text), daemon=True)
    writer.start()
    t = read_table(fifo, **GROUPS)
    writer.join(timeout=10)
    assert t.n_rows == 1000 and t.passthrough["id"][999] == "P999"
    np.testing.assert_array_equal(t.values["position"][:, 1], to_si(2.0 * np.arange(1000), "mm"))


def test_pass_through_columns_survive_ik_and_fk(tmp_path, run_cli):
    """An id and a quoted note with a comma go through ik and back through fk unchanged."""
    (tmp_path / "p.csv").write_text(
        'id,note,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n'
        'A,"left, high",1,2,3091.2,0.5,0,0\nB,plain,-3,4,3100,0,1,-2\n')
    assert run_cli("ik", "seed-hexapod", tmp_path / "p.csv", "-o", tmp_path / "s.csv")[0] == 0
    assert run_cli("fk", "seed-hexapod", tmp_path / "s.csv", "-o", tmp_path / "q.csv")[0] == 0
    t = read_table(tmp_path / "q.csv", required=[POSITION, ORIENTATION])
    assert t.passthrough == {"id": ["A", "B"], "note": ["left, high", "plain"]}
    assert (tmp_path / "q.csv").read_text().splitlines()[1].startswith('A,"left, high",')
    np.testing.assert_allclose(t.values["position"][:, 2], [3.0912, 3.1], rtol=0, atol=1e-12)
