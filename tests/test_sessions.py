"""Measurement sessions, re-registration of a moved instrument, gauge-invariant answers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pincal
from pincal.error_models.frames import compose_poses
from pincal.measurements import Measurements, combine_sessions
from pincal.validation import validate_robot

TRACKERS = {
    "day1": np.array([2.1, -1.4, 0.35, np.radians(1.5), np.radians(-2.0), np.radians(95.0)]),
    "day2": np.array([-1.8, 2.6, 0.2, np.radians(-1.0), np.radians(0.8), np.radians(-130.0)]),
}
MOVE = np.array([0.0012, -0.0011, 0.0004, np.radians(0.15), np.radians(-0.2), 0.0])
PROBE = np.array([0.045, -0.03, 0.055, 0.0, 0.0, np.radians(30.0)])


@pytest.fixture(scope="module")
def robots():
    nominal = pincal.load_geometry("seed-hexapod").replace(
        reading_unit="rev", gains=np.full(6, 0.005), stroke=(-180.0, 180.0))
    truth = pincal.perturb(nominal, errors="table4")
    rng = np.random.default_rng(5)
    truth = truth.replace(gains=nominal.gain_values * (1 + rng.uniform(-0.03, 0.03, 6)))
    return nominal, truth


def session(nominal, truth, tracker, n, seed, noise=0.0, name=""):
    robot = truth.replace(instrument_T_base=tracker, output_T_target=PROBE)
    poses = pincal.plan(nominal, n, design="random", seed=seed).poses
    m = pincal.simulate(nominal, robot, poses, instrument="pose", noise=noise, seed=seed + 1000)
    return m if not name else Measurements(m.readings, m.poses, ids=m.ids,
                                           sessions=(name,) * len(m))


def two_days(nominal, truth, noise=0.0):
    return combine_sessions([session(nominal, truth, TRACKERS["day1"], 40, 1, noise),
                             session(nominal, truth, TRACKERS["day2"], 40, 2, noise)],
                            ["day1", "day2"])


def calibrate(nominal, meas, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        return pincal.calibrate(nominal, meas, gains=True, unknown_frames=("instrument", "target"),
                                **kw)


@pytest.mark.parametrize("residual", ["pose", "leg"])
def test_a_moved_instrument_registered_explains_a_third_session_to_1e_9(robots, residual):
    nominal, truth = robots
    meas = two_days(nominal, truth)
    assert meas.session_names == ("day1", "day2") and len(set(meas.ids)) == 80
    cal = calibrate(nominal, meas, method="ls", residual=residual)
    assert set(cal.frames.by_session) == {"day1", "day2"}
    # Each session's frame, re-expressed in the true base frame, is the true one: the
    # calibrated robot and frames predict every measurement exactly.
    assert np.max(np.abs(cal.residuals_after)) < 1e-9
    third = session(nominal, truth, compose_poses(MOVE, TRACKERS["day2"]), 25, 3, name="day2")
    v = pincal.validate(cal, third, register="instrument")
    assert np.max(np.abs(v.errors_after_registered)) < 1e-9
    assert v.after.position_rms > 1e-3  # raw: the bump of the tracker, seen over the lever arm
    moved = v.registration["sessions"]["day2"]
    assert moved["moved_m"] == pytest.approx(np.linalg.norm(
        -_R(MOVE).T @ MOVE[:3]), rel=0.05)  # ~1.7 mm
    assert np.degrees(moved["turned_rad"]) == pytest.approx(0.25, rel=0.01)
    back = pincal.ValidationResult.from_dict(v.to_dict())
    np.testing.assert_array_equal(back.errors_after_registered, v.errors_after_registered)


def _R(pose):
    from pincal.rotations import rpy_to_matrix

    return rpy_to_matrix(pose[3:])


def test_registered_validation_is_within_10_percent_of_the_oracle(robots):
    nominal, truth = robots
    meas = two_days(nominal, truth, noise=1e-4)
    cal = calibrate(nominal, meas, method="ls")
    tracker3 = compose_poses(MOVE, TRACKERS["day2"])
    third = session(nominal, truth, tracker3, 40, 7, noise=1e-4, name="day3")
    mine = pincal.validate(cal, third, register="instrument").after_registered.position_rms
    oracle_robot = truth.replace(instrument_T_base=tracker3, output_T_target=PROBE)
    oracle = validate_robot(oracle_robot, nominal, third,
                            register="instrument").after_registered.position_rms
    assert mine <= 1.10 * oracle, (mine, oracle)
    assert oracle == pytest.approx(np.sqrt(3) * 1e-4, rel=0.3)  # the noise, nothing else


def test_sessions_need_their_instrument_frame_identified(robots):
    nominal, truth = robots
    meas = two_days(nominal, truth)
    with pytest.raises(pincal.UsageError, match="--unknown-frames instrument"):
        pincal.calibrate(nominal, meas, gains=True)


def test_sessions_from_files_or_a_column_on_the_command_line(robots, tmp_path, run_cli):
    nominal, truth = robots
    from pincal.mechanisms.hexapod.geometry_file import write_geometry

    write_geometry(tmp_path / "g.yaml", nominal)
    pincal.write_measurements(tmp_path / "mon.csv",
                              session(nominal, truth, TRACKERS["day1"], 40, 1), nominal)
    pincal.write_measurements(tmp_path / "tue.csv",
                              session(nominal, truth, TRACKERS["day2"], 40, 2), nominal)
    code, out, err = run_cli("calibrate", tmp_path / "g.yaml", tmp_path / "mon.csv",
                             tmp_path / "tue.csv", "--method", "ls", "--gains",
                             "--unknown-frames", "instrument,target", "-o", tmp_path / "cal")
    assert code == 0, err
    assert "2 measurement sessions" in out and "mon: 40 poses" in out and "tue: 40 poses" in out
    cal = pincal.Calibration.read(tmp_path / "cal")
    assert cal.measurements.session_names == ("mon", "tue")
    assert cal.measurements.ids[0] == "mon/row 1"  # ids repeated across files are prefixed
    np.testing.assert_allclose(cal.calibrated.instrument_T_base, cal.frames.by_session["mon"],
                               rtol=0, atol=0)
    # One file with a session column reads the same sessions.
    merged = combine_sessions([pincal.read_measurements(tmp_path / p, nominal)
                               for p in ("mon.csv", "tue.csv")], ["mon", "tue"])
    pincal.write_measurements(tmp_path / "both.csv", merged, nominal)
    again = pincal.read_measurements(tmp_path / "both.csv", nominal)
    assert again.session_names == ("mon", "tue") and again.sessions == merged.sessions


# ---------------------------------------------------------------------- gauge invariance
@pytest.fixture(scope="module")
def probe_at_origin(robots):
    """One session whose probe sits at the platform origin: the target frame's parameters
    are then redundant (the platform joints absorb them)."""
    nominal, truth = robots
    robot = truth.replace(instrument_T_base=TRACKERS["day1"], output_T_target=None)
    poses = pincal.plan(nominal, 48, design="random", seed=11).poses
    check = pincal.plan(nominal, 20, design="random", seed=12).poses
    sim = pincal.simulate(nominal, robot, poses, instrument="pose", noise=5e-5, seed=13)
    val = pincal.simulate(nominal, robot, check, instrument="pose", noise=0.0, seed=14)
    return nominal, sim, val


def _fit(nominal, meas, frames, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        return pincal.calibrate(nominal, meas, method=method, gains=True, unknown_frames=frames,
                                outliers="off")


#: Agreement of equivalent set-ups: 1e-6 for least squares (a unique smooth optimum); for
#: L∞ and L1 (an optimal face, tie-broken to the least-squares point within 1e-6 of the
#: minimax value, then one nonlinear step) the tie-break's slack leaves ~2e-6.
AGREE = {"ls": 1e-6, "linf": 1e-5, "l1": 1e-5}


@pytest.mark.parametrize("method", ["ls", "linf", "l1"])
def test_redundant_frame_parameters_in_or_out_give_the_same_answers(probe_at_origin, method):
    nominal, sim, val = probe_at_origin
    a = _fit(nominal, sim, ("instrument",), method)
    b = _fit(nominal, sim, ("instrument", "target"), method)
    assert len(b.parameters) == len(a.parameters) + 6 and b.rank == a.rank
    scale = np.max(np.abs(a.residuals_after))
    tol = AGREE[method]
    assert b.objective_after == pytest.approx(a.objective_after, rel=tol)
    # The same point: the same predicted measurements at the fit poses ...
    np.testing.assert_allclose(b.residuals_after, a.residuals_after, rtol=0, atol=tol * scale)
    # ... and at poses not used in the fit.
    va, vb = pincal.validate(a, val), pincal.validate(b, val)
    np.testing.assert_allclose(vb.errors_after, va.errors_after, rtol=0,
                               atol=tol * max(scale, np.max(np.abs(va.errors_after))))


@pytest.mark.parametrize("method", ["ls", "linf"])
def test_poses_re_expressed_in_another_instrument_frame_give_the_same_answers(probe_at_origin,
                                                                              method):
    nominal, sim, val = probe_at_origin
    move = np.array([0.4, -2.0, 1.1, np.radians(30.0), np.radians(-50.0), np.radians(120.0)])

    def moved(m):
        return Measurements(m.readings, compose_poses(np.broadcast_to(move, m.poses.shape), m.poses),
                            ids=m.ids)

    a = _fit(nominal, sim, ("instrument", "target"), method)
    b = _fit(nominal, moved(sim), ("instrument", "target"), method)
    scale = np.max(np.abs(a.residuals_after))
    tol = AGREE[method]
    assert b.objective_after == pytest.approx(a.objective_after, rel=tol)
    np.testing.assert_allclose(b.residuals_after, a.residuals_after, rtol=0, atol=tol * scale)
    assert b.calibrated.equals(a.calibrated, atol=1e-7)  # the gauge-fixed geometry is the same
    va, vb = pincal.validate(a, val), pincal.validate(b, moved(val))
    np.testing.assert_allclose(vb.errors_after, va.errors_after, rtol=0, atol=tol * scale)


def test_the_certificate_sees_each_session_through_its_own_frame(robots):
    """The certificate's rows are the fit's: every session through its own instrument
    frame (not the first session's for all), and as many identifiable directions."""
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.mechanisms import mechanism_of

    nominal, truth = robots
    meas = two_days(nominal, truth.replace(gains=nominal.gain_values))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        cal = pincal.calibrate(nominal, meas, method="linf",
                               unknown_frames=("instrument", "target"))
    problem = mechanism_of(cal.calibrated).certification_problem(cal, cal.fit_measurements)
    # Noise-free data fitted exactly: the linearised rows' right-hand side is the fit's
    # residual, in both sessions (1.6 m on the second when it used the first's frame).
    per_session = [np.max(np.abs(problem.b[np.isin(problem.row_pose,
                                                   np.nonzero(meas.session_index == k)[0])]))
                   for k in range(2)]
    assert max(per_session) < 1e-7
    # The certificate fixes calibrate's gauge (six equations on the base joints, six on the
    # platform's): what remains is exactly the identifiable set, every direction of it.
    rank_all, n_all, n_gauge = problem.identifiable
    assert (rank_all, n_all, n_gauge) == (cal.rank, len(cal.parameters), 12)
    assert len(problem.parameter_names) == len(cal.parameters) - n_gauge
    rank = analyse_identifiability(problem.A, list(problem.parameter_names)).rank
    assert rank == cal.rank == len(problem.parameter_names)


# ---------------------------------------------------------------------- ids and sessions
def _labelled(meas, session_name, ids):
    return Measurements(meas.readings, meas.poses, ids=ids, sessions=(session_name,) * len(meas))


def test_ids_restarting_in_each_session_are_prefixed_and_repeats_within_one_refused(robots):
    nominal, truth = robots
    a = session(nominal, truth, TRACKERS["day1"], 5, 1)
    b = session(nominal, truth, TRACKERS["day2"], 5, 2)
    ids = tuple(f"P{k:03d}" for k in range(5))
    both = Measurements(np.vstack([a.readings, b.readings]), np.vstack([a.poses, b.poses]),
                        ids=ids + ids, sessions=("mon",) * 5 + ("tue",) * 5, source="f.csv")
    assert both.ids[0] == "mon/P000" and both.ids[5] == "tue/P000"
    assert len(set(both.ids)) == 10
    with pytest.raises(pincal.InputError, match=r"f.csv.*'P001' is repeated in session 'mon' "
                                                r"\(rows 2 and 4\)"):
        Measurements(a.readings, a.poses, ids=("P000", "P001", "P002", "P001", "P004"),
                     sessions=("mon",) * 5, source="f.csv")


def test_combined_sessions_round_trip_through_a_file(robots, tmp_path):
    nominal, truth = robots
    day1 = _labelled(session(nominal, truth, TRACKERS["day1"], 6, 1), "day1",
                     tuple(f"P{k}" for k in range(6)))
    pincal.write_measurements(tmp_path / "day1.csv", day1, nominal)
    pincal.write_measurements(tmp_path / "day2.csv",
                              session(nominal, truth, TRACKERS["day2"], 6, 2), nominal)
    parts = [pincal.read_measurements(tmp_path / f, nominal) for f in ("day1.csv", "day2.csv")]
    assert "id" in parts[0].passthrough and "session" in parts[0].passthrough
    merged = combine_sessions(parts, ["a", "b"])
    assert merged.session_names == ("day1", "b")  # a file's own labels win
    pincal.write_measurements(tmp_path / "both.csv", merged, nominal)
    back = pincal.read_measurements(tmp_path / "both.csv", nominal)
    assert back.ids == merged.ids and back.sessions == merged.sessions
    np.testing.assert_allclose(back.poses, merged.poses, rtol=0, atol=1e-12)


def test_file_names_that_are_not_session_names_still_make_sessions(robots, tmp_path, run_cli):
    nominal, truth = robots
    from pincal.mechanisms.hexapod.geometry_file import write_geometry

    write_geometry(tmp_path / "g.yaml", nominal)
    names = ["tracker run 1.csv", "2024-05-17_leica_at960_session_afternoon_second_half.csv"]
    for name, (tracker, seed) in zip(names, ((TRACKERS["day1"], 1), (TRACKERS["day2"], 2))):
        pincal.write_measurements(tmp_path / name, session(nominal, truth, tracker, 30, seed),
                                  nominal)
    code, out, err = run_cli("calibrate", tmp_path / "g.yaml", *(tmp_path / n for n in names),
                             "--method", "ls", "--gains", "--unknown-frames",
                             "instrument,target", "-o", tmp_path / "cal")
    assert code == 0, err
    cal = pincal.Calibration.read(tmp_path / "cal")
    assert cal.measurements.session_names == ("tracker_run_1",
                                              "2024-05-17_leica_at960_session_afternoon")


def test_seed60_with_sessions_sees_each_session_through_its_frame(robots, monkeypatch):
    from pincal.mechanisms.hexapod import seed60_geometry

    nominal, truth = robots
    meas = two_days(nominal, truth.replace(gains=nominal.gain_values), noise=1e-5)
    # Let every gate criterion pass so the cross-validation's refits run too (each fold
    # a subset of rows, with its sessions' frames).
    monkeypatch.setattr(seed60_geometry, "_lower", lambda after, before: True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pincal.PincalWarning)
        cal = pincal.calibrate(nominal, meas, model="seed60", method="ls",
                               unknown_frames=("instrument", "target"))
    gate = cal.geometry_gate
    # The nominal robot seen through each session's first frame estimate: a fraction of a
    # millimetre off (metres when every row used the first session's frame).
    assert gate["fit"]["nominal"]["position_max_mm"] < 5
    assert "cross-validation" in gate["held_out"]["source"]
    assert gate["held_out"]["nominal"]["position_max_mm"] < 5


def test_validating_rows_of_no_known_session_against_several_is_refused(robots):
    nominal, truth = robots
    cal = calibrate(nominal, two_days(nominal, truth), method="ls")
    rows = session(nominal, truth, TRACKERS["day2"], 10, 7)  # no session column
    with pytest.raises(pincal.InputError, match=r"the rows without a session are not of a "
                                                r"measurement session the calibration knows "
                                                r"\(day1, day2\).*--register instrument"):
        pincal.validate(cal, rows)
    v = pincal.validate(cal, rows, register="instrument")  # registration needs no frame
    assert v.registration["unknown_sessions"] == [""]
    assert np.max(np.abs(v.errors_after_registered)) < 1e-9
    assert "the rows without a session: not of a session" in v.summary()
    # Labelled as one of the calibration's sessions, the same rows validate raw.
    labelled = Measurements(rows.readings, rows.poses, ids=rows.ids, sessions=("day2",) * 10)
    assert np.max(np.abs(pincal.validate(cal, labelled).errors_after)) < 1e-9


def test_a_single_session_calibration_knows_its_own_label(robots):
    nominal, truth = robots
    mon = session(nominal, truth, TRACKERS["day1"], 40, 1, name="mon")
    cal = calibrate(nominal, mon, method="ls")
    again = session(nominal, truth, TRACKERS["day1"], 10, 8, name="mon")
    v = pincal.validate(cal, again, register="instrument")
    assert v.registration["unknown_sessions"] == []
    with pytest.warns(pincal.PincalWarning, match="session 'tue' are seen through the "
                                                  "calibration's instrument frame"):
        pincal.validate(cal, session(nominal, truth, TRACKERS["day1"], 10, 9, name="tue"))


def test_a_registration_the_rows_cannot_determine_is_refused(robots):
    from dataclasses import replace

    nominal, truth = robots
    cal = calibrate(nominal, two_days(nominal, truth), method="ls")
    rows = session(nominal, truth, TRACKERS["day2"], 2, 7, name="day2")
    points = replace(rows, components=(True,) * 3 + (False,) * 3, source="two.csv")
    with pytest.raises(pincal.InputError, match=r"two.csv.*cannot register the instrument's "
                                                r"frame to the rows of session 'day2' \(2 poses\)"):
        pincal.validate(cal, points, register="instrument")
