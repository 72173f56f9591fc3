"""One description, any mechanism: the URDF mechanisms pincal ships, checked end to end.

For each mechanism: its description loads and assembles at home; the identifiable count
of the generic placement model equals an independent count -- the classical 4R + 2P + 6
for serial arms, a hand count for the planar five-bar, and for the parallel mechanisms
the rank of an independent numpy model (tests/independent_models.py: physical
parameters, its own forward kinematics, finite differences) -- on three pose sets; and a
noise-free round trip (errors of 0.1-1 mm and 0.1-1 deg in the identifiable parameters,
every method) recovers the robot: the calibrated robot's error at fresh configurations is
below 1e-9 m.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

import pincal
from pincal.design import sample_feasible
from pincal.error_models.base import finite_difference_jacobian
from pincal.error_models.frames import observed_poses
from pincal.exceptions import InputError, UsageError
from pincal.identify.identifiability import analyse_identifiability
from pincal.identify.problem import row_weights
from pincal.mechanisms.urdf.calibration import joint_design_space, make_model, random_errors
from pincal.rotations import pose_error
from tests.optional_robots import needs_erd

POSE = (True,) * 6
POSITION = (True, True, True, False, False, False)


def full_placement(robot):
    """The robot with every joint placement, offset and anchor proposed."""
    extra = {k: v for k, v in robot.spec.extra.items() if k != "calibration_parameters"}
    return robot.replace(spec=robot.spec.with_changes(extra=extra))


def configurations(robot, n, seed):
    return sample_feasible(joint_design_space(robot), n, np.random.default_rng(seed))


def placement_rank(robot, q, components=POSE, frames=()):
    em = make_model(robot, "placement", frames)
    J = em.jacobian(em.zero(), q, em.predict(em.zero(), q))
    w = row_weights(robot.characteristic_length())
    c = np.asarray(components)
    A = (J[:, c] * w[c][None, :, None]).reshape(-1, em.n_params)
    return analyse_identifiability(A, em.parameter_names).rank


# ----------------------------------------------------------------------------- descriptions

@pytest.mark.parametrize("name", ["6-rus", "6-pus", "delta", "five-bar", "seed-hexapod.urdf"])
def test_shipped_closed_chains_assemble_at_home(name):
    robot = pincal.load_geometry(name)
    chain = robot.chain
    q = chain.home_configuration()
    assert np.abs(chain.closure_residual(q)).max() < 1e-12
    assert pincal.forward_kinematics(robot, robot.home_readings[None]).shape == (1, 6)


def _same_text_and_numbers(a: str, b: str, rel: float = 1e-12) -> bool:
    """The same text, numbers equal to ``rel`` (the builders' trigonometry rounds
    differently in the last of 15 digits on other CPUs / BLAS builds)."""
    import re

    num = re.compile(r"-?\d+\.?\d*(?:[eE][-+]?\d+)?")
    if num.sub("#", a) != num.sub("#", b):
        return False
    xs, ys = [float(x) for x in num.findall(a)], [float(y) for y in num.findall(b)]
    return len(xs) == len(ys) and all(abs(x - y) <= rel * max(abs(x), abs(y), 1.0)
                                      for x, y in zip(xs, ys, strict=True))


def test_committed_builder_urdf_is_fresh():
    from pincal.io.yaml_safe import dump_yaml
    from pincal.mechanisms.urdf.builders import BUILDERS
    from pincal.mechanisms.urdf.presets import _folder

    for name, build in BUILDERS.items():
        xml, spec = build()
        assert _same_text_and_numbers((_folder() / f"{name}.urdf").read_text(), xml), \
            f"run tools/regen_urdf.py ({name})"
        assert _same_text_and_numbers((_folder() / f"{name}.closures.yaml").read_text(),
                                      dump_yaml(spec.to_dict())), f"run tools/regen_urdf.py ({name})"
    # ... and the comparison still sees a changed number or word.
    assert not _same_text_and_numbers('<origin xyz="0.0 0.375" />', '<origin xyz="0.0 0.376" />')
    assert not _same_text_and_numbers('<origin xyz="0 1" />', '<origin rpy="0 1" />')


def test_sidecar_v1_reads_and_v2_round_trips():
    from pincal.io.closures_file import read_closure_spec
    from pincal.mechanisms.urdf.presets import _folder
    from pincal.model.closures import closure_spec_from_dict

    spec = read_closure_spec(_folder() / "delta.closures.yaml")
    assert closure_spec_from_dict(spec.to_dict()) == spec
    v1 = {"schema": "pincal.closures/1", "robot": "r", "urdf": "r.urdf", "output_joint": "p",
          "actuated_joints": ["a"], "closures": [{"name": "c", "type": "spherical",
                                                  "frame1": "x", "frame2": "y"}],
          "home": {"output_xyz": [0, 0, 1]}}
    s1 = closure_spec_from_dict(v1)
    assert s1.closures[0].type == "point" and s1.output_frame == "p"
    with pytest.raises(InputError, match="non-empty"):
        closure_spec_from_dict({**v1, "closures": []})
    with pytest.raises(InputError, match="measured_frame"):
        closure_spec_from_dict({"schema": "pincal.closures/2", "actuated_joints": ["a"],
                                "closures": []})
    with pytest.raises(InputError, match="unknown type"):
        closure_spec_from_dict({**v1, "closures": [{"name": "c", "type": "hinge",
                                                    "frame1": "x", "frame2": "y"}]})


# A small weld loop, written here: a crank (revolute z, actuated) and a passive x-y-theta
# chain (prismatic x, prismatic y, revolute z) meeting in a weld. The passive chain
# follows the crank's end: x = cos(a), y = sin(a), theta = a. The loop is planar, so the
# weld keeps its in-plane equations (x, y, rz): out-of-plane errors would jam a full one.
WELD_URDF = """<?xml version="1.0"?>
<robot name="weld-loop">
  <link name="base"/>
  <link name="crank"/><link name="crank_end"/>
  <link name="sx"/><link name="sy"/><link name="follower"/>
  <joint name="motor" type="revolute"><parent link="base"/><child link="crank"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="crank_end_joint" type="fixed"><parent link="crank"/><child link="crank_end"/>
    <origin xyz="1 0 0"/></joint>
  <joint name="px" type="prismatic"><parent link="base"/><child link="sx"/>
    <origin xyz="1 0 0"/><axis xyz="1 0 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="py" type="prismatic"><parent link="sx"/><child link="sy"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="rz" type="continuous"><parent link="sy"/><child link="follower"/>
    <axis xyz="0 0 1"/></joint>
