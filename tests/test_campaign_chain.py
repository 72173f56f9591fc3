"""A chain that accepts its own outputs: for simulated campaigns of every kind (gains and
readings in revolutions, unknown frames, outliers, sessions, a calibrated home just outside
the stroke), every command accepts every file `pincal calibrate` wrote."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import pincal
from pincal.error_models.frames import compose_poses
from pincal.measurements import Measurements, combine_sessions
from pincal.mechanisms.hexapod.geometry_file import write_geometry

CONFIGS = {
    # name: (gains in rev, frames unknown, outliers, sessions, tight stroke at home, method)
    "plain-linf": (False, (), 0, 1, False, "linf"),
    "rev-gains-frames-ls": (True, ("instrument", "target"), 2, 1, False, "ls"),
    "sessions-outliers-l1": (True, ("instrument", "target"), 2, 2, False, "l1"),
    "home-at-stroke-end": (True, (), 0, 1, True, "linf"),
}


def random_config(seed):
    """A campaign drawn at random (seeded): any mix of the features above."""
    rng = np.random.default_rng(1000 + seed)
    n_sessions = int(rng.choice([1, 1, 2, 3]))
    frames = tuple(f for f in ("instrument", "target") if rng.random() < 0.6)
    if n_sessions > 1 and "instrument" not in frames:
        frames = ("instrument",) + frames
    return (bool(rng.random() < 0.6), frames, int(rng.choice([0, 1, 3])), n_sessions,
            bool(rng.random() < 0.25), str(rng.choice(["linf", "ls", "l1"])))


RANDOM = [f"random-{k}" for k in range(6)]


def config_of(name):
    return random_config(int(name.split("-")[1])) if name in RANDOM else CONFIGS[name]


def make_campaign(folder, config, seed):
    gains, frames, n_out, n_sessions, tight, method = config
    rng = np.random.default_rng(seed)
    nominal = pincal.load_geometry("seed-hexapod")
    if gains:
        nominal = nominal.replace(reading_unit="rev", gains=np.full(6, 0.005),
                                  stroke=(-180.0, 180.0))
    if tight:  # the home pose just above the stroke's lower end
        home = nominal.readings_from_lengths(np.linalg.norm(nominal.home_leg_vectors(), axis=1))
        margin = 0.01 if gains else 5e-5  # a hundredth of a revolution, or 0.05 mm
        nominal = nominal.replace(stroke=(float(home.min()) - margin, nominal.stroke[1]))
    actual = pincal.perturb(nominal, errors="table5" if tight else "table4")
    if gains:
        actual = actual.replace(gains=nominal.gain_values * (1 + rng.uniform(-0.03, 0.03, 6)))
    write_geometry(folder / "nominal.yaml", nominal)
    parts = []
    for k in range(n_sessions):
        tracker = (np.array([2.0, -1.5, 0.4, 0.2, -0.1, 1.5]) + rng.normal(0, 0.3, 6)
                   if "instrument" in frames else None)
        target = np.array([0.05, -0.03, 0.06, 0.0, 0.0, 0.7]) if "target" in frames else None
        robot = actual.replace(instrument_T_base=tracker, output_T_target=target)
        poses = pincal.plan(nominal, 45, design="random", seed=rng).poses
        m = pincal.simulate(nominal, robot, poses, instrument="pose", noise=2e-5, seed=rng,
                            ids=[f"P{j + 1:03d}" for j in range(45)])
        P = m.poses.copy()
        for row in rng.choice(45, n_out, replace=False) if k == 0 else []:
            P[row, :3] += 3e-3
        parts.append(Measurements(m.readings, P, ids=m.ids))
    names = ["mon", "tue", "wed"][:n_sessions]
    if n_sessions == 1:
        meas = parts[0]
    else:  # one file with a session column, ids restarting in each session
        meas = combine_sessions([Measurements(m.readings, m.poses, ids=m.ids,
                                              sessions=(n,) * len(m))
                                 for m, n in zip(parts, names)], names)
    pincal.write_measurements(folder / "meas.csv", meas, nominal)
    check_tracker = None if "instrument" not in frames else compose_poses(
        np.array([0.001, 0.0, 0.0, 0.0, 0.003, 0.0]),
        np.array([2.0, -1.5, 0.4, 0.2, -0.1, 1.5]))
    robot = actual.replace(instrument_T_base=check_tracker,
                           output_T_target=None if "target" not in frames
                           else np.array([0.05, -0.03, 0.06, 0.0, 0.0, 0.7]))
    check = pincal.simulate(nominal, robot, pincal.plan(nominal, 12, design="random",
                                                        seed=rng).poses,
                            instrument="pose", noise=2e-5, seed=rng)
    pincal.write_measurements(folder / "check.csv", check, nominal)
    return method, frames, n_out


@pytest.mark.parametrize("name", list(CONFIGS) + [pytest.param(r, marks=pytest.mark.slow)
                                                   for r in RANDOM])
def test_every_command_accepts_every_output(name, tmp_path, run_cli):
    config = config_of(name)
    method, frames, n_out = make_campaign(tmp_path, config, seed=len(name))
    args = ["calibrate", tmp_path / "nominal.yaml", tmp_path / "meas.csv", "--method", method,
            "-o", tmp_path / "cal"]
    if config[0]:
        args.append("--gains")
    if frames:
        args += ["--unknown-frames", ",".join(frames)]
    if n_out:
        args.append("--exclude-outliers")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code, out, err = run_cli(*args)
    assert code == 0, err
    cal = tmp_path / "cal"
    yaml = cal / "calibrated.yaml"
    record = pincal.Calibration.read(cal)
    if config[4]:
        assert any("home" in w and "stroke" in w for w in record.warnings)  # said at calibrate
    register = ["--register", "instrument"] if "instrument" in frames else []
    from pincal.io.tables import write_table

    s = record.fit_measurements.readings[:5]
    unit = "mm" if record.calibrated.readings_are_lengths else record.calibrated.reading_unit
    write_table(tmp_path / "readings.csv",
                [(f"s{k + 1}_{unit}", s[:, k] * (1e3 if unit == "mm" else 1.0)) for k in range(6)])
    runs = [
        ("check", cal), ("check", yaml), ("check", cal / "nominal.yaml"),
        ("check", tmp_path / "meas.csv", "--geometry", yaml, "--unknown-frames",
         ",".join(frames) or "none-given"),
        ("validate", cal, tmp_path / "check.csv", *register),
        ("validate", yaml, tmp_path / "check.csv", *register, "--json"),
        ("fk", yaml, tmp_path / "readings.csv", "-o", tmp_path / "fk.csv"),
        ("ik", yaml, tmp_path / "fk.csv", "-o", tmp_path / "ik.csv"),
        ("export", cal, "--urdf", tmp_path / "x.urdf", "--control", tmp_path / "x.json",
         "--ros2", tmp_path / "x.yaml", "--python", tmp_path / "x.py", "--c-header",
         tmp_path / "x.h"),
        ("compensate", cal, tmp_path / "fk.csv", "-o", tmp_path / "commands.csv",
         "--allow-outside-workspace"),
        ("report", cal, "--no-scene"),
    ]
    for run in runs:
        if run[0] == "check" and "none-given" in run:
            run = run[:4]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            code, out, err = run_cli(*run)
        assert code == 0, f"pincal {' '.join(map(str, run))}: exit {code}\n{err}"
    # certify answers (a bound, or says why there is none) without refusing the files.
    code, out, err = run_cli("certify", cal, "--instrument", "pose", "--map-resolution", "0",
                             "--samples", "20")
    # (identified frames and gains in revolutions are certified since issue 16: a bound)
    assert code == 0 and "internal error" not in err, err
    assert (cal / "certificate.json").is_file()
    back = pincal.read_certificate(cal)
    assert back.statistical is not None
    b = back.statistical.bound("position")
    assert np.isfinite(b) and 0 < b < 1.0, b  # [m]: a number, not "unbounded" (outliers kept
    # in a fit widen it: sigma is estimated from the residuals)
