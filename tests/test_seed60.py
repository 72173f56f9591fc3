"""The paper's 60-parameter model as published: linear, always completes, and writes a
geometry only when that geometry assembles and improves the robot."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import pincal
from pincal.calibration import Calibration
from pincal.error_models.base import finite_difference_jacobian
from pincal.exceptions import InputError, PincalWarning, UsageError
from pincal.io.measurement_file import write_measurements
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.seed60_geometry import geometry_gate
from pincal.rotations import pose_error
from tests.conftest import random_poses

Z = np.zeros((6, 3))


@pytest.fixture(scope="module")
def designs(seed_geometry):
    """Three fit designs (32 poses) and 24 held-out poses, planned once."""
    out = {kind: pincal.plan(seed_geometry, 32, design=kind, seed=1).poses
           for kind in ("random", "factorial", "coordinate-exchange")}
    out["held_out"] = pincal.plan(seed_geometry, 24, design="random", seed=99).poses
    return out


def _measure(nominal, actual, poses, seed, noise=1e-5):
    return pincal.simulate(nominal, actual, poses, noise=noise, seed=seed)


# ------------------------------------------------------------------ the model is linear
def test_seed60_is_the_linear_model_of_eq22(seed_geometry, rng):
    m = Seed60Model(seed_geometry)
    poses = random_poses(seed_geometry, 12, rng)
    s = inverse_kinematics(seed_geometry, poses)
    delta = rng.normal(0, 1e-3, 60)
    measured = poses + rng.normal(0, 1e-4, poses.shape)
    J = m.jacobian(m.zero(), s, poses)
    # The residuals are exactly the paper's δΩ_m - J δp (eqs. 25-26) ...
    r, _ = m.residuals(delta, s, measured)
    np.testing.assert_allclose(r, pose_error(measured, poses) - np.einsum("nkp,p->nk", J, delta),
                               rtol=0, atol=1e-12)
    # ... J does not depend on the estimate, and is the derivative of the prediction.
    np.testing.assert_allclose(m.jacobian(delta, s, m.predict(delta, s)), J, rtol=0, atol=1e-12)
    np.testing.assert_allclose(finite_difference_jacobian(m, m.zero(), s, h=1e-6), J,
                               rtol=0, atol=1e-8)
    np.testing.assert_allclose(m.pose_errors(delta, poses), np.einsum("nkp,p->nk", J, delta),
                               rtol=0, atol=1e-15)
    # A huge estimate (whose geometry would not assemble) still evaluates.
    big = np.full(60, 0.2)
    assert np.all(np.isfinite(m.predict(big, s)))


def test_seed60_with_gains_is_refused(seed_geometry, rng):
    meas = _measure(seed_geometry, seed_geometry, random_poses(seed_geometry, 16, rng), 0)
    with pytest.raises(UsageError, match="no actuator gains"):
        pincal.calibrate(seed_geometry, meas, model="seed60", gains=True)


# ------------------------------------------------------------------ the record
def test_a_calibration_without_geometry_is_recorded_whole(seed_geometry, designs, tmp_path):
    actual = pincal.perturb(seed_geometry, errors="table2")
    meas = _measure(seed_geometry, actual, designs["coordinate-exchange"], 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        cal = pincal.calibrate(seed_geometry, meas, model="seed60", method="linf")
    assert not cal.has_geometry and cal.calibrated is None
    assert cal.geometry_gate["written"] is False and "worse" in cal.no_geometry_reason
    # The 60 parameters with names and SI units, the linear prediction at every pose.
    assert len(cal.parameters) == 60
    assert {p.unit for p in cal.parameters} == {"m", "rad"}
    assert cal.parameter("du2_y").unit == "rad" and cal.parameter("b4_z").unit == "m"
    assert cal.linear_prediction.shape == (32, 6)
    np.testing.assert_allclose(cal.residuals_before - cal.linear_prediction, cal.residuals_after,
                               rtol=0, atol=1e-15)
    em = Seed60Model(seed_geometry)
    delta = np.array([p.value for p in cal.parameters])
    q0 = forward_kinematics(seed_geometry, meas.readings).poses
    np.testing.assert_allclose(cal.linear_prediction, em.pose_errors(delta, q0), rtol=0, atol=1e-12)
    assert cal.after_model == "linear model" and cal.after.position_max < cal.before.position_max
    assert "no calibrated geometry" in cal.summary()

    folder = cal.write(tmp_path / "c")
    assert sorted(p.name for p in folder.iterdir()) == ["calibration.json", "nominal.yaml"]
    back = Calibration.read(folder)
    assert back == cal and back.calibrated is None
    np.testing.assert_array_equal(back.linear_prediction, cal.linear_prediction)
    assert back.geometry_gate == cal.geometry_gate
    d = json.loads((folder / "calibration.json").read_text())
    assert d["calibrated"] is None and d["summary"]["geometry_written"] is False
    assert len(d["residuals"]["linear_prediction"]) == 32

    # Everything that needs a geometry says so, with the reason.
    for call in (lambda: pincal.validate(back, meas), lambda: pincal.certify(back),
                 lambda: back.export(urdf=tmp_path / "x.urdf"), lambda: back.to_urdf(tmp_path / "y")):
        with pytest.raises(InputError, match="needs a calibrated geometry.*worse than the nominal"):
            call()


def test_commands_refuse_a_calibration_without_geometry_clearly(seed_geometry, designs, tmp_path,
                                                                run_cli):
    actual = pincal.perturb(seed_geometry, errors="table2")
    meas = tmp_path / "m.csv"
    val = tmp_path / "v.csv"
    write_measurements(meas, _measure(seed_geometry, actual, designs["factorial"], 1))
    write_measurements(val, _measure(seed_geometry, actual, designs["held_out"], 2))
    out = tmp_path / "s60"
    code, stdout, err = run_cli("calibrate", "seed-hexapod", meas, "--model", "seed60",
                                "--validation", val, "-o", out)
    assert code == 0, err
    assert "no calibrated.yaml" in stdout and "no validation.json without a geometry" in stdout
    assert "calibration.json holds the 60 identified parameters" in stdout
    assert not (out / "validation.json").exists() and not (out / "calibrated.yaml").exists()
    for args in (("validate", out, val), ("validate", out / "calibrated.yaml", val),
                 ("certify", out), ("export", out, "--urdf", tmp_path / "r.urdf"),
                 ("fk", out / "calibrated.yaml", meas, "-o", tmp_path / "fk.csv")):
        code, _, err = run_cli(*args)
        assert code == 3, (args, err)
        assert "needs a calibrated geometry, and this seed60 calibration has none" in err, args
        assert "--model physical" in err
    code, stdout, err = run_cli("report", out, "--no-scene")
    assert code == 0, err
    assert "has no calibrated geometry" in stdout
    assert "No calibrated geometry (no calibrated.yaml)" in (out / "report.html").read_text()


# ------------------------------------------------------------------ always completes
@pytest.fixture(scope="module")
def demo_measurements(demo_run):
    out, _ = demo_run
    return out / "measurements.csv", out / "validation_measurements.csv"


def _calibrate_both_methods(run_cli, meas, out, *extra):
    out.mkdir(parents=True, exist_ok=True)
    for method in ("linf", "ls"):
        code, stdout, err = run_cli("calibrate", "seed-hexapod", meas, "--model", "seed60",
                                    "--method", method, "-o", out / method, *extra)
        assert code == 0, err
        # It says what it wrote and why, and the folder holds exactly that.
        assert ("calibrated.yaml written" in stdout) != ("no calibrated.yaml: " in stdout)
        assert (out / method / "calibrated.yaml").exists() == ("calibrated.yaml written" in stdout)
        assert f"wrote {out / method / 'calibration.json'}" in stdout


def test_calibrate_seed60_exits_0_on_the_demo(demo_measurements, tmp_path, run_cli):
    meas, val = demo_measurements
    _calibrate_both_methods(run_cli, meas, tmp_path / "cv")
    _calibrate_both_methods(run_cli, meas, tmp_path / "val", "--validation", val)


@pytest.mark.parametrize("errors", ["table3", "table4", "table5"])
def test_calibrate_seed60_exits_0_on_the_papers_error_tables(seed_geometry, tmp_path, run_cli,
                                                             errors, designs):
    meas = tmp_path / "m.csv"
    actual = pincal.perturb(seed_geometry, errors=errors)
    write_measurements(meas, _measure(seed_geometry, actual, designs["coordinate-exchange"], 5))
    _calibrate_both_methods(run_cli, meas, tmp_path)


def test_calibrate_seed60_exits_0_on_random_robots_with_millimetre_errors(seed_geometry, designs,
                                                                          tmp_path, run_cli):
    """24 robots, every joint coordinate and leg offset off by 0.5-3 mm (random sign), CMM-like
    noise, three designs, both methods: exit 0 every time, and a written geometry is never
    one that makes the robot worse at fresh poses."""
    fresh = random_poses(seed_geometry, 60, np.random.default_rng(5))
    written = 0
    kinds = ("random", "factorial", "coordinate-exchange")
    for k in range(24):
        rng = np.random.default_rng([17, k])

        def err(*shape, rng=rng):
            return rng.uniform(0.5e-3, 3e-3, shape) * rng.choice([-1.0, 1.0], shape)

        actual = seed_geometry.perturbed(err(6, 3), err(6, 3), err(6))
        meas = tmp_path / f"m{k}.csv"
        write_measurements(meas, _measure(seed_geometry, actual, designs[kinds[k % 3]], k))
        before = np.abs(pose_error(forward_kinematics(actual, inverse_kinematics(
            seed_geometry, fresh)).poses, fresh)[:, :3]).max()
        for method in ("linf", "ls"):
            out = tmp_path / f"c{k}{method}"
            code, stdout, err_ = run_cli("calibrate", "seed-hexapod", meas, "--model", "seed60",
                                         "--method", method, "-o", out)
            assert code == 0, (k, method, err_)
            cal = Calibration.read(out)
            assert len(cal.parameters) == 60 and cal.linear_prediction.shape == (32, 6)
            if cal.has_geometry:
                written += 1
                after = np.abs(pose_error(forward_kinematics(actual, inverse_kinematics(
                    cal.calibrated, fresh)).poses, fresh)[:, :3]).max()
                assert after < before, (k, method)
            else:
                assert "no calibrated.yaml: " in stdout
    assert written < 48  # with errors on every joint the paper's geometry hardly ever helps


# ------------------------------------------------------------------ the gate, both ways
def test_geometry_is_written_when_it_assembles_and_improves_held_out_poses(seed_geometry, designs,
                                                                           tmp_path, run_cli):
    """A base frame 2 mm off along x is an error the paper's linear model represents exactly
    (a common shift of the base joints): the geometry of its δl, δa, δb assembles and lowers
    the error at held-out poses (a little), so it is written."""
    actual = seed_geometry.perturbed(Z, np.tile([2e-3, 0.0, 0.0], (6, 1)), np.zeros(6))
    meas = tmp_path / "m.csv"
    val = tmp_path / "v.csv"
    write_measurements(meas, _measure(seed_geometry, actual, designs["coordinate-exchange"], 1,
                                      noise=1e-6))
    write_measurements(val, _measure(seed_geometry, actual, designs["held_out"], 2, noise=1e-6))
    for extra in ((), ("--validation", val)):
        out = tmp_path / f"c{len(extra)}"
        code, stdout, err = run_cli("calibrate", "seed-hexapod", meas, "--model", "seed60",
                                    "-o", out, *extra)
        assert code == 0, err
        assert "calibrated.yaml written" in stdout and "lowers the error at held-out poses" in stdout
        cal = Calibration.read(out / "calibrated.yaml")
        assert cal.has_geometry and cal.after_model == "geometry"
        gate = cal.geometry_gate
        assert gate["written"] and gate["assembles"]["failed"] == 0
        held = gate["held_out"]
        assert held["geometry"]["weighted_max_m"] < held["nominal"]["weighted_max_m"]
        assert held["geometry"]["weighted_rms_m"] < held["nominal"]["weighted_rms_m"]
        assert ("cross-validation" in held["source"]) == (not extra)
        if extra:  # the validation the command writes agrees with the gate's numbers
            v = json.loads((out / "validation.json").read_text())
            assert v["after"]["position"]["maximum"] < v["before"]["position"]["maximum"]
        # residuals after are the written geometry's; the linear fit is kept beside them
        assert cal.linear_fit.position_max < cal.after.position_max < cal.before.position_max
        assert "du1_x" in cal.calibrated.metadata["calibration"]["left_out"]


def test_geometry_is_not_written_when_it_does_not_assemble(seed_geometry, designs):
    """The gate's first check, on an estimate whose geometry has no pose at the readings."""
    actual = pincal.perturb(seed_geometry, errors="table4")
    meas = _measure(seed_geometry, actual, designs["random"], 4)
    em = Seed60Model(seed_geometry)
    delta = np.zeros(60)
    delta[0] = -1.5  # leg 1 1.5 m shorter: no pose reaches most of the readings
    ok, rec, r = geometry_gate(em, delta, seed_geometry, meas, meas, None, np.ones(6),
                               refit=lambda m: np.zeros(60))
    assert not ok and r is None
    assert "does not assemble at" in rec["reason"] and rec["assembles"]["failed"] > 0