</robot>
"""
WELD_SIDECAR = """schema: pincal.closures/2
robot: weld-loop
urdf: weld-loop.urdf
measured_frame: follower
actuated_joints: [motor]
closures:
  - {name: weld, type: weld, frame1: crank_end, frame2: follower, components: [x, y, rz]}
home: {joints: {motor: 0.0}}
workspace: {joints: {motor: [-0.8, 0.8]}}
"""


def test_weld_closure_kinematics_and_jacobian(tmp_path):
    (tmp_path / "weld-loop.urdf").write_text(WELD_URDF)
    (tmp_path / "weld-loop.closures.yaml").write_text(WELD_SIDECAR)
    robot = pincal.load_geometry(tmp_path / "weld-loop.urdf")
    assert isinstance(robot.chain.constraint_models[0], pin.FrameAnchorConstraintModel)
    a = np.array([[-0.5], [0.2], [0.7]])
    P = pincal.forward_kinematics(robot, a)
    np.testing.assert_allclose(P[:, 0], np.cos(a[:, 0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(P[:, 1], np.sin(a[:, 0]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(P[:, 5], a[:, 0], rtol=0, atol=1e-12)
    em = make_model(robot)
    names = em.parameter_names
    assert "weld.anchor2.rz" in names  # a weld's anchors turn too
    delta = np.random.default_rng(4).normal(0, 1e-3, em.n_params)
    poses = em.predict(delta, a)
    J = em.jacobian(delta, a, poses)
    np.testing.assert_allclose(J, finite_difference_jacobian(em, delta, a, poses=poses),
                               rtol=0, atol=1e-7)


def test_gepetto_closed_loop_yaml_reads_as_it_is(tmp_path):
    """Gepetto's example-parallel-robots format (closed_loop, type 3d/6d, name_mot,
    joint_name / joint_type): a file written here in that format, beside robot.urdf."""
    (tmp_path / "robot.urdf").write_text(WELD_URDF.replace('type="continuous"',
                                                           'type="revolute"').replace(
        '<axis xyz="0 0 1"/></joint>\n</robot>',
        '<axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>\n'
        '</robot>'))
    (tmp_path / "robot.yaml").write_text(
        "closed_loop: [['crank_end', 'follower']]\ntype: ['6d']\nname_mot: ['motor']\n"
        "joint_name: ['py']\njoint_type: ['FIXED']\n")
    robot = pincal.load_geometry(tmp_path)  # the model's folder
    assert robot.spec.closures[0].type == "weld" and robot.actuated_joints == ("motor",)
    assert robot.spec.joint_types == {"py": "FIXED"}
    assert robot.chain.held_joint_ids  # py is held: the loop only closes at motor = 0
    assert robot.spec.output_frame == "follower"  # the deepest link, by default
    P = pincal.forward_kinematics(robot, np.array([[0.0]]))
    np.testing.assert_allclose(P[0, :2], [1.0, 0.0], rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="joint_type"):
        (tmp_path / "robot.yaml").write_text("closed_loop: []\nname_mot: [motor]\n"
                                             "joint_name: [py]\njoint_type: [HINGE]\n")
        pincal.load_geometry(tmp_path)


# ----------------------------------------------------------------------------- counts

PARALLEL = {  # name: (independent count with every placement, of the physical set)
    "seed-hexapod.urdf": 48, "6-rus": 72, "6-pus": 60, "delta": 48}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(PARALLEL))
def test_parallel_identifiable_counts_equal_an_independent_model(name):
    """Every placement proposed, full poses and positions: the placement model's rank on
    three pose sets equals the rank of the independent distance model (physical
    parameters, one U-axis offset per leg, its own kinematics) -- and without the U-axis
    offsets, the physical set's (the hexapod's 42 of its analytic model, too)."""
    from tests.independent_models import from_robot, scaled_rank

    robot = full_placement(pincal.load_geometry(name))
    dm = from_robot(robot)
    q = configurations(robot, 30, 1)  # 90 position rows: more than the count
    L = robot.characteristic_length()
    A = dm.identification_jacobian(robot.joint_values(q), rot_weight=L, which="all")
    cols_phys = np.isin(dm.columns("all"), dm.columns("physical"))
    pos_rows = np.tile(np.r_[np.ones(3, bool), np.zeros(3, bool)], len(q))
    independent = {"pose": scaled_rank(A), "position": scaled_rank(A[pos_rows]),
                   "physical": scaled_rank(A[:, cols_phys])}
    assert independent["pose"] == PARALLEL[name]
    for seed in (1, 2, 3):
        qs = configurations(robot, 40, seed)
        assert placement_rank(robot, qs) == independent["pose"]
        assert placement_rank(robot, qs, POSITION) == independent["position"]
    if name == "seed-hexapod.urdf":
        assert independent["physical"] == 42  # the analytic physical model's b, a, l0
        assert placement_rank(pincal.load_geometry(name), configurations(robot, 40, 1)) == 42


def test_five_bar_count_is_the_hand_count():
    """Planar parameters, tip positions: motor A and B each 4 (the motor's position, the
    elbow's distance, its angle with the offset), distal A 2 (the pin relative to the
    measured tip), distal B 1 (the pin's distance from elbow B): 11."""
    robot = pincal.load_geometry("five-bar")
    for seed in (1, 2, 3):
        assert placement_rank(robot, configurations(robot, 30, seed), POSITION) == 11


@needs_erd
@pytest.mark.parametrize("name, revolute", [("ur5", 6), ("panda", 7)])
def test_serial_arm_counts_are_4r_2p_6(name, revolute):
    """Joint placements (6 each) and joint offsets proposed, unknown base and tool frames:
    4R + 2P + 6 with full poses; 3 fewer (the tool's orientation) with positions of an
    off-axis target."""
    robot = pincal.load_geometry(name).replace(output_T_target=np.array([0.02, 0.03, 0.05,
                                                                          0, 0, 0]))
    for seed in (1, 2, 3):
        q = configurations(robot, 30, seed)
        assert placement_rank(robot, q, POSE, ("instrument", "target")) == 4 * revolute + 6
        assert placement_rank(robot, q, POSITION, ("instrument", "target")) == 4 * revolute + 3


# ----------------------------------------------------------------------------- round trips

ROUND_TRIPS = [("seed-hexapod.urdf", "pose", ()), ("6-rus", "pose", ()), ("6-pus", "pose", ()),
               ("delta", "pose", ()), ("delta", "position", ()), ("five-bar", "position", ()),
               pytest.param("ur5", "pose", ("instrument", "target"), marks=needs_erd),
               pytest.param("ur5", "position", ("instrument", "target"), marks=needs_erd),
               pytest.param("panda", "pose", ("instrument", "target"), marks=needs_erd)]


@pytest.mark.parametrize("name, instrument, frames", ROUND_TRIPS)
def test_noise_free_round_trip_recovers_the_robot(name, instrument, frames):
    robot = pincal.load_geometry(name)
    if name in ("6-rus", "6-pus", "delta"):
        robot = full_placement(robot)
    comps = POSE if instrument == "pose" else POSITION
    actual, errors = random_errors(robot, 0.0, np.random.default_rng(0), components=comps,
                                   uniform=(1e-4, 1e-3),
                                   uniform_angles=(math.radians(0.1), math.radians(1.0)))
    assert errors and all(1e-4 <= abs(v) <= math.radians(1.0) for v in errors.values())
    if frames:
        actual = actual.replace(instrument_T_base=np.array([0.8, -0.4, 0.2, 0.1, -0.05, 0.3]),
                                output_T_target=np.array([0.01, 0.02, 0.03, 0.05, 0.1, -0.1]))
    m = pincal.simulate(robot, actual, readings=configurations(robot, 50, 1),
                        instrument=instrument)
    fresh = configurations(robot, 25, 7)
    seen = observed_poses(pincal.forward_kinematics(actual, fresh), actual.instrument_T_base,
                          actual.output_T_target)
    for method in ("linf", "ls", "l1"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cal = pincal.calibrate(robot, m, method=method, unknown_frames=frames,
                                   outliers="off")
        assert cal.converged and cal.usable
        c = cal.calibrated
        e = pose_error(seen, observed_poses(pincal.forward_kinematics(c, fresh),
                                            c.instrument_T_base, c.output_T_target))
        assert np.abs(e[:, :3]).max() < 1e-9, method
        if instrument == "pose":
            assert np.abs(e[:, 3:]).max() < 1e-9, method


# ----------------------------------------------------------------------------- files

def test_robot_record_file_and_calibrated_urdf_round_trip(tmp_path):
    from pincal.mechanisms import mechanism

    robot = full_placement(pincal.load_geometry("delta"))
    mech = mechanism("urdf")
    actual, _ = random_errors(robot, 5e-4, np.random.default_rng(3))
    actual = actual.replace(offsets=np.array([0.01, -0.02, 0.005]),
                            gains=np.array([1.0, 1.001, 0.999]),
                            output_T_target=np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.1]))
    q = configurations(robot, 10, 2)
    ref = pincal.forward_kinematics(actual, q)
    back = mech.robot_from_dict(mech.robot_to_dict(actual), source="<test>")
    assert mech.robot_to_dict(back) == mech.robot_to_dict(actual)
    mech.write_robot(tmp_path / "robot.yaml", actual)
    again = pincal.load_geometry(tmp_path / "robot.yaml")
    np.testing.assert_array_equal(pincal.forward_kinematics(again, q), ref)
    # The exported URDF (corrections in the joints' origins, moved anchors as new links,
    # gains and frames in its sidecar) is the same robot to rounding.
    mech.write_urdf(actual, tmp_path / "cal.urdf", force=False)
    exported = pincal.load_geometry(tmp_path / "cal.urdf")
    np.testing.assert_allclose(pose_error(pincal.forward_kinematics(exported, q), ref), 0.0,
                               rtol=0, atol=1e-12)
    np.testing.assert_array_equal(exported.output_T_target, actual.output_T_target)
    with pytest.raises(UsageError, match="urdf"):
        mech.export(actual, {"c_header": tmp_path / "x.h"}, force=True)


