"""Command correction for controllers that keep their nominal model (pincal.compensate).

The claim: commanding the nominal controller with ``compensate``'s output puts the true
robot at the desired pose. It is checked on simulated robots (the paper's Table 2-5 errors
and random robots) calibrated from noise-free measurements, across the workspace box
(random poses and all 64 corners); the exported Python and C functions are checked against
pincal; the correction grid's error bound against the error at 10,000 random poses.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

import pincal
from pincal.compensation import (
    _error_bound,
    _grid_nodes,
    _interpolate,
    compensate,
    correction_grid,
)
from pincal.exceptions import InputError, PincalWarning, UsageError
from pincal.mechanisms import REGISTRY, Mechanism
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error

ROBOTS = ("table2", "table3", "table4", "table5", "random-1", "random-2")
HAS_CC = shutil.which("gcc") is not None or shutil.which("cc") is not None


def _actual(nominal, which):
    if which.startswith("table"):
        return pincal.perturb(nominal, errors=which)
    return pincal.perturb(nominal, sigma=1e-3, seed=int(which.split("-")[1]))


@pytest.fixture(scope="module")
def nominal():
    return pincal.load_geometry("seed-hexapod")


@pytest.fixture(scope="module")
def calibrations(nominal):
    """(true robot, noise-free L-infinity calibration) per simulated robot."""
    design = pincal.plan(nominal, 40, design="random", seed=11)
    out = {}
    for which in ROBOTS:
        actual = _actual(nominal, which)
        meas = pincal.simulate(nominal, actual, design.poses, noise=0.0, seed=1)
        out[which] = (actual, pincal.calibrate(nominal, meas, method="linf"))
    return out


def _workspace_poses(robot, n, seed):
    """``n`` uniform random poses in the workspace box and its 64 corners."""
    lim = robot.workspace_absolute()
    rng = np.random.default_rng(seed)
    corners = _grid_nodes([lim[k] for k in range(6)])
    return np.concatenate([corners, rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))])


def _true_error(actual, controller, commands, desired):
    """Where the true robot goes when the controller is commanded ``commands``."""
    reached = forward_kinematics(actual, inverse_kinematics(controller, commands)).poses
    e = pose_error(reached, desired)
    return np.linalg.norm(e[:, :3], axis=1).max(), np.linalg.norm(e[:, 3:], axis=1).max()


# --------------------------------------------------------------------------- the claim


@pytest.mark.parametrize("which", ROBOTS)
def test_commands_put_the_true_robot_at_the_desired_poses(calibrations, nominal, which):
    actual, cal = calibrations[which]
    q = _workspace_poses(nominal, 2000, seed=5)
    result = pincal.compensate(cal, q, outside_workspace="allow")
    pos, rot = _true_error(actual, nominal, result.commands, q)
    assert pos <= 1e-9 and rot <= 1e-9, (which, pos, rot)
    # Without compensation the nominal controller misses by the robot's errors.
    pos0, _ = _true_error(actual, nominal, q, q)
    assert pos0 > 1e-4
    # The correction's reported size is what it is.
    np.testing.assert_allclose(result.position_correction,
                               np.linalg.norm(result.commands[:, :3] - q[:, :3], axis=1),
                               rtol=0, atol=1e-15)
    assert np.all(result.position_correction > 1e-5)
    assert result.check_error[0] <= 1e-10 and result.check_error[1] <= 1e-10
    np.testing.assert_allclose(result.readings, inverse_kinematics(cal.calibrated, q),
                               rtol=0, atol=0)


def test_a_bare_robot_and_another_controller(calibrations, nominal):
    """compensate(true robot, ..., controller=) is the exact correction; any controller model
    works, not only the calibration's nominal one."""
    actual, cal = calibrations["table2"]
    other = pincal.perturb(nominal, errors="table4")  # a controller with its own wrong model
    q = _workspace_poses(nominal, 300, seed=6)[64:]
    for robot in (actual, cal):
        result = compensate(robot, q, controller=other, outside_workspace="allow")
        pos, rot = _true_error(actual, other, result.commands, q)
        assert pos <= 1e-9 and rot <= 1e-9
    with pytest.raises(UsageError, match="controller="):
        compensate(actual, q)


