import copy

import numpy as np
import pytest

from pincal.exceptions import InputError
from pincal.io.yaml_safe import dump_yaml
from pincal.mechanisms.hexapod.geometry_file import (
    geometry_from_dict,
    geometry_to_dict,
    load_geometry,
    preset_names,
    write_geometry,
)
from pincal.mechanisms.hexapod.input_checks import validate_geometry


@pytest.fixture()
def seed_dict(seed_geometry):
    return geometry_to_dict(seed_geometry)


def test_preset_loads_by_name_and_matches_table1(seed_geometry):
    assert "seed-hexapod" in preset_names()
    np.testing.assert_allclose(seed_geometry.a_platform[0], [1.3947, 0.122, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(seed_geometry.b_base[2], [-3.6561, 0.2555, 0.0], rtol=0, atol=1e-15)
    assert seed_geometry.home_pose[2] == pytest.approx(3.0912, abs=1e-15)
    assert seed_geometry.stroke == pytest.approx((-0.9, 0.9), abs=1e-15)


def test_write_and_read_back_is_exact(seed_geometry, tmp_path):
    for units in (("mm", "deg"), ("m", "rad"), ("um", "mrad")):
        p = write_geometry(tmp_path / f"g-{units[0]}.yaml", seed_geometry, units=units)
        back = load_geometry(p)
        assert back.equals(seed_geometry, atol=1e-14)


def test_leg_offsets_default_to_home_lengths(seed_dict):
    d = copy.deepcopy(seed_dict)
    del d["leg_offsets"]
    g = geometry_from_dict(d)
    np.testing.assert_allclose(g.leg_offsets, np.linalg.norm(g.home_leg_vectors(), axis=1), rtol=0,
                               atol=1e-15)


def _write(tmp_path, data, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(dump_yaml(data) if not isinstance(data, str) else data, encoding="utf-8")
    return p


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["platform_joints"].pop(), r"platform_joints: expected 6 rows"),
        (lambda d: d["base_joints"][2].append(1.0), r"base_joints row 3: expected 3 numbers"),
        (lambda d: d["units"].update(length="inch"), r"unknown length unit 'inch'; valid: m, mm, um"),
        (lambda d: d["units"].update(angle="grad"), r"unknown angle unit 'grad'"),
        (lambda d: d["base_joints"][1].__setitem__(0, "abc"), r"base_joints row 2\[0\]: expected a number"),
        (lambda d: d["home_pose"].__setitem__(2, float("nan")), r"home_pose\[2\]: expected a finite number"),
        (lambda d: d.update(legs=6), r"unknown key\(s\) 'legs'; valid keys"),
        (lambda d: d.pop("base_joints"), r"missing key\(s\) base_joints"),
        (lambda d: d.update(schema="pincal.hexapod/9"), r"schema: expected 'pincal.hexapod/1'"),
        (lambda d: d.update(stroke=[10, -10]), r"stroke: expected \[s_min, s_max\]"),
        (lambda d: d["workspace"].pop("yaw"), r"workspace: missing coordinate\(s\) yaw"),
        (lambda d: d["workspace"].update(x=[5, -5]), r"workspace.x: lower limit 5"),
        (lambda d: d.update(leg_offsets=[4000, 4000, 4000, 4000, 4000, -1]), r"leg_offsets: leg lengths must be positive"),
    ],
)
def test_invalid_geometry_files_name_the_key(seed_dict, tmp_path, mutate, message):
    d = copy.deepcopy(seed_dict)
    mutate(d)
    p = _write(tmp_path, d)
    with pytest.raises(InputError, match=message) as info:
        load_geometry(p)
    assert str(p) in str(info.value)


def test_legs_that_cannot_reach_home_are_refused(seed_dict, tmp_path):
    d = copy.deepcopy(seed_dict)
    d["leg_offsets"][3] -= 1500.0  # needs a 1.5 m reading at home; stroke is +-0.9 m
    with pytest.raises(InputError, match=r"leg 4 cannot reach the home pose"):
        load_geometry(_write(tmp_path, d))


def test_coincident_and_collinear_joints_are_refused(seed_dict, tmp_path):
    d = copy.deepcopy(seed_dict)
    d["base_joints"][4] = list(d["base_joints"][1])
    with pytest.raises(InputError, match=r"base_joints: rows 2 and 5 coincide"):
        load_geometry(_write(tmp_path, d))
    d = copy.deepcopy(seed_dict)
    d["platform_joints"] = [[100.0 * k, 0.0, 0.0] for k in range(6)]
    with pytest.raises(InputError, match=r"platform_joints: all six joints are collinear"):
        load_geometry(_write(tmp_path, d))


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="no geometry file or preset named 'nosuch'"):
        load_geometry("nosuch")
    with pytest.raises(InputError, match="geometry file not found"):
        load_geometry(tmp_path / "missing.yaml")
    with pytest.raises(InputError, match="invalid YAML"):
        load_geometry(_write(tmp_path, "schema: [unclosed\n"))
    with pytest.raises(InputError, match="expected a YAML mapping"):
        load_geometry(_write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(InputError, match="duplicated key"):
        load_geometry(_write(tmp_path, "name: a\nname: b\n"))


def test_validate_geometry_accepts_the_preset(seed_geometry):
    validate_geometry(seed_geometry)