def test_geometry_is_not_written_when_it_does_not_improve_held_out_poses(seed_geometry, designs):
    """The last check alone: a physical estimate fitted to one robot, held out on another robot
    (its geometry assembles and fits the fit poses, but not the held-out ones)."""
    a1 = pincal.perturb(seed_geometry, errors="table4")
    a2 = pincal.perturb(seed_geometry, errors="table5")
    meas = _measure(seed_geometry, a1, designs["coordinate-exchange"], 4)
    other = _measure(seed_geometry, a2, designs["held_out"], 5)
    same = _measure(seed_geometry, a1, designs["held_out"], 6)
    em = PhysicalModel(seed_geometry)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        fit = calibrate_hexapod(seed_geometry, meas, method="ls", outliers="off")
    w = fit.weights
    ok, rec, _ = geometry_gate(em, fit.delta, seed_geometry, meas, meas, same, w, refit=None)
    assert ok and "lowers the error at held-out poses" in rec["reason"]
    ok, rec, _ = geometry_gate(em, fit.delta, seed_geometry, meas, meas, other, w, refit=None)
    assert not ok and "does not lower the error at held-out poses" in rec["reason"]
    assert rec["assembles"]["failed"] == 0 and rec["fit"]["geometry"]["weighted_max_m"] < 1e-4


