"""Property-based tests (hypothesis, derandomized so every run tries the same examples).

Examples per property (max_examples): IK/FK round trip on random robots 300,
CSV parser fuzzing 500 + 300 structured, YAML geometry fuzzing 300,
identification on random robots 25.
"""

import math
import warnings

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from pincal.exceptions import ConvergenceError, InputError, PincalWarning, SingularityError  # noqa: E402
from pincal.io.tables import ORIENTATION, POSITION, read_table  # noqa: E402
from pincal.io.yaml_safe import load_yaml_text  # noqa: E402
from pincal.mechanisms.hexapod.geometry import HexapodGeometry  # noqa: E402
from pincal.mechanisms.hexapod.geometry_file import geometry_from_dict  # noqa: E402
from pincal.mechanisms.hexapod.input_checks import same_branch_as_home, validate_geometry  # noqa: E402
from pincal.mechanisms.hexapod.kinematics import (  # noqa: E402
    forward_kinematics,
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
)
from pincal.rotations import pose_error  # noqa: E402

COMMON = dict(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def hexapods(draw):
    """Gough-Stewart platforms of many sizes and shapes (joints in pairs, as real ones)."""
    rb = draw(st.floats(0.3, 5.0))
    rp = rb * draw(st.floats(0.15, 0.9))
    half_b = draw(st.floats(0.05, 0.5))  # half the angular gap within a base pair [rad]
    half_p = draw(st.floats(0.05, 0.5))
    twist = draw(st.floats(-0.4, 0.4))
    height = rb * draw(st.floats(0.4, 2.0))
    zb = draw(st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6))
    centres = np.radians([0.0, 120.0, 240.0])
    b = [[rb * math.cos(c + s * half_b), rb * math.sin(c + s * half_b), zb[k] * rb]
         for k, (c, s) in enumerate((c, s) for c in centres for s in (-1, 1))]
    # Platform pairs straddle the gaps between base pairs.
    a = [[rp * math.cos(c + math.pi / 3 + s * half_p + twist), rp * math.sin(c + math.pi / 3 + s * half_p + twist), 0.0]
         for c in centres for s in (-1, 1)]
    a = a[1:] + a[:1]
    return HexapodGeometry.from_arrays("random", a, b, [0.0, 0.0, height, 0.0, 0.0, 0.0])


@settings(max_examples=300, **COMMON)
@given(g=hexapods(), pose=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6))
def test_ik_fk_round_trip_on_random_robots(g, pose):
    try:
        validate_geometry(g)
    except InputError:
        return  # refused with a clear error: fine
    scale = float(np.max(np.abs(g.b_base[:, :2])))
    q = g.home_pose + np.array(pose) * [0.08 * scale, 0.08 * scale, 0.08 * scale, 0.12, 0.12, 0.15]
    s = inverse_kinematics(g, q)
    assert np.all(np.isfinite(s))
    cond = jacobian_condition(g, leg_jacobian(g, q))[0]
    try:
        fk = forward_kinematics(g, s)
    except (ConvergenceError, SingularityError) as err:
        assert "row" in str(err)  # a clear error naming the row, never a silent wrong pose
        return
    # A pose behind a singular surface has the same leg lengths as one on home's side:
    # forward kinematics from home rightly finds the latter (and `pincal ik` warns).
    if cond < 1e3 and same_branch_as_home(g, q, max_condition=1e3)[0]:
        err = pose_error(fk.poses[0], q)
        assert np.abs(err[:3]).max() < 1e-9 * max(scale, 1.0)
        assert np.abs(err[3:]).max() < 1e-9


HEADER_POOL = ["id", "x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg", "x_m", "yaw_rad",
               "s1_mm", "X_mm", "z", "note", "", "x_in", "roll_deg"]
CELL = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers().map(str),
                 st.sampled_from(["", " ", "nan", "inf", "-inf", "1e999", "1,5", "abc", "1_0", "0x10",
                                  "\ufeff1", "1e-400", "+.5", "-0", "\t3"]),
                 st.text(max_size=6))


def _check_table(text):
    try:
        t = read_table("fuzz.csv", required=[POSITION, ORIENTATION], text=text)
    except InputError as err:
        assert "fuzz.csv" in str(err)
        return
    for v in t.values.values():
        assert np.all(np.isfinite(v))  # never a silent NaN


