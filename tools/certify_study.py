#!/usr/bin/env python3
"""Issue 16's study of the guaranteed certificate: is the proven bound issued, is it
ever below the true error, how far is it above the attained one?

Ten seeded random robots (hexapods scaled from the seed robot to base radii of 0.1 m
to 1.5 m, with the platform radius and home height varied by up to ±15 %), random
geometric errors of 0.5–5 mm (per-coordinate standard deviation, ``pincal.perturb``),
48 poses (``pincal.plan``, random design), a ``points`` or ``pose`` instrument with
bounded uniform noise (``pincal.simulate(distribution="uniform")``: every coordinate
in error by at most ``ε = sqrt(3) σ``), an L∞ or least-squares calibration
(``pincal.calibrate``), then ``pincal.certify(cal, ε)`` with the default proof
(--proof-time 100 s, tolerance 0.2). Every step goes through the front door.

The true error: the deployed robot -- the controller inverts the calibrated geometry,
the true robot goes to ``FK(true, IK(calibrated, q))`` -- at 10,000 fresh poses per
robot: the box's 64 corners and 12 face centres, 2,000 poses on its edges (all
coordinates at a bound but one) and random poses in the box, all within the feasible
workspace (stroke, condition number; :func:`pincal.design_space`). A *violation* is a
pose whose true error exceeds the proven bound of its group (position: largest
coordinate error [m]; orientation: largest rotation-vector component [rad]).

The proof's budget is wall-clock time (``--proof-time``) and cells (``--proof-cells``);
on a shared machine a time budget buys fewer cells, so for reproducible numbers give a
cell budget and a generous time (the study reports both times, wall and CPU).

Usage: python tools/certify_study.py [--cases 0-9] [--proof-time 100] [--proof-cells 40000]
       [--fresh 10000] [--json out.json]
Prints one markdown table per case group (the robots, then the results).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings

import numpy as np

#: Seed of the whole study (case k uses seed SEED + k).
SEED = 16
N_POSES = 48


def scaled_robot(base: object, radius: float, platform_ratio: float, height_ratio: float,
                 name: str) -> object:
    """The seed hexapod scaled to a base radius of ``radius`` [m], its platform radius
    and home height further scaled by the two ratios (leg offsets follow: readings are
    zero at home; stroke and translational workspace scale with the robot)."""
    from pincal.mechanisms.hexapod.geometry import home_leg_lengths

    g = base
    f = radius / float(np.mean(np.linalg.norm(g.b_base, axis=1)))
    a = g.a_platform * f * platform_ratio
    b = g.b_base * f
    home = g.home_pose * np.array([f, f, f * height_ratio, 1, 1, 1])
    ws = g.workspace * np.array([[f], [f], [f], [1], [1], [1]])
    stroke = (g.stroke[0] * f, g.stroke[1] * f)
    return g.replace(name=name, a_platform=a, b_base=b, home_pose=home,
                     leg_offsets=home_leg_lengths(a, b, home), stroke=stroke, workspace=ws,
                     metadata={})


def case_spec(k: int) -> dict:
    """Case ``k``'s robot and scenario (deterministic in ``k``)."""
    rng = np.random.default_rng(SEED + k)
    # Base radii spread over 0.1 .. 1.5 m (log-uniform within the k-th tenth).
    lo, hi = np.log(0.1), np.log(1.5)
    radius = float(np.exp(lo + (hi - lo) * (k + rng.uniform()) / 10))
    return {
        "case": k,
        "seed": SEED + k,
        "base_radius_m": radius,
        "platform_ratio": float(rng.uniform(0.85, 1.15)),
        "height_ratio": float(rng.uniform(0.85, 1.15)),
        "error_sigma_m": float(rng.uniform(0.5e-3, 5e-3)),
        "instrument": ("points", "pose")[k % 2],
        "method": ("linf", "ls")[(k // 2) % 2],
        # A bound that scales with the robot (1-3e-5 of its base radius: 1-3 um at 0.1 m,
        # 15-45 um at 1.5 m, a CMM to a laser tracker).
        "noise_bound_m": float(radius * rng.uniform(1e-5, 3e-5)),
    }


def fresh_poses(space: object, lim: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` feasible poses: corners and face centres, edges, then random ones."""
    import itertools

    centre = lim.mean(axis=1)
    corners = np.array(list(itertools.product(*lim)), dtype=float)
    faces = np.repeat(centre[None], 12, axis=0)
    for j in range(6):
        faces[2 * j, j], faces[2 * j + 1, j] = lim[j]
    n_edges = n // 5
    edges = lim[np.arange(6), rng.integers(0, 2, (n_edges, 6))]
    free = rng.integers(0, 6, n_edges)
    edges[np.arange(n_edges), free] = rng.uniform(lim[free, 0], lim[free, 1])
    out = [q[space.feasible(q)] for q in (corners, faces, centre[None], edges)]
    have = sum(len(q) for q in out)
    while have < n:
        q = rng.uniform(lim[:, 0], lim[:, 1], size=(2 * (n - have) + 100, 6))
        q = q[space.feasible(q)][: n - have]
        out.append(q)
        have += len(q)
    return np.vstack(out)[:n]


def true_errors(cal: object, actual: object, nominal: object, Q: np.ndarray,
                cert_frame: str = "instrument") -> np.ndarray:
    """|pose errors| (N, 6) of the deployed robot at commanded poses ``Q``, in the
    certificate's gauge when the calibration identified frames (``cert_frame``: the
    certificate's ``error_frame``)."""
    import pincal
    from pincal.mechanisms.hexapod.certification import gauge_fixed

    frames = tuple(cal.frames.identified)
    truth = gauge_fixed(actual, nominal, frames, calibrated=cal.calibrated,
                        error_frame=cert_frame) if frames else actual
    s = pincal.inverse_kinematics(cal.calibrated, Q)
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics

    reached = forward_kinematics(truth, s, initial_poses=Q).poses
    return np.abs(pincal.pose_error(reached, Q))


def run_case(spec: dict, *, design: str, proof_time: float, proof_tolerance: float, n_fresh: int,
             proof_cells: int) -> dict:
    import pincal

    seed = spec["seed"]
    nominal = scaled_robot(pincal.load_geometry("seed-hexapod"), spec["base_radius_m"],
                           spec["platform_ratio"], spec["height_ratio"], f"study-{spec['case']}")
    actual = pincal.perturb(nominal, sigma=spec["error_sigma_m"], seed=seed)
    poses = pincal.plan(nominal, N_POSES, design=design, seed=seed).poses
    eps = spec["noise_bound_m"]
    meas = pincal.simulate(nominal, actual, poses, instrument=spec["instrument"],
                           noise=eps / np.sqrt(3), distribution="uniform", seed=seed + 1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = pincal.calibrate(nominal, meas, method=spec["method"])
        t0, c0 = time.perf_counter(), time.process_time()
        cert = pincal.certify(cal, eps, instrument=spec["instrument"], confidence=None,
                              proof_time=proof_time, proof_tolerance=proof_tolerance,
                              proof_cells=proof_cells)
        t_cert = time.perf_counter() - t0
        cpu_cert = time.process_time() - c0
    G = cert.guaranteed
    out = dict(spec)
    out.update(status=G.status, message=G.message, certify_time_s=t_cert,
               certify_cpu_s=cpu_cert,
               search_time_s=G.search.get("time_search_s", float("nan")),
               proof_time_s=G.search.get("time_proof_s", float("nan")),
               min_consistent_bound_m=G.min_consistent_bound,
               warnings=list(G.warnings), advice=list(G.advice))
    proof = G.search.get("proof", {})
    out.update(cells=proof.get("cells_evaluated"), stopped_by=proof.get("stopped_by"),
               open_cells=proof.get("open_cells"))
    space = pincal.design_space(cal.calibrated)
    lim = cal.calibrated.workspace_absolute()
    rng = np.random.default_rng(seed + 2000)
    Q = fresh_poses(space, lim, n_fresh, rng)
    e = true_errors(cal, actual, nominal, Q)
    out["n_fresh"] = int(len(Q))
    for group, idx in (("position", slice(0, 3)), ("orientation", slice(3, 6))):
        gb = G.groups.get(group)
        true_max = float(np.max(e[:, idx]))
        rec = {"true_max": true_max}
        if gb is not None:
            rec.update(bound=gb.bound, attained=gb.attained, gap=gb.gap, proven=gb.proven,
                       complete=gb.proof_complete,
                       violations=int(np.sum(np.max(e[:, idx], axis=1) > gb.bound)))
        out[group] = rec
    return out


def _parse_cases(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        else:
            out.append(int(part))
    return out


def _fmt_um(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v * 1e6:.2f}"


def _fmt_urad(v: float | None) -> str:
    return "—" if v is None or not np.isfinite(v) else f"{v * 1e6:.2f}"


def print_tables(results: list[dict]) -> None:
    print("\n### The robots\n")
    print("| case | base radius [m] | platform / base | error σ [mm] | instrument | method "
          "| noise bound ε [µm] | smallest consistent ε [µm] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['case']} | {r['base_radius_m']:.3f} | "
              f"{r['platform_ratio'] * 1.4 / 3.665:.3f} | {r['error_sigma_m'] * 1e3:.2f} | "
              f"{r['instrument']} | {r['method']} | {r['noise_bound_m'] * 1e6:.2f} | "
              f"{_fmt_um(r['min_consistent_bound_m'])} |")
    print("\n### Position (largest coordinate error, µm)\n")
    print("| case | status | proven | bound | attained | gap | true max | violations "
          "| cells | stopped by | search [s] | proof [s] | certify [s] | certify CPU [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        p = r["position"]
        print(f"| {r['case']} | {r['status']} | {p.get('proven', '—')} | {_fmt_um(p.get('bound'))} "
              f"| {_fmt_um(p.get('attained'))} | {p.get('gap', float('nan')):.3f} | "
              f"{_fmt_um(p['true_max'])} | {p.get('violations', '—')} / {r['n_fresh']} | "
              f"{r['cells']} | {r['stopped_by']} | {r['search_time_s']:.1f} | "
              f"{r['proof_time_s']:.1f} | {r['certify_time_s']:.1f} | "
              f"{r['certify_cpu_s']:.1f} |")
    print("\n### Orientation (largest rotation-vector component, µrad)\n")
    print("| case | proven | bound | attained | gap | true max | violations |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        o = r["orientation"]
        print(f"| {r['case']} | {o.get('proven', '—')} | {_fmt_urad(o.get('bound'))} | "
              f"{_fmt_urad(o.get('attained'))} | {o.get('gap', float('nan')):.3f} | "
              f"{_fmt_urad(o['true_max'])} | {o.get('violations', '—')} / {r['n_fresh']} |")
    issued = sum(r["status"] == "certified" and r["position"].get("proven", False)
                 and r["orientation"].get("proven", False) for r in results)
    viol = sum(r[g].get("violations", 0) for r in results for g in ("position", "orientation"))
    gaps = [r[g]["gap"] for r in results for g in ("position", "orientation")
            if np.isfinite(r[g].get("gap", np.nan))]
    over = sorted({r["case"] for r in results for g in ("position", "orientation")
                   if r[g].get("gap", 0) > 1.2})
    print(f"\nproven bound issued (both groups) in {issued} / {len(results)} cases; "
          f"violations {viol} (at {sum(r['n_fresh'] for r in results)} fresh poses); gap "
          f"min {min(gaps) if gaps else float('nan'):.3f}, max "
          f"{max(gaps) if gaps else float('nan'):.3f}; cases with a gap > 1.2: "
          f"{', '.join(map(str, over)) or 'none'}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="0-9")
    ap.add_argument("--proof-time", type=float, default=100.0)
    ap.add_argument("--proof-tolerance", type=float, default=0.2)
    ap.add_argument("--proof-cells", type=int, default=40000)
    ap.add_argument("--fresh", type=int, default=10000)
    ap.add_argument("--design", default="coordinate-exchange",
                    choices=("random", "coordinate-exchange"),
                    help="pincal.plan's design of the 48 poses (default: plan's default)")
    ap.add_argument("--json", default=None, help="also write the results here")
    args = ap.parse_args()
    print(f"certify_study: seed {SEED}, {N_POSES} poses, proof time {args.proof_time:g} s, "
          f"tolerance {args.proof_tolerance:g}, {args.fresh} fresh poses per robot")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python "
          f"{platform.python_version()}, numpy {np.__version__}, load average "
          f"{os.getloadavg()[0]:.2f} (shared)")
    results = []
    for k in _parse_cases(args.cases):
        spec = case_spec(k)
        t0 = time.perf_counter()
        r = run_case(spec, design=args.design, proof_time=args.proof_time, proof_tolerance=args.proof_tolerance,
                     n_fresh=args.fresh, proof_cells=args.proof_cells)
        r["case_time_s"] = time.perf_counter() - t0
        results.append(r)
        p, o = r["position"], r["orientation"]
        print(f"case {k}: R={spec['base_radius_m']:.3f} m {spec['instrument']} {spec['method']} "
              f"eps={spec['noise_bound_m'] * 1e6:.2f} um: {r['status']}; position "
              f"{_fmt_um(p.get('bound'))} um (gap {p.get('gap', np.nan):.3f}, true "
              f"{_fmt_um(p['true_max'])}, viol {p.get('violations')}), orientation gap "
              f"{o.get('gap', np.nan):.3f} viol {o.get('violations')}; {r['stopped_by']}, "
              f"{r['cells']} cells, certify {r['certify_time_s']:.1f} s", flush=True)
        if r["status"] != "certified":
            print(f"  message: {r['message']}")
            for a in r["advice"]:
                print(f"  advice: {a}")
    print_tables(results)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
