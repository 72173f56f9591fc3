import numpy as np
import pytest

from pincal.exceptions import InputError
from pincal.io.tables import ORIENTATION, POSITION, READINGS, read_table, write_table

POSE_GROUPS = dict(required=[POSITION, ORIENTATION])
HEADER = "id,x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg"


def read(tmp_path, text, name="t.csv", mode="w", **groups):
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text, encoding="utf-8", newline="")
    return read_table(p, **(groups or POSE_GROUPS))


def test_reads_units_and_passthrough(tmp_path):
    t = read(tmp_path, f"# a comment\n{HEADER}\nA,1000,0,3091.2,90,0,-180\n")
    np.testing.assert_allclose(t.values["position"], [[1.0, 0.0, 3.0912]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(t.values["orientation"], [[np.pi / 2, 0, -np.pi]], rtol=0, atol=1e-15)
    assert t.units == {"position": "mm", "orientation": "deg"}
    assert t.passthrough == {"id": ["A"]}


def test_bom_and_windows_line_endings_are_accepted(tmp_path):
    data = ("\ufeff" + HEADER + "\r\nA,1,2,3,4,5,6\r\nB,1,2,3,4,5,6\r\n").encode("utf-8")
    t = read(tmp_path, data)
    assert t.n_rows == 2 and t.passthrough["id"] == ["A", "B"]


@pytest.mark.parametrize(
    "text, message",
    [
        ("", r"file is empty"),
        (HEADER + "\n", r"has a header but no data rows"),
        ("id;x_mm;y_mm;z_mm;roll_deg;pitch_deg;yaw_deg\nA;1;2;3;4;5;6\n", r"separated by semicolons"),
        ("x_mm,y_mm,z_mm,roll_deg,pitch_deg\n1,2,3,4,5\n", r"orientation columns incomplete: missing yaw_<unit>"),
        ("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,x_m\n1,2,3,4,5,6,7\n", r"quantity 'x' is given twice"),
        ("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg,yaw_deg\n1,2,3,4,5,6,7\n", r"appears twice"),
        ("x_in,y_in,z_in,roll_deg,pitch_deg,yaw_deg\n1,2,3,4,5,6\n", r"column x_in: unknown length unit 'in'"),
        ("x_mm,y_m,z_mm,roll_deg,pitch_deg,yaw_deg\n1,2,3,4,5,6\n", r"position columns mix units"),
        ("X_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n1,2,3,4,5,6\n", r"missing x_<unit>; found 'X_mm' \(quantity names are lower case"),
        (HEADER + "\nA,1,2,nan,4,5,6\n", r"row 1, column 'z_mm': value 'nan' is not finite"),
        (HEADER + "\nA,1,2,3,4,5,6\nB,1,inf,3,4,5,6\n", r"row 2, column 'y_mm': value 'inf' is not finite"),
        (HEADER + "\nA,1,2,3,abc,5,6\n", r"row 1, column 'roll_deg': value 'abc' is not a number"),
        (HEADER + "\nA,1,2,3,4,5,6\n,,,,,,\nB,1,2,3,4,5,6\n", r"row 2: row is empty"),
        (HEADER + "\nA,1,2,3,4,5,6\n\nB,1,2,3,4,5,6\n", r"row 2: row is empty"),
        (HEADER + "\nA,1,2,3,4,5\n", r"row 1: has 6 fields but the header has 7"),
        (HEADER + "\nA,1,2,3,4,5,6,7\n", r"row 1: has 8 fields but the header has 7"),
        (HEADER + "\nA,1,2,,4,5,6\n", r"row 1, column 'z_mm': empty value"),
        (HEADER + "\nA,1,2,\"1,000\",4,5,6\n", r"value '1,000' is not a number"),
        ("x_mm,,z_mm\n1,2,3\n", r"header column 2 is empty"),
    ],
)
def test_bad_tables_name_file_row_and_column(tmp_path, text, message):
    with pytest.raises(InputError, match=message) as info:
        read(tmp_path, text)
    assert "t.csv" in str(info.value)


def test_missing_group_lists_expected_columns(tmp_path):
    with pytest.raises(InputError, match=r"missing readings columns s1_<unit>"):
        read(tmp_path, HEADER + "\nA,1,2,3,4,5,6\n", required=[READINGS])


def test_non_utf8_and_size_limit(tmp_path):
    with pytest.raises(InputError, match="not UTF-8"):
        read(tmp_path, b"x_mm\xff\n")
    p = tmp_path / "big.csv"
    p.write_text(HEADER + "\n" + "A,1,2,3,4,5,6\n" * 100, encoding="utf-8")
    with pytest.raises(InputError, match="above the 0 MB limit"):
        read_table(p, required=[POSITION, ORIENTATION], max_bytes=100)


def test_write_table_round_trips_full_precision(tmp_path, rng):
    v = rng.normal(size=(5, 6)) * 1000
    cols = [("id", [f"p{i}" for i in range(5)])] + [
        (f"{c}_mm", v[:, k]) for k, c in enumerate(POSITION.columns)
    ] + [(f"{c}_rad", v[:, 3 + k]) for k, c in enumerate(ORIENTATION.columns)]
    p = write_table(tmp_path / "out.csv", cols)
    t = read_table(p, **POSE_GROUPS)
    np.testing.assert_array_equal(t.values["position"] * 1000, v[:, :3])
    np.testing.assert_array_equal(t.values["orientation"], v[:, 3:])


def test_write_table_refuses_overwrite_without_force(tmp_path):
    from pincal.exceptions import UsageError

    p = tmp_path / "x.csv"
    p.write_text("old", encoding="utf-8")
    with pytest.raises(UsageError, match="--force"):
        write_table(p, [("a", [1.0])], force=False)
    assert p.read_text(encoding="utf-8") == "old"


_S = "s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm"
_XYZ = "x_mm,y_mm,z_mm"


@pytest.mark.parametrize(
    "header, column, suggestion",
    [
        ("s1_mn,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm," + _XYZ, "s1_mn", "s1_mm"),  # a unit typo
        ("s1_mmm,s2_mmm,s3_mmm,s4_mmm,s5_mmm,s6_mmm," + _XYZ, "s1_mmm", "s1_mm"),  # all of them
        ("s1_mm,s2_mm,s3_mm,s_4mm,s5_mm,s6_mm," + _XYZ, "s_4mm", "s4_mm"),  # a name typo
        (_S + ",x_mmm,y_mm,z_mm", "x_mmm", "x_mm"),
        (_S + ",x_mm,yy_mm,z_mm", "yy_mm", "y_mm"),
        (_S + "," + _XYZ + ",rolll_deg,pitch_deg,yaw_deg", "rolll_deg", "roll_deg"),
        # every orientation name misspelt: not a position-only file with three extra columns
        (_S + "," + _XYZ + ",rol_deg,pich_deg,yaww_deg", "rol_deg", "roll_deg"),
    ],
)
def test_a_header_typo_names_the_column_and_the_nearest_valid_header(tmp_path, header, column,
                                                                     suggestion):
    from pincal.io.measurement_file import read_measurements

    path = tmp_path / "m.csv"
    path.write_text(header + "\n" + ",".join("1" for _ in header.split(",")) + "\n")
    with pytest.raises(InputError) as info:
        read_measurements(path, reading_unit="m")
    msg = str(info.value)
    assert column in msg and f"did you mean {suggestion!r}?" in msg, msg
    assert str(path) in msg


def test_extra_columns_near_a_present_name_still_pass_through(tmp_path):
    """Only a name of a quantity the file lacks is a typo: 'z_mm_nominal' or 's1_mm_raw' next
    to z_mm and s1_mm are the user's own columns."""
    from pincal.io.measurement_file import read_measurements

    header = _S + "," + _XYZ + ",s1_mm_raw,z_mm_nominal,temp_degC"
    path = tmp_path / "m.csv"
    path.write_text(header + "\n" + ",".join("1" for _ in header.split(",")) + "\n")
    m = read_measurements(path, reading_unit="m")
    assert m.position_only and set(m.passthrough) >= {"s1_mm_raw", "z_mm_nominal", "temp_degC"}