def test_measurement_columns_name_each_joint_with_its_unit(tmp_path):
    robot = pincal.load_geometry("delta")
    m = pincal.simulate(robot, robot, readings=configurations(robot, 25, 1), instrument="pose")
    path = pincal.write_measurements(tmp_path / "m.csv", m, robot, units=("mm", "deg"))
    header = path.read_text().splitlines()[0]
    assert "arm1_motor_deg" in header and "s1" not in header
    back = pincal.read_measurements(path, robot)
    np.testing.assert_allclose(back.readings, m.readings, rtol=0, atol=1e-13)
    text = path.read_text().replace("arm2_motor_deg", "arm2_motor_rad")
    (tmp_path / "rad.csv").write_text(text)
    with pytest.raises(InputError, match="arm2_motor.*unit"):  # degrees read as radians
        pincal.calibrate(robot, pincal.read_measurements(tmp_path / "rad.csv", robot))
    (tmp_path / "bad.csv").write_text(text.replace("arm3_motor_deg", "arm3_motor_mm"))
    with pytest.raises(InputError, match="arm3_motor"):
        pincal.read_measurements(tmp_path / "bad.csv", robot)


def test_front_door_plans_in_joint_space_and_validates():
    robot = pincal.load_geometry("five-bar")
    design = pincal.plan(robot, 12, design="random", seed=2)
    assert design.readings is not None and design.readings.shape == (12, 2)
    np.testing.assert_allclose(design.poses, pincal.forward_kinematics(robot, design.readings),
                               rtol=0, atol=1e-15)
    actual, _ = random_errors(robot, 3e-4, np.random.default_rng(1), components=POSITION)
    m = pincal.simulate(robot, actual, readings=design.readings, instrument="position")
    cal = pincal.calibrate(robot, m, method="ls", outliers="off")
    held = pincal.simulate(robot, actual, readings=configurations(robot, 8, 5),
                           instrument="position")
    v = pincal.validate(cal, held)
    assert v.after.position_max < 1e-9 < v.before.position_max
    # certify works in joint space too (a 2-D workspace; exact measurements, so a 0.1 um
    # bound holds): above the held-out errors
    cert = pincal.certify(cal, 1e-7, instrument="position", samples=50, map_resolution=0,
                          confidence=None)
    e = pose_error(pincal.forward_kinematics(actual, held.readings),
                   pincal.forward_kinematics(cal.calibrated, held.readings))
    assert cert.guaranteed.status == "certified"
    assert cert.guaranteed.bound("position") >= np.abs(e[:, :3]).max()


