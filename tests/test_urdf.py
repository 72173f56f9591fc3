from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

from pincal.io.closures_file import load_closed_chain
from pincal.mechanisms.hexapod.geometry_file import geometry_from_dict, geometry_to_dict
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.urdf import geometry_from_urdf, render_urdf, write_urdf
from tests.conftest import random_poses

REPO = Path(__file__).resolve().parent.parent


def test_urdf_loads_in_pinocchio_and_yourdfpy(seed_geometry, tmp_path):
    urdf, side = write_urdf(seed_geometry, tmp_path / "robot.urdf")
    assert side.name == "robot.closures.yaml"
    model = pin.buildModelFromUrdf(str(urdf))
    assert model.nq == 25
    robot = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False)
    joints = robot.joint_map
    for i in range(6):
        np.testing.assert_allclose(joints[f"leg{i + 1}_u1"].origin[:3, 3], seed_geometry.b_base[i],
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(joints[f"platform_anchor{i + 1}_joint"].origin[:3, 3],
                                   seed_geometry.a_platform[i], rtol=0, atol=1e-12)
        assert joints[f"leg{i + 1}_prismatic"].origin[2, 3] == pytest.approx(
            seed_geometry.leg_offsets[i], abs=1e-12)
    chain = load_closed_chain(urdf)
    assert len(chain.constraint_models) == 6


def test_geometry_round_trips_through_urdf(seed_geometry, tmp_path):
    urdf, _ = write_urdf(seed_geometry, tmp_path / "robot.urdf")
    back = geometry_from_urdf(urdf)
    assert back.equals(seed_geometry, atol=1e-12)
    assert back.stroke == pytest.approx(seed_geometry.stroke, abs=1e-12)
    np.testing.assert_allclose(back.workspace, seed_geometry.workspace, rtol=0, atol=1e-12)


def test_round_trip_of_a_perturbed_tilted_geometry(seed_geometry, tmp_path, rng):
    g = seed_geometry.perturbed(rng.normal(0, 2e-3, (6, 3)), rng.normal(0, 2e-3, (6, 3)),
                                rng.normal(0, 2e-3, 6)).replace(
        home_pose=seed_geometry.home_pose + [0.01, -0.02, 0.03, 0.02, -0.01, 0.05])
    urdf, _ = write_urdf(g, tmp_path / "tilted.urdf")
    assert geometry_from_urdf(urdf).equals(g, atol=1e-12)
    # The rendered chain's kinematics are the geometry's.
    chain = load_closed_chain(urdf)
    q = chain.home_configuration()
    np.testing.assert_allclose(chain.actuated(q), inverse_kinematics(g, g.home_pose)[0], rtol=0, atol=1e-10)


def test_committed_preset_urdf_is_fresh(seed_geometry):
    committed = (REPO / "urdf" / "seed-hexapod.urdf").read_text(encoding="utf-8")
    assert committed == render_urdf(seed_geometry), (
        "urdf/seed-hexapod.urdf is stale: run `python tools/regen_urdf.py`")
    side = geometry_from_urdf(REPO / "urdf" / "seed-hexapod.urdf")
    assert side.equals(seed_geometry, atol=1e-12)


def test_mm_deg_and_m_rad_geometry_files_give_identical_results(seed_geometry, tmp_path, rng):
    si = geometry_from_dict(geometry_to_dict(seed_geometry, units=("m", "rad")))
    mm = geometry_from_dict(geometry_to_dict(seed_geometry, units=("mm", "deg")))
    assert si.equals(mm, atol=1e-15)
    poses = random_poses(seed_geometry, 50, rng)
    np.testing.assert_allclose(inverse_kinematics(si, poses), inverse_kinematics(mm, poses),
                               rtol=0, atol=1e-14)
    s = inverse_kinematics(si, poses)
    np.testing.assert_allclose(forward_kinematics(si, s).poses, forward_kinematics(mm, s).poses,
                               rtol=0, atol=1e-12)
    assert render_urdf(si) == render_urdf(mm)