def test_cross_validation_needs_enough_poses(seed_geometry, rng):
    actual = pincal.perturb(seed_geometry, errors="table3")
    meas = _measure(seed_geometry, actual, random_poses(seed_geometry, 8, rng), 0, noise=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        cal = pincal.calibrate(seed_geometry, meas, model="seed60", outliers="off")
    assert not cal.has_geometry
    # 8 poses: either the geometry already fails, or no fold can be held out.
    assert any(s in cal.no_geometry_reason for s in ("too few poses", "worse", "does not"))


def test_geometry_check_off_writes_no_geometry(seed_geometry, rng):
    actual = pincal.perturb(seed_geometry, errors="table3")
    meas = _measure(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        res = calibrate_hexapod(seed_geometry, meas, model="seed60", geometry_check=False)
    assert res.calibrated is None and "not checked" in res.notes["geometry"]["reason"]
    assert res.linear_prediction.shape == (32, 6)
    from pincal.mechanisms.hexapod.certification import certify_calibration

    with pytest.raises(InputError, match="needs a calibrated geometry.*not checked"):
        certify_calibration(res, meas)


def test_measurements_object_round_trip_keeps_measurements(seed_geometry, rng):
    """held_out is recorded by its source, not as data (the record stays JSON)."""
    actual = pincal.perturb(seed_geometry, errors="table3")
    meas = _measure(seed_geometry, actual, random_poses(seed_geometry, 32, rng), 0)
    held = Measurements(meas.readings[:8], meas.poses[:8], source="held.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PincalWarning)
        cal = pincal.calibrate(seed_geometry, meas, model="seed60", held_out=held)
    assert cal.options["held_out"] == {"source": "held.csv", "poses": 8, "sha256": None}
    json.dumps(cal.to_dict())