def test_the_same_commands_work_on_a_urdf_robot(tmp_path, capsys):
    """plan (joint space) -> perturb -> simulate -> calibrate -> fk / ik -> export --urdf,
    on the shipped Delta, by the command line; certify in joint space (statistical here)."""
    import csv

    from pincal.cli import main

    def run(*argv):
        assert main([str(a) for a in argv]) == 0

    plan, actual = tmp_path / "plan.csv", tmp_path / "actual.yaml"
    meas, cal = tmp_path / "meas.csv", tmp_path / "cal"
    run("plan", "delta", "--poses", 30, "--design", "random", "-o", plan)
    header = plan.read_text().splitlines()[2]
    assert header.startswith("id,arm1_motor_deg,arm2_motor_deg,arm3_motor_deg,x_mm")
    run("perturb", "delta", "--sigma-mm", 0.3, "--seed", 1, "-o", actual)
    run("simulate", "delta", actual, plan, "--instrument", "points", "-o", meas)
    run("calibrate", "delta", meas, "--method", "ls", "-o", cal)
    assert "0.0000" in capsys.readouterr().out
    run("fk", cal, plan, "-o", tmp_path / "fk.csv")
    run("ik", cal, tmp_path / "fk.csv", "-o", tmp_path / "ik.csv")
    rows = list(csv.DictReader(line for line in plan.read_text().splitlines()
                               if not line.startswith("#")))
    back = list(csv.DictReader((tmp_path / "ik.csv").read_text().splitlines()))
    np.testing.assert_allclose([float(r["arm2_motor_deg"]) for r in back],
                               [float(r["arm2_motor_deg"]) for r in rows], rtol=0, atol=1e-9)
    run("export", cal, "--urdf", tmp_path / "cal.urdf")
    exported = pincal.load_geometry(tmp_path / "cal.urdf")
    q = configurations(exported, 5, 3)
    np.testing.assert_allclose(pincal.forward_kinematics(exported, q),
                               pincal.forward_kinematics(pincal.load_geometry(cal), q),
                               rtol=0, atol=1e-12)
    capsys.readouterr()
    run("certify", cal, "--samples", 50, "--map-resolution", 3)
    out = capsys.readouterr().out
    assert "workspace: joint space of 'delta'" in out and "statistical (95 %" in out
    cert = pincal.read_certificate(cal)
    assert cert.guaranteed is None and np.isfinite(cert.statistical.bound("position"))
    assert sorted(p.name for p in cal.glob("certificate_map_*.png")) == [
        "certificate_map_arm1_motor_arm2_motor_orientation_worst.png",
        "certificate_map_arm1_motor_arm2_motor_position_worst.png"]
    run("report", cal)
    assert "3-D view draws the hexapod only" in (cal / "report.html").read_text()


