"""Per-pose work runs in row blocks: the same answers as one block, and a peak memory
that grows with the row count only by the inputs and outputs."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from pincal import _chunks
from pincal.instruments import DistanceInstrument, PointsInstrument, PoseInstrument
from pincal.mechanisms.hexapod.input_checks import same_branch_as_home
from pincal.mechanisms.hexapod.kinematics import (
    SINGULAR_CONDITION,
    inverse_kinematics,
    jacobian_condition,
    leg_jacobian,
    singular_rows,
)
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from tests.conftest import random_poses


def _exact_same_branch(g, q, samples=16, max_condition=1e4):
    """The check as it was: every Jacobian along every path at once, SVD and determinant."""
    t = np.linspace(0.0, 1.0, samples + 1)[1:]
    path = g.home_pose + t[None, :, None] * (q - g.home_pose)[:, None, :]
    J = leg_jacobian(g, path.reshape(-1, 6))
    det = np.linalg.det(J).reshape(len(q), samples)
    det0 = np.linalg.det(leg_jacobian(g, g.home_pose))[0]
    cond = jacobian_condition(g, J).reshape(len(q), samples)
    return np.all(np.sign(det) == np.sign(det0), axis=1) & np.all(cond <= max_condition, axis=1)


@pytest.mark.parametrize("max_condition", [8.0, 30.0, 1e4])
def test_same_branch_in_blocks_with_the_bound_equals_the_exact_check(seed_geometry, rng,
                                                                     monkeypatch, max_condition):
    g = seed_geometry
    q = random_poses(g, 600, rng)
    q = np.vstack([q, g.home_pose + 4.0 * (q[:200] - g.home_pose)])  # some far off, other branches
    monkeypatch.setattr(_chunks, "CHUNK_ROWS", 1000)  # several blocks of 62 poses
    got = same_branch_as_home(g, q, max_condition=max_condition)
    want = _exact_same_branch(g, q, max_condition=max_condition)
    np.testing.assert_array_equal(got, want)
    assert 0 < want.sum() < len(q) or max_condition == 1e4  # both answers occur


def test_singular_rows_are_those_of_the_exact_condition_number(seed_geometry, rng, monkeypatch):
    g = seed_geometry
    q = random_poses(g, 500, rng)
    q[[3, 77, 400]] = g.home_pose + 6.0 * (q[[3, 77, 400]] - g.home_pose)
    monkeypatch.setattr(_chunks, "CHUNK_ROWS", 128)
    for limit in (5.0, 20.0, SINGULAR_CONDITION):
        bad, cond = singular_rows(g, q, limit)
        exact = jacobian_condition(g, leg_jacobian(g, q))
        np.testing.assert_array_equal(bad, np.nonzero(exact > limit)[0])
        np.testing.assert_array_equal(cond, exact[bad])


@pytest.mark.parametrize("instrument", ["points", "pose", "distances"])
def test_simulation_in_blocks_draws_the_same_numbers(seed_geometry, rng, monkeypatch, instrument):
    from pincal.mechanisms.hexapod.error_tables import load_error_set

    g = seed_geometry
    actual = load_error_set("table4").actual(g)
    n = 40 if instrument == "distances" else 700
    q = random_poses(g, n, rng)
    L = g.characteristic_length()
    inst = {"points": PointsInstrument(np.array([[L, 0, 0], [0, L, 0], [-L, 0, 0.1]]), 1e-5),
            "pose": PoseInstrument(1e-5, L),
            "distances": DistanceInstrument.default(L, 0.5 * float(g.home_pose[2]), 1e-5)}[instrument]
    one = simulate_measurements(g, actual, q, inst, np.random.default_rng(5))
    monkeypatch.setattr(_chunks, "CHUNK_ROWS", 7)
    blocks = simulate_measurements(g, actual, q, inst, np.random.default_rng(5))
    np.testing.assert_array_equal(one.measurements.poses, blocks.measurements.poses)
    np.testing.assert_array_equal(one.readings, blocks.readings)


def _peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_peak_memory_of_the_ik_checks_grows_only_with_inputs_and_outputs(seed_geometry, rng):
    """The same-branch check once built 16 Jacobians per pose at once (4.6 kB a pose before the
    SVD's workspace): 1,000,000 poses needed 16.7 GB. Now one block's worth, whatever N."""
    g = seed_geometry
    small, large = random_poses(g, 20_000, rng), random_poses(g, 80_000, rng)

    def work(q):
        same_branch_as_home(g, q)
        singular_rows(g, q)
        inverse_kinematics(g, q)

    work(small[:100])  # caches and imports
    grow = _peak(lambda: work(large)) - _peak(lambda: work(small))
    per_pose = grow / (len(large) - len(small))
    # Inputs are 48 B a pose, the readings 48 B, the masks a few bytes: allow 200 B.
    assert per_pose < 200, f"{per_pose:.0f} bytes per extra pose"


def test_the_component_jacobian_equals_the_leg_jacobian(seed_geometry, rng):
    from pincal.mechanisms.hexapod.kinematics import leg_jacobian_fast

    q = random_poses(seed_geometry, 2000, rng)
    q[:5] = seed_geometry.home_pose + 5.0 * (q[:5] - seed_geometry.home_pose)
    np.testing.assert_allclose(leg_jacobian_fast(seed_geometry, q), leg_jacobian(seed_geometry, q),
                               rtol=0, atol=1e-14)


def test_an_error_in_a_later_block_names_its_row_in_the_file(tmp_path, monkeypatch):
    from pincal.exceptions import InputError
    from pincal.io.measurement_file import read_measurements

    rows = ["s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm,x_mm,y_mm,z_mm,qw,qx,qy,qz"]
    for k in range(40):
        q = "1,0,0,0" if k != 33 else "0.9,0,0,0"  # row 34: not a unit quaternion
        rows.append(f"0,0,0,0,0,0,1,2,{3000 + k},{q}")
    (tmp_path / "m.csv").write_text("\n".join(rows) + "\n")
    monkeypatch.setattr(_chunks, "CHUNK_ROWS", 8)
    with pytest.raises(InputError, match=r"m.csv, row 34: quaternion"):
        read_measurements(tmp_path / "m.csv")