def test_refusals_name_the_rows(calibrations, nominal):
    _, cal = calibrations["table2"]
    home = nominal.home_pose
    lim = nominal.workspace_absolute()
    q = np.tile(home, (6, 1))
    q[2, 2] = 1.0  # legs far too short: outside the stroke
    with pytest.raises(InputError, match=r"stroke.*rows \[3\]") as err:
        compensate(cal, q, source="want.csv")
    assert err.value.row == 3 and "want.csv" in str(err.value)
    q = np.tile(home, (6, 1))
    q[4, 2] = -home[2]  # the mirror image below the base: another assembly branch
    with pytest.raises(InputError, match=r"not reached from the home pose.*rows \[5\]"):
        compensate(cal, q)
    # A desired pose on the workspace's edge whose command the correction moves out of it.
    corners = _grid_nodes([lim[k] for k in range(6)])
    res = compensate(cal, corners, outside_workspace="allow")
    assert res.outside_workspace.any()
    first = int(np.argmax(res.outside_workspace))
    q = np.tile(home, (4, 1))
    q[1] = corners[first]
    # Moved out by its (mm-sized) correction only: a warning naming the row and how far.
    with pytest.warns(PincalWarning, match=r"slightly outside the controller's workspace box, "
                                           r"rows \[2\]: .* by up to [0-9.]+ (mm|deg)"):
        res = compensate(cal, q)
    assert res.outside_workspace.tolist() == [False, True, False, False]
    with pytest.warns(PincalWarning, match="outside the controller's workspace"):
        res = compensate(cal, q, outside_workspace="warn")
    assert res.outside_workspace.tolist() == [False, True, False, False]
    # A controller 20 mm off moves the command out by more than 1 % of the box: refused.
    outward = np.sign(corners[first][0] - home[0])
    off = nominal.replace(b_base=nominal.b_base + np.array([0.02 * outward, 0.0, 0.0]))
    with pytest.raises(InputError, match=r"workspace box, rows \[2\].*mm beyond the box.*"
                                         r"by more than 1% of the box's width"):
        compensate(cal, q, controller=off)
    # A desired pose outside the box already: refused whatever the correction.
    q[3] = corners[first] + np.sign(corners[first] - home) * 0.2 * (lim[:, 1] - lim[:, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)  # row 2's, as above
        with pytest.raises(InputError, match=r"rows \[4\].*outside the box already"):
            compensate(cal, q, outside_workspace="error")
    with pytest.raises(InputError, match="non-finite"):
        compensate(cal, [[0, 0, np.nan, 0, 0, 0]])
    with pytest.raises(UsageError, match="outside_workspace"):
        compensate(cal, q, outside_workspace="ignore")


def test_actuators_read_in_revolutions_with_gain_errors(nominal):
    """Readings in revolutions: the controller's gains are nominal, the robot's are not."""
    ctrl = nominal.replace(reading_unit="rev", gains=np.full(6, 5e-3), stroke=(-180.0, 180.0))
    rng = np.random.default_rng(12)
    actual = ctrl.perturbed(delta_b_base=rng.normal(0, 1e-3, (6, 3)),
                            delta_leg_offsets=rng.normal(0, 1e-3, 6),
                            delta_gains=rng.normal(0, 5e-5, 6))
    q = _workspace_poses(nominal, 500, seed=13)[64:]
    res = compensate(actual, q, controller=ctrl, outside_workspace="allow")
    pos, rot = _true_error(actual, ctrl, res.commands, q)
    assert pos <= 1e-9 and rot <= 1e-9
    assert _true_error(actual, ctrl, q, q)[0] > 1e-4


def test_controller_with_other_reading_units_is_refused(calibrations, nominal):
    _, cal = calibrations["table2"]
    rev = nominal.replace(reading_unit="rev", gains=np.full(6, 5e-3), stroke=(-180.0, 180.0))
    with pytest.raises(UsageError, match="rev"):
        compensate(cal, nominal.home_pose, controller=rev)


# --------------------------------------------------------------------------- exports


@pytest.fixture(scope="module")
def exported(calibrations, tmp_path_factory):
    _, cal = calibrations["table5"]
    out = tmp_path_factory.mktemp("export")
    cal.export(python=out / "hexapod.py", c_header=out / "hexapod.h")
    return cal, out


def _random_inner(nominal, n, seed):
    lim = nominal.workspace_absolute()
    inner = lim.mean(axis=1)[:, None] + 0.97 * (lim - lim.mean(axis=1)[:, None])
    return np.random.default_rng(seed).uniform(inner[:, 0], inner[:, 1], size=(n, 6))


def test_exported_python_compensate_equals_pincal(exported, nominal):
    cal, out = exported
    spec = importlib.util.spec_from_file_location("hexapod_export", out / "hexapod.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    src = (out / "hexapod.py").read_text()
    assert "import numpy" not in src and "pincal" not in src.split('"""', 2)[2]
    q = _random_inner(nominal, 300, seed=7)
    want = compensate(cal, q).commands
    got = np.array([mod.compensate(*p) for p in q])
    np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:, 3:], want[:, 3:], rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="stroke"):
        mod.compensate(0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    lim = nominal.workspace_absolute()
    res = compensate(cal, _grid_nodes([lim[k] for k in range(6)]), outside_workspace="allow")
    edge = res.desired[np.argmax(res.outside_workspace)]
    with pytest.raises(ValueError, match="workspace"):
        mod.compensate(*edge)
    np.testing.assert_allclose(mod.compensate(*edge, check=False),
                               res.commands[np.argmax(res.outside_workspace)], rtol=0, atol=1e-9)


@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_exported_c_compensate_equals_pincal(exported, nominal, tmp_path):
    cal, out = exported
    header = (out / "hexapod.h").read_text()
    assert "Cost: about" in header and "tools/bench.py" in header  # measured, and by what
    main = tmp_path / "main.c"
    main.write_text(f'''#include <stdio.h>
#include "{(out / "hexapod.h").as_posix()}"
int main(void) {{
    double p[6], c[6];
    while (scanf("%lf %lf %lf %lf %lf %lf", &p[0], &p[1], &p[2], &p[3], &p[4], &p[5]) == 6) {{
        int st = pincal_compensate(p, c);
        printf("%d %.17g %.17g %.17g %.17g %.17g %.17g\\n", st, c[0], c[1], c[2], c[3], c[4], c[5]);
    }}
    return 0;
}}
''')
    exe = tmp_path / "compensate"
    cc = shutil.which("gcc") or shutil.which("cc")
    subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", str(main), "-o",
                    str(exe), "-lm"], check=True, capture_output=True)
    lim = nominal.workspace_absolute()
    corners = compensate(cal, _grid_nodes([lim[k] for k in range(6)]), outside_workspace="allow")
    q = np.concatenate([_random_inner(nominal, 300, seed=8), corners.desired,
                        [[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]]])
    stdin = "\n".join(" ".join(repr(float(v)) for v in p) for p in q) + "\n"
    res = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True)
    rows = np.array([[float(v) for v in line.split()] for line in res.stdout.strip().splitlines()])
    status, got = rows[:, 0].astype(int), rows[:, 1:]
    assert np.all(status[:300] == 0)
    assert status[-1] in range(1, 7)  # far too short legs: the stroke
    np.testing.assert_array_equal(status[300:-1] == 7, corners.outside_workspace)
    want = np.concatenate([compensate(cal, q[:300]).commands, corners.commands])
    np.testing.assert_allclose(got[:-1, :3], want[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:-1, 3:], want[:, 3:], rtol=0, atol=1e-9)