def test_a_robot_file_named_urdf_is_refused_with_the_way_to_a_urdf(tmp_path, capsys):
    # A new user's `perturb 6-rus.urdf -o actual.urdf` wrote YAML into actual.urdf, which
    # simulate then could not read as a URDF.
    from pincal.cli import main

    rus = "6-rus"  # the shipped URDF preset
    assert main(["perturb", rus, "--sigma-mm", "0.5", "--seed", "3",
                 "-o", str(tmp_path / "a.urdf")]) == 2
    assert "not a URDF" in capsys.readouterr().err and not (tmp_path / "a.urdf").exists()
    assert main(["perturb", rus, "--sigma-mm", "0.5", "--seed", "3",
                 "-o", str(tmp_path / "a.yaml")]) == 0
    assert main(["export", str(tmp_path / "a.yaml"), "--urdf", str(tmp_path / "a.urdf")]) == 0
    back = pincal.load_geometry(tmp_path / "a.urdf")
    assert back.mechanism == "urdf"


@pytest.mark.parametrize("name", ["6-rus", "6-pus", "delta", "five-bar", "seed-hexapod.urdf"])
def test_inverse_kinematics_inverts_forward_kinematics_at_planned_configurations(name):
    # The 6-RUS's IK failed everywhere, even at home, and the 6-PUS's returned readings
    # 0.35 m off: the free platform joint was set ignoring its URDF origin (the home
    # height), so `pincal ik` of fk's own output and `pincal compensate` failed.
    robot = pincal.load_geometry(name)
    design = pincal.plan(robot, 8, design="random", seed=2)
    Q = np.vstack([np.zeros((1, len(robot.actuated_joints))), design.readings])
    back = pincal.inverse_kinematics(robot, pincal.forward_kinematics(robot, Q))
    np.testing.assert_allclose(back, Q, rtol=0, atol=1e-9)


