#!/usr/bin/env python3
"""Measure what the paper's 60-parameter model (seed60) can and cannot represent.

Prints the numbers quoted in docs/seed60.md: the rank of its identification
Jacobian, how well it predicts the pose errors that forward kinematics of a
perturbed robot produces (the paper's Section 5.1 check), and what a
calibration with it gives, compared with the 42-parameter physical model.
Deterministic (seeded).
"""

from __future__ import annotations

import warnings

import numpy as np

from pincal.identify.identifiability import analyse_identifiability
from pincal.identify.problem import build_problem, row_weights
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.error_tables import load_error_set
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.rotations import pose_error


def main() -> None:
    g = load_geometry("seed-hexapod")
    rng = np.random.default_rng(60)
    lim = g.workspace_absolute()
    w = row_weights(g.characteristic_length())
    s60, phys = Seed60Model(g), PhysicalModel(g)

    print("## Rank of the stacked identification Jacobian (column-scaled, rcond 1e-7)")
    for n in (32, 64, 1000):
        q = rng.uniform(lim[:, 0], lim[:, 1], (n, 6))
        s = inverse_kinematics(g, q)
        for m in (s60, phys):
            J = m.jacobian(m.zero(), s, q)
            A = build_problem(np.zeros((n, 6)), J, weights=w, parameter_names=m.parameter_names).A
            print(f"  {n:5d} poses  {m.name:9s} rank {analyse_identifiability(A, m.parameter_names).rank}"
                  f" of {m.n_params}")
    q = rng.uniform(lim[:, 0], lim[:, 1], (1000, 6))
    s = inverse_kinematics(g, q)
    A = build_problem(np.zeros((1000, 6)), s60.jacobian(s60.zero(), s, q), weights=w,
                      parameter_names=s60.parameter_names).A
    groups = {"δl (6)": [0], "δu (18)": [1, 2, 3], "δa (18)": [4, 5, 6], "δb (18)": [7, 8, 9],
              "δl+δa+δb (42)": [0, 4, 5, 6, 7, 8, 9]}
    for label, cols in groups.items():
        idx = [leg * 10 + c for leg in range(6) for c in cols]
        r = analyse_identifiability(A[:, idx], [s60.parameter_names[i] for i in idx]).rank
        print(f"  seed60 columns {label:15s} rank {r}")

    print("\n## Prediction of forward-kinematics pose errors (paper Section 5.1, Table 2 errors)")
    errors = load_error_set("table2")
    actual = errors.actual(g)
    t = np.linspace(-1, 1, 41)[:, None]
    path = g.home_pose + t * (lim[:, 1] - g.home_pose)  # a diagonal through the workspace
    path = np.vstack([path, rng.uniform(lim[:, 0], lim[:, 1], (200, 6))])
    s = inverse_kinematics(g, path)
    true_err = pose_error(forward_kinematics(actual, s).poses, path)
    for m, delta in ((s60, errors.seed60_delta(g)), (phys, errors.physical_delta(g))):
        pred = np.einsum("nkp,p->nk", m.jacobian(m.zero(), s, path), delta)
        d = pred - true_err
        print(f"  {m.name:9s} max |true| position {np.abs(true_err[:, :3]).max() * 1e3:.4f} mm, "
              f"max |pred - true| position {np.abs(d[:, :3]).max() * 1e3:.4f} mm, orientation "
              f"{np.degrees(np.abs(d[:, 3:]).max()):.5f} deg (true max "
              f"{np.degrees(np.abs(true_err[:, 3:]).max()):.5f} deg)")
    # With only the geometric part (δu = 0), as a geometry-based compensation would use it:
    delta = errors.seed60_delta(g).reshape(6, 10)
    delta[:, 1:4] = 0
    pred = np.einsum("nkp,p->nk", s60.jacobian(s60.zero(), s, path), delta.ravel())
    d = pred - true_err
    print(f"  seed60 (δu = 0) max |pred - true| position {np.abs(d[:, :3]).max() * 1e3:.4f} mm, "
          f"orientation {np.degrees(np.abs(d[:, 3:]).max()):.5f} deg")

    print("\n## Calibration on 32 random poses, noise-free, validation at 200 fresh poses")
    fit = rng.uniform(lim[:, 0], lim[:, 1], (32, 6))
    fresh = rng.uniform(lim[:, 0], lim[:, 1], (200, 6))
    sf = inverse_kinematics(g, fit)
    meas = Measurements(sf, forward_kinematics(actual, sf).poses)
    before = pose_error(forward_kinematics(actual, inverse_kinematics(g, fresh)).poses, fresh)
    print(f"  before: max position {np.abs(before[:, :3]).max() * 1e3:.4f} mm, orientation "
          f"{np.degrees(np.abs(before[:, 3:]).max()):.5f} deg")
    from pincal.study import evaluate_after

    for model in ("seed60", "physical"):
        m = s60 if model == "seed60" else phys
        true = errors.seed60_delta(g) if model == "seed60" else errors.physical_delta(g)
        for method in ("linf", "ls"):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = calibrate_hexapod(g, meas, model=model, method=method)
            ev = evaluate_after(model, g, actual, res.delta, true, fresh)
            e, lin = ev["robot"][1], ev["linear"][1]
            lf = res.linear_fit
            gate = res.notes.get("geometry")
            written = "written" if gate is None or gate["written"] else "NOT written"
            print(f"  {model:9s} {method:4s} rank {res.rank}: linear-model fit max "
                  f"{lf.position_max * 1e3:.4f} mm / {np.degrees(lf.orientation_max):.5f} deg; "
                  f"geometry of δl, δa, δb ({written} by pincal calibrate) at fresh poses max "
                  f"{np.abs(e[:, :3]).max() * 1e3:.4f} mm / {np.degrees(np.abs(e[:, 3:]).max()):.5f} deg; "
                  f"linear correction at fresh poses max {np.abs(lin[:, :3]).max() * 1e3:.4f} mm / "
                  f"{np.degrees(np.abs(lin[:, 3:]).max()):.5f} deg")


if __name__ == "__main__":
    main()