def test_plain_geometry_export_has_no_correction_unless_a_controller_is_given(nominal, tmp_path,
                                                                               run_cli):
    actual = tmp_path / "actual.yaml"
    assert run_cli("perturb", "seed-hexapod", "--errors", "table2", "-o", actual)[0] == 0
    assert run_cli("export", actual, "--python", tmp_path / "a.py")[0] == 0
    assert "def compensate" not in (tmp_path / "a.py").read_text()
    code, _, err = run_cli("export", actual, "--python", tmp_path / "b.py", "--c-header",
                           tmp_path / "b.h", "--controller", "seed-hexapod")
    assert code == 0, err
    assert "def compensate" in (tmp_path / "b.py").read_text()
    assert "pincal_compensate" in (tmp_path / "b.h").read_text()


# --------------------------------------------------------------------------- grid


def test_multilinear_interpolation_is_exact_for_multilinear_functions():
    rng = np.random.default_rng(3)
    axes = tuple(np.sort(rng.uniform(-1, 1, size=n)) for n in (3, 2, 4, 2, 3, 5))
    coef = rng.normal(size=(64, 2))

    def f(q):  # a multilinear function: every product of distinct coordinates
        out = np.zeros((len(q), 2))
        for j, subset in enumerate(np.ndindex(*(2,) * 6)):
            out += np.prod(np.where(np.array(subset, bool), q, 1.0), axis=1)[:, None] * coef[j]
        return out

    values = f(_grid_nodes(axes)).reshape(tuple(len(a) for a in axes) + (2,))
    lo, hi = np.array([a[0] for a in axes]), np.array([a[-1] for a in axes])
    q = rng.uniform(lo, hi, size=(500, 6))
    np.testing.assert_allclose(_interpolate(axes, values, q), f(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(_interpolate(axes, values, _grid_nodes(axes)),
                               values.reshape(-1, 2), rtol=0, atol=1e-13)


def test_error_bound_formula_is_attained_by_a_quadratic():
    """For f = sum_k c_k q_k^2 (constant second derivatives 2 c_k) the worst interpolation
    error is exactly the bound with no safety factor, crediting opposite signs."""
    c = np.array([1.0, -2.0, 0.5, 3.0, -0.25, 0.0])
    h = np.array([0.3, 0.2, 0.25, 0.1, 0.4, 0.5])
    axes = tuple(np.array([0.0, hk]) for hk in h)
    values = (_grid_nodes(axes) ** 2 @ c).reshape((2,) * 6 + (1,))
    d2 = np.zeros((6, 1)) + 2 * c[:, None]
    bound = _error_bound(h, d2, d2, safety=1.0)[0]
    # The worst pose: the centre along axes with c_k > 0 (error of one sign), nodes elsewhere
    # (or the other way round, whichever is larger).
    pos = np.where(c > 0, h / 2, 0.0)
    neg = np.where(c < 0, h / 2, 0.0)
    worst = max(abs(_interpolate(axes, values, p[None])[0, 0] - (p ** 2) @ c) for p in (pos, neg))
    assert worst == pytest.approx(bound, rel=1e-12)
    assert bound < np.sum(h ** 2 / 8 * np.abs(2 * c))  # tighter than the classical bound


@pytest.mark.parametrize(("which", "nodes", "step"), [
    ("table2", 2, None), ("table2", 3, None), ("table5", 4, None),
    ("random-1", (5, 4, 3, 3, 3, 2), None), ("table3", None, (0.2, 0.3, 0.25, 0.1, 0.12, 0.2)),
])
def test_grid_error_bound_holds_at_10000_random_poses(calibrations, nominal, which, nodes, step):
    actual, cal = calibrations[which]
    grid = correction_grid(cal, nodes, step=step, n_test=2000, seed=1)
    rng = np.random.default_rng(2026)
    lo, hi = np.array([a[0] for a in grid.axes]), np.array([a[-1] for a in grid.axes])
    q = rng.uniform(lo, hi, size=(10_000, 6))
    exact = compensate(cal, q, outside_workspace="allow").commands
    err = np.max(np.abs(grid.commands(q) - exact), axis=0)
    assert np.all(err <= grid.error_bound), (err, grid.error_bound)
    assert np.all(grid.error_bound <= 6 * err)  # and informative, not a vacuous number
    # The true robot, commanded from the table, is within the bound to first order too.
    pos, rot = _true_error(actual, nominal, grid.commands(q), q)
    assert pos <= 1.01 * grid.position_bound and rot <= 1.01 * grid.rotation_bound
    if step is not None:
        assert np.all(grid.spacing <= np.asarray(step) * (1 + 1e-12))


def test_grid_nodes_hold_the_exact_correction(calibrations):
    _, cal = calibrations["table4"]
    grid = correction_grid(cal, 3, n_test=100)
    nodes = grid.nodes
    assert nodes.shape == (3 ** 6, 6)
    np.testing.assert_allclose(grid.commands(nodes),
                               compensate(cal, nodes, outside_workspace="allow").commands,
                               rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="outside the correction grid"):
        grid.interpolate(nodes[-1] + 0.01)
    with pytest.raises(UsageError, match="at least 2 nodes"):
        correction_grid(cal, 1)
    with pytest.raises(UsageError, match="nodes"):
        correction_grid(cal, 40)


# --------------------------------------------------------------------------- any mechanism


class _Axis6Robot:
    """A toy 6-axis robot of another mechanism: reading ``s = a q + b q^2 + c`` per axis."""

    mechanism = "toy-axes"

    def __init__(self, name, a, b, c):
        self.name, self.a, self.b, self.c = name, np.asarray(a), np.asarray(b), np.asarray(c)
        self.reading_unit_si = "m"


def _toy_mechanism():
    def ik(self, robot, poses):
        return robot.a * poses + robot.b * poses ** 2 + robot.c

    def fk(self, robot, readings):
        disc = robot.a ** 2 + 4 * robot.b * (readings - robot.c)
        return 2 * (readings - robot.c) / (robot.a + np.sqrt(disc))

    def box(self, robot):
        return np.array([[-0.2, 0.2]] * 3 + [[-0.1, 0.1]] * 3)

    def unused(self, *args, **kwargs):
        raise NotImplementedError

    body = {name: unused for name in Mechanism.__abstractmethods__}
    body.update(name="toy-axes", inverse_kinematics=ik, forward_kinematics=fk, workspace_box=box)
    return type("ToyMechanism", (Mechanism,), body)


def test_another_mechanism_compensates_through_the_same_functions(monkeypatch):
    module = type(sys)("pincal_toy_mechanism")
    module.ToyMechanism = _toy_mechanism()
    monkeypatch.setitem(sys.modules, "pincal_toy_mechanism", module)
    monkeypatch.setitem(REGISTRY, "toy-axes", "pincal_toy_mechanism:ToyMechanism")
    nominal = _Axis6Robot("toy", np.ones(6), np.zeros(6), np.zeros(6))
    rng = np.random.default_rng(4)
    true = _Axis6Robot("toy-true", 1 + rng.normal(0, 1e-3, 6), rng.normal(0, 0.05, 6),
                       rng.normal(0, 1e-3, 6))
    q = rng.uniform(-0.09, 0.09, size=(200, 6))
    res = compensate(true, q, controller=nominal, outside_workspace="allow")
    mech = module.ToyMechanism()
    reached = mech.forward_kinematics(true, mech.inverse_kinematics(nominal, res.commands))
    np.testing.assert_allclose(reached, q, rtol=0, atol=1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        grid = correction_grid(true, 3, controller=nominal, n_test=500)
    q = rng.uniform(grid.nodes.min(0), grid.nodes.max(0), size=(10_000, 6))
    exact = compensate(true, q, controller=nominal, outside_workspace="allow").commands
    assert np.all(np.abs(grid.commands(q) - exact).max(axis=0) <= grid.error_bound)


# --------------------------------------------------------------------------- command line


@pytest.fixture(scope="module")
def cal_folder(calibrations, tmp_path_factory):
    _, cal = calibrations["table2"]
    return cal.write(tmp_path_factory.mktemp("cal") / "cal")


def test_cli_commands_keep_units_and_extra_columns(cal_folder, nominal, tmp_path, run_cli):
    from pincal.calibration import Calibration
    from pincal.cli.common import read_poses as read_table

    cal = Calibration.read(cal_folder)
    q = _random_inner(nominal, 5, seed=9)
    lines = ["id,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,note"]
    lines += [f"P{k},{','.join(repr(float(v)) for v in p)},n{k}" for k, p in enumerate(q)]
    (tmp_path / "want.csv").write_text("\n".join(lines) + "\n")
    code, out, err = run_cli("compensate", cal_folder / "calibrated.yaml", tmp_path / "want.csv",
                             "-o", tmp_path / "cmd.csv")
    assert code == 0, err
    assert "correction: position max" in out
    t = read_table(tmp_path / "cmd.csv")
    assert t.header == ["id", "note", "x_m", "y_m", "z_m", "roll_rad", "pitch_rad", "yaw_rad",
                        "correction_position_m", "correction_rotation_rad"]
    assert t.passthrough["id"] == [f"P{k}" for k in range(5)]
    got = np.concatenate([t.values["position"], t.values["orientation"]], axis=1)
    want = compensate(cal, q)
    np.testing.assert_array_equal(got, want.commands)
    np.testing.assert_array_equal(np.array(t.passthrough["correction_position_m"], float),
                                  want.position_correction)
    code, _, err = run_cli("compensate", cal_folder, tmp_path / "want.csv", "-o",
                           tmp_path / "mm.csv", "--units", "mm,deg", "--controller",
                           "seed-hexapod")
    assert code == 0, err
    assert read_table(tmp_path / "mm.csv").units == {"position": "mm", "orientation": "deg"}
    (tmp_path / "far.csv").write_text("id,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad\n"
                                      "A,0,0,3.0912,0,0,0\nB,0,0,1.0,0,0,0\n")
    code, _, err = run_cli("compensate", cal_folder, tmp_path / "far.csv", "-o",
                           tmp_path / "far-out.csv")
    assert code == 3 and "rows [2]" in err and "stroke" in err
    assert not (tmp_path / "far-out.csv").exists()


def test_cli_grid(cal_folder, tmp_path, run_cli):
    from pincal.cli.common import read_poses as read_table

    code, out, err = run_cli("compensate", cal_folder, "--grid", "3,3,3,2,2,2", "-o",
                             tmp_path / "grid.csv", "--test-poses", "500")
    assert code == 0, err
    assert "interpolation error bound" in out
    text = (tmp_path / "grid.csv").read_text()
    assert "# " in text and "interpolation error bound" in text and "C order" in text
    t = read_table(tmp_path / "grid.csv")
    assert t.n_rows == 27 * 8 and t.units == {"position": "mm", "orientation": "deg"}
    assert "dx_mm" in t.passthrough and "dyaw_deg" in t.passthrough
    code, _, err = run_cli("compensate", cal_folder, "--grid", "150mm,5deg", "-o",
                           tmp_path / "g2.csv", "--test-poses", "0")
    assert code == 0, err
    code, _, err = run_cli("compensate", cal_folder, "-o", tmp_path / "g3.csv")
    assert code == 2 and "POSES.csv" in err
    code, _, err = run_cli("compensate", cal_folder, "--grid", "3cm", "-o", tmp_path / "g3.csv")
    assert code == 2 and "--grid" in err


def test_front_door_names():
    assert pincal.compensate is compensate and pincal.correction_grid is correction_grid
    assert {"compensate", "correction_grid", "Compensation", "CorrectionGrid"} <= set(dir(pincal))


def test_compensate_takes_the_poses_plan_wrote(tmp_path, run_cli):
    """A design puts poses on the faces of the workspace box; their commands, moved out by the
    correction, are a warning naming the rows and how far in the file's units, not a refusal.
    A stroke refusal names the file, the row and the desired pose in the file's columns."""
    nominal = pincal.load_geometry("seed-hexapod")
    actual = pincal.perturb(nominal, errors="table4")
    meas = pincal.simulate(nominal, actual, pincal.plan(nominal, 30, design="random", seed=1).poses,
                           instrument="pose", seed=2)
    pincal.calibrate(nominal, meas, method="ls").write(tmp_path / "cal")
    code, _, err = run_cli("plan", "seed-hexapod", "--poses", 20, "--design", "factorial",
                           "-o", tmp_path / "plan.csv")
    assert code == 0, err
    code, out, err = run_cli("compensate", tmp_path / "cal", tmp_path / "plan.csv",
                             "-o", tmp_path / "cmd.csv")
    assert code == 0, err
    assert "slightly outside the controller's workspace box, rows [" in err
    assert re.search(r"(x|y|z)_mm by up to [0-9.]+ mm", err), err
    assert "wrote 20 commands" in out
    # A pose the legs cannot reach: the file, the row, the pose in its own columns.
    (tmp_path / "far.csv").write_text("x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg\n"
                                      "0,0,3091.2,0,0,0\n0,0,4600,0,0,0\n")
    code, _, err = run_cli("compensate", tmp_path / "cal", tmp_path / "far.csv",
                           "-o", tmp_path / "cmd2.csv")
    assert code == 3 and "far.csv, row 2" in err and "rows [2]" in err
    assert "z_mm = 4600" in err and "roll_deg = 0" in err and "stroke" in err
    assert not (tmp_path / "cmd2.csv").exists()