def test_an_unknown_robot_name_lists_every_preset():
    # It listed the hexapod's presets only, though the URDF ones load by name too.
    with pytest.raises(InputError, match="no robot file or preset named 'cal'") as err:
        pincal.load_geometry("cal")
    for name in ("seed-hexapod", "6-rus", "delta", "five-bar", "ur5"):
        assert name in str(err.value)


# ------------------------------------------------- a robot that does not assemble somewhere
#: Joint readings [rad] where the 6-RUS does not assemble (found by certify's workspace
#: search on a calibrated 6-RUS; its nominal does not assemble there either).
RUS_NOT_ASSEMBLED = [0.279331, -0.32136, -0.448832, 0.277425, -0.455611, -0.281791]


def test_simulate_names_the_file_and_pose_where_the_robot_does_not_assemble(tmp_path, capsys):
    """A perturbed 6-RUS (the new-user trial's case): simulate stopped at "forward
    kinematics did not converge for rows [3]", naming neither the file nor the pose."""
    from pincal.cli import main

    poses, actual = tmp_path / "p.csv", tmp_path / "actual.yaml"
    # The first rows of `pincal plan 6-rus --poses 30`: P003 is where the actual robot
    # does not assemble (the nominal one does).
    a, b = 25.783100780887047, 6.445775195221761
    poses.write_text("id,leg1_motor_deg,leg2_motor_deg,leg3_motor_deg,leg4_motor_deg,"
                     "leg5_motor_deg,leg6_motor_deg\n"
                     f"P001,{-19.337325585665287},{-a},{a},0,0,{a}\n"
                     f"P002,0,{-a},0,{a},{-a},{a}\n"
                     f"P003,{a},{-b},{-a},{a},{-a},{a}\n")
    assert main(["perturb", "6-rus", "--sigma-mm", "5", "--seed", "1", "-o", str(actual)]) == 0
    assert main(["simulate", "6-rus", "6-rus", str(poses), "-o", str(tmp_path / "n.csv")]) == 0
    capsys.readouterr()
    code = main(["simulate", "6-rus", str(actual), str(poses), "-o", str(tmp_path / "m.csv")])
    err = capsys.readouterr().err
    assert code == 4, err
    assert f"error: {poses}: forward kinematics did not converge for rows [3]" in err
    assert "(pose P003)" in err and "smaller perturbation" in err and "singularities" in err
    assert not (tmp_path / "m.csv").exists()


