#!/usr/bin/env python3
"""Time certifying a 48-pose calibration over the workspace (issue 8's target: <= 10 s).

Scenario: the seed hexapod with random geometric errors (sigma 0.1 mm), 48 poses
(``--design``: random, or coordinate-exchange on the D criterion as ``pincal plan``
makes them), a pose instrument with uniformly bounded errors (|error| <= 0.01 mm
per position component, 0.01 mm / rot_weight per rotation component), the
L-infinity calibration. What is timed is ``pincal.certificate.certify_problem``: both
certificates with the default search (77 corner/face poses, 600 random poses,
local ascent, two 11 x 11 maps), ``--repeats`` times on fresh Polytope objects.

Baseline: the naive approach -- every pose the search examines gets its 12 LPs
(6 components x 2 signs) solved cold by HiGHS (scipy.optimize.linprog), with no
screening, no warm starts and no shared factorisation. Running it in full takes
minutes, so it is timed on ``--baseline-poses`` poses and extrapolated to the
number of poses the certificate examines (printed as such).

Usage: python tools/bench_certify.py [--repeats 5] [--design random] [--baseline-poses 30]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import warnings

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--design", choices=("random", "coordinate-exchange"), default="random")
    ap.add_argument("--baseline-poses", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-prove", action="store_true",
                    help="the search alone (no branch-and-bound proof), as before issue 16")
    args = ap.parse_args()

    from scipy.optimize import linprog
    from threadpoolctl import threadpool_limits

    from pincal.certificate import SearchOptions, certify_problem
    from pincal.design import make_design
    from pincal.instruments import PoseInstrument
    from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
    from pincal.mechanisms.hexapod.certification import (
        certification_problem,
        instrument_model,
        true_pose_errors,
    )
    from pincal.mechanisms.hexapod.design import hexapod_design_space
    from pincal.mechanisms.hexapod.error_tables import random_error_set
    from pincal.mechanisms.hexapod.geometry_file import load_geometry
    from pincal.mechanisms.hexapod.simulate import simulate_measurements

    warnings.simplefilter("ignore")
    eps = 1e-5
    g = load_geometry("seed-hexapod")
    L = g.characteristic_length()
    rng = np.random.default_rng(args.seed)
    with threadpool_limits(limits=1):
        space = hexapod_design_space(g)
        poses = make_design(space, args.design, 48, rng, "d").poses
        actual = random_error_set(1e-4, rng).actual(g)
        sim = simulate_measurements(g, actual, poses, PoseInstrument(eps / np.sqrt(3), L, "uniform"), rng)
        res = calibrate_hexapod(g, sim.measurements, method="linf")
    inst = instrument_model("pose", res.calibrated)
    opts = SearchOptions(prove=not args.no_prove)

    print(f"bench_certify: pincal certify of a 48-pose calibration ({args.design} design, "
          f"L-infinity fit, pose instrument, bound {eps * 1e3:g} mm)")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, numpy {np.__version__}; load average "
          f"{os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "")
    times, last, split = [], None, []
    for r in range(args.repeats):
        problem = certification_problem(res.calibrated, sim.measurements, rot_weight=L)
        t0 = time.perf_counter()
        cert = certify_problem(problem, inst, bound=eps, confidence=0.95, options=opts)
        times.append(time.perf_counter() - t0)
        split.append((cert.guaranteed.search["time_search_s"],
                      cert.guaranteed.search.get("time_proof_s", 0.0)))
        last = cert
        print(f"  repeat {r + 1}: {times[-1]:.2f} s (guaranteed {cert.timings['guaranteed']:.2f} s, "
              f"statistical {cert.timings['statistical']:.2f} s)")
    med = statistics.median(times)
    G = last.guaranteed
    S = last.statistical
    srch = G.search
    n_poses = srch["structured_poses"] + srch["random_samples"]
    n_map = 2 * opts.map_resolution**2 if opts.map_resolution else 0
    print(f"median {med:.2f} s over {args.repeats} repeats (min {min(times):.2f}, max "
          f"{max(times):.2f}); target <= 10 s for the search, <= 120 s with the proof")
    print(f"  guaranteed: polytope + remainder {srch['time_polytope_s']:.2f} s, search "
          f"{srch['time_search_s']:.2f} s, proof {srch.get('time_proof_s', 0.0):.2f} s, maps "
          f"{srch['time_maps_s']:.2f} s; "
          f"{srch['lps_total']} LPs ({srch['lps_solved_to_optimality']} to optimality, "
          f"{srch['lps_stopped_below_incumbent']} stopped once proven below the incumbent), "
          f"{srch['samples_pruned_by_least_squares_dual']} (pose, group) pairs pruned without "
          f"an LP, {srch['pivots_total']} simplex pivots")
    pf = srch.get("proof")
    if pf:
        print(f"  proof (branch and bound): {pf['cells_evaluated']} cells, {pf['lps']} LPs, "
              f"stopped by {pf['stopped_by']}; gap bound/attained position "
              f"{G.groups['position'].gap:.3f}, orientation {G.groups['orientation'].gap:.3f} "
              f"(proven: {G.groups['position'].proven}, {G.groups['orientation'].proven})")
        print("  per repeat, search / proof [s]: " + ", ".join(
            f"{a:.1f} / {b:.1f}" for a, b in split))
    Q = np.vstack([poses, np.random.default_rng(9).uniform(*g.workspace_absolute().T,
                                                           size=(3000, 6))])
    Q = Q[space.feasible(Q)]
    from pincal.certificate import structured_poses

    Q = np.vstack([structured_poses(g.workspace_absolute(), space.feasible), Q])
    e = true_pose_errors(res.calibrated, actual, Q)
    tp, tr = np.max(np.abs(e[:, :3])), np.max(np.abs(e[:, 3:]))
    print(f"  guaranteed position {G.bound('position') * 1e3:.4f} mm, orientation "
          f"{np.degrees(G.bound('orientation')):.6f} deg; true maximum over {len(Q)} poses "
          f"{tp * 1e3:.4f} mm / {np.degrees(tr):.6f} deg: ratios {G.bound('position') / tp:.2f} "
          f"/ {G.bound('orientation') / tr:.2f}")
    print(f"  statistical 95 %: position {S.bound('position') * 1e3:.4f} mm, orientation "
          f"{np.degrees(S.bound('orientation')):.6f} deg")

    # Naive baseline: cold HiGHS per LP, every examined pose, no screening.
    problem = certification_problem(res.calibrated, sim.measurements, rot_weight=L)
    eps_rows = inst.row_bounds(eps, problem.measured_poses, problem.components,
                               problem.weights, problem.rot_weight)
    A, b = problem.A, problem.b
    s = 1.0 / eps
    A_ub = np.vstack([A, -A]) * s
    b_ub = np.concatenate([b + eps_rows, eps_rows - b]) * s
    sample = Q[np.random.default_rng(0).choice(len(Q), args.baseline_poses, replace=False)]
    C = problem.directions(sample).reshape(-1, A.shape[1])
    t0 = time.perf_counter()
    for c in C:
        for sign in (1.0, -1.0):
            linprog(-sign * c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * A.shape[1],
                    method="highs")
    t_base = time.perf_counter() - t0
    per_pose = t_base / len(sample)
    total_poses = n_poses + n_map
    extrap = per_pose * total_poses
    print(f"baseline (naive: 12 cold HiGHS LPs per pose, no screening/warm start): "
          f"{t_base:.2f} s for {len(sample)} poses = {per_pose * 1e3:.1f} ms per pose "
          f"({per_pose / 12 * 1e3:.2f} ms per LP)")
    print(f"  extrapolated to the {total_poses} poses the certificate examines "
          f"({n_poses} searched + {n_map} map points): {extrap:.1f} s")
    ours_per_lp = last.timings["guaranteed"] / max(srch["lps_total"], 1)
    print(f"  per LP: HiGHS cold {per_pose / 12 * 1e3:.2f} ms vs pincal's warm-started batched "
          f"simplex {ours_per_lp * 1e3:.3f} ms (whole guaranteed certificate / its LPs): "
          f"{per_pose / 12 / ours_per_lp:.0f}x; the same {srch['lps_total']} LPs by HiGHS would "
          f"take ~{srch['lps_total'] * per_pose / 12:.0f} s")
    print(f"ratio baseline / pincal certify (guaranteed part): "
          f"{extrap / last.timings['guaranteed']:.1f}x; "
          f"whole certify median {med:.2f} s vs {extrap:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