@settings(max_examples=500, **COMMON)
@given(text=st.text(max_size=300))
def test_csv_parser_never_crashes_on_random_text(text):
    _check_table(text)


@settings(max_examples=300, **COMMON)
@given(header=st.lists(st.sampled_from(HEADER_POOL), min_size=1, max_size=9),
       rows=st.lists(st.lists(CELL, min_size=0, max_size=10), min_size=0, max_size=5),
       sep=st.sampled_from([",", ";", "\t"]), eol=st.sampled_from(["\n", "\r\n"]))
def test_csv_parser_never_crashes_on_structured_garbage(header, rows, sep, eol):
    lines = [sep.join(header)] + [sep.join(r) for r in rows]
    _check_table(eol.join(lines) + eol)


GEOMETRY_KEYS = ["schema", "name", "units", "platform_joints", "base_joints", "home_pose",
                 "leg_offsets", "stroke", "workspace", "actuators", "extra"]
VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
              st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8)),
    lambda children: st.one_of(st.lists(children, max_size=7),
                               st.dictionaries(st.text(max_size=6), children, max_size=4)),
    max_leaves=30,
)


@settings(max_examples=300, **COMMON)
@given(doc=st.dictionaries(st.sampled_from(GEOMETRY_KEYS), VALUES, max_size=11),
       keep_valid=st.sets(st.sampled_from(["schema", "units", "platform_joints", "base_joints",
                                          "home_pose", "name"])))
def test_geometry_loader_never_crashes(doc, keep_valid):
    from pincal.mechanisms.hexapod.geometry_file import geometry_to_dict, load_geometry

    base = geometry_to_dict(load_geometry("seed-hexapod"))
    data = dict(doc)
    for k in keep_valid:  # mix valid and random parts so deeper checks are reached too
        data[k] = base[k]
    try:
        g = geometry_from_dict(data, source="fuzz.yaml")
    except InputError as err:
        assert "fuzz.yaml" in str(err)
        return
    for arr in (g.a_platform, g.b_base, g.home_pose, g.leg_offsets):
        assert np.all(np.isfinite(arr))


@settings(max_examples=300, **COMMON)
@given(text=st.text(max_size=200))
def test_yaml_reader_never_crashes(text):
    try:
        load_yaml_text(text, source="fuzz.yaml")
    except InputError as err:
        assert "fuzz.yaml" in str(err)


@settings(max_examples=25, **COMMON)
@given(g=hexapods(), seed=st.integers(0, 2**31 - 1))
def test_identification_recovers_random_robots(g, seed):
    from pincal.measurements import Measurements
    from pincal.mechanisms.hexapod.calibration import calibrate_hexapod

    try:
        validate_geometry(g)
    except InputError:
        return
    rng = np.random.default_rng(seed)
    scale = float(np.max(np.abs(g.b_base[:, :2])))
    box = np.array([0.08 * scale] * 3 + [0.12, 0.12, 0.15])
    poses = g.home_pose + rng.uniform(-1, 1, (40, 6)) * box
    if jacobian_condition(g, leg_jacobian(g, poses)).max() > 1e3:
        return
    actual = g.perturbed(rng.normal(0, 1e-3 * scale, (6, 3)), rng.normal(0, 1e-3 * scale, (6, 3)),
                         rng.normal(0, 1e-3 * scale, 6))
    s = inverse_kinematics(g, poses)
    try:
        meas = Measurements(s, forward_kinematics(actual, s).poses)
    except (ConvergenceError, SingularityError):
        return
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = calibrate_hexapod(g, meas, method="ls", outliers="off")
    if res.rank < 42:
        # Fewer identifiable parameters must be said, never hidden.
        assert any(issubclass(w.category, PincalWarning) and "not identifiable" in str(w.message)
                   for w in caught)
        return
    fresh = g.home_pose + rng.uniform(-1, 1, (50, 6)) * box
    e = pose_error(forward_kinematics(actual, inverse_kinematics(res.calibrated, fresh)).poses, fresh)
    assert np.abs(e[:, :3]).max() < 1e-8 * max(scale, 1.0)