def test_certify_says_where_the_robot_does_not_assemble(tmp_path, capsys, monkeypatch):
    """certify's workspace search met a configuration where the calibrated 6-RUS does not
    assemble: it said "rows [3, 4]" (of a batch of search poses, meaningless to a user).
    The certification problem names the configurations; the command the calibration and
    what to do (the whole certify takes half a minute: the problem's directions here)."""
    from pincal.cli import main
    from pincal.exceptions import ConvergenceError
    from pincal.mechanisms.urdf.certification import certification_problem

    robot = pincal.load_geometry("6-rus")
    q = configurations(robot, 40, 5)
    meas = pincal.simulate(robot, robot, readings=q, instrument="pose", seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = pincal.calibrate(robot, meas, method="ls", outliers="off")
    problem = certification_problem(cal.calibrated, cal.fit_measurements, nominal=robot)
    Q = np.vstack([q[:2], RUS_NOT_ASSEMBLED])
    with pytest.raises(ConvergenceError) as info:
        problem.directions(Q)
    text = str(info.value)
    assert "does not assemble at 1 configuration(s) of its joint-space workspace" in text
    assert "not measured ones" in text and "0.279331, -0.32136" in text and "leg1_motor [rad]" in text
    assert info.value.rows == [3]
    # The command: the calibration named, what to do, nothing written.
    folder = cal.write(tmp_path / "cal")

    def search_fails(*a, **k):
        problem.directions(Q)

    import pincal.mechanisms.urdf.certification as urdf_certification

    monkeypatch.setattr(urdf_certification, "certify_problem", search_fails)
    capsys.readouterr()
    code = main(["certify", str(folder), "--samples", "0", "--map-resolution", "0"])
    err = capsys.readouterr().err
    assert code == 4
    assert f"error: certifying {folder}: the calibrated robot '6-rus' does not assemble" in err
    assert "nothing was written" in err and "--max-condition" in err
    assert not (folder / "certificate.json").exists()
    # Measured rows are named by their ids and file.
    err = ConvergenceError("forward kinematics did not converge for rows [2]", rows=[2])
    named = err.naming("meas.csv", ("P001", "P002"), "do this")
    assert str(named) == ("meas.csv: forward kinematics did not converge for rows [2] "
                          "(pose P002); do this") and named.rows == [2]
