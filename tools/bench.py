#!/usr/bin/env python3
"""pincal's benchmark suite: every fast path against its baseline, in one process.

    python tools/bench.py            # the full table (a few minutes)
    python tools/bench.py --quick    # smaller sizes, fewer repeats (< 1 min)
    python tools/bench.py --markdown docs/benchmarks.md   # also write the table there

Each case runs at three sizes; pincal and the baseline run in the same process,
interleaved, ``--repeats`` times (median reported, min in brackets). Baselines:

* FK: ``scipy.optimize.root`` per pose (``hybr``, ``tol=1e-12``, from home, the
  code a user would write) and Pinocchio's closed-chain FK per pose
  (:class:`~pincal.mechanisms.hexapod.closed_chain.HexapodClosedChain`); both
  are timed on a subsample (``--baseline-poses``) and reported per pose.
* L∞: HiGHS on the full LP (``solve(strategy="full", solver="highs")``, the
  path pincal used before), and proxsuite's full LP where it can run.
* Jacobians: central finite differences of the model's own prediction
  (``h = 1e-7``), per pose.
* Calibration: the same iterated L∞ calibration with full-LP steps by proxsuite
  (the previous default).
* Command correction: the exported C ``pincal_compensate`` in a compiled loop
  against the exported C inverse kinematics in the same loop; pincal's batched
  ``compensate`` against the exported pure-Python function per pose.
* Files (``--only io``): ``pincal fk`` and ``pincal ik`` CSV -> CSV on 10k / 100k / 1M
  rows as a user runs them (a new process each), against a Python process doing
  ``numpy.loadtxt`` + the same batched kinematics + ``numpy.savetxt``; wall time and
  peak RSS of each. ``pincal --help`` (``--only help``) against
  ``python -c "import numpy"``.

Accuracy columns: FK, the largest leg-length residual at the returned poses [m];
L∞, the relative difference of the objective from HiGHS's; Jacobians, the
largest absolute difference from finite differences; calibration, the relative
difference of the final objective. Timings are wall clock (``perf_counter``);
the machine's load average is printed, since a loaded machine slows both sides.
No test asserts any timing: this script is the only place they are measured.
"""

# ruff: noqa: E402  (BLAS threads are set before numpy is imported)
from __future__ import annotations

import os
import sys

# BLAS threads must be fixed before numpy loads (``--blas-threads N``).
for _k, _a in enumerate(sys.argv[:-1]):
    if _a == "--blas-threads":
        for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[_v] = sys.argv[_k + 1]

import argparse
import platform
import statistics
import subprocess
import time
import tracemalloc
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pincal.error_models.base import finite_difference_jacobian
from pincal.exceptions import PincalWarning
from pincal.identify.problem import build_problem, row_weights
from pincal.identify.solvers import solve
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.closed_chain import HexapodClosedChain
from pincal.mechanisms.hexapod.error_models import PhysicalModel
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics, leg_lengths
from pincal.mechanisms.hexapod.placement import HexapodPlacementModel
from pincal.rotations import pose_error

GEOMETRY = load_geometry("seed-hexapod")


# --------------------------------------------------------------------------- table


@dataclass
class Row:
    case: str
    size: str
    pincal: float | None  # median seconds (per pose when per_pose)
    baseline_name: str
    baseline: float | None
    accuracy: str
    per_pose: bool = False
    pincal_min: float | None = None
    baseline_min: float | None = None
    target: str = ""
    met: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.baseline is None or self.pincal is None or not self.pincal > 0:
            return None
        return self.baseline / self.pincal


def fmt_time(t: float | None, per_pose: bool = False) -> str:
    if t is None:
        return "-"
    suffix = "/pose" if per_pose else ""
    for unit, f in (("s", 1.0), ("ms", 1e3), ("µs", 1e6), ("ns", 1e9)):
        if t * f >= 1.0 or unit == "ns":
            return f"{t * f:.3g} {unit}{suffix}"
    return f"{t:.3g} s{suffix}"


def render(rows: list[Row]) -> str:
    head = ["case", "size", "pincal (median [min])", "baseline", "baseline (median [min])",
            "ratio", "accuracy", "target", "met"]
    body = []
    for r in rows:
        p = f"{fmt_time(r.pincal, r.per_pose)} [{fmt_time(r.pincal_min, r.per_pose)}]"
        if r.baseline is None:
            b = "-"
        else:
            b = f"{fmt_time(r.baseline, r.per_pose)} [{fmt_time(r.baseline_min, r.per_pose)}]"
        ratio = "-" if r.ratio is None else f"{r.ratio:.3g}x"
        body.append([r.case, r.size, p, r.baseline_name, b, ratio, r.accuracy, r.target, r.met])
    widths = [max(len(h), *(len(x[i]) for x in body)) for i, h in enumerate(head)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    out = [line, sep]
    for x in body:
        out.append("| " + " | ".join(c.ljust(w) for c, w in zip(x, widths, strict=True)) + " |")
    return "\n".join(out)


def timed(fn: Callable[[], Any], repeats: int) -> tuple[float, float, Any]:
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts), out


def interleaved(fa: Callable[[], Any], fb: Callable[[], Any] | None, repeats: int,
                repeats_b: int | None = None,
                warmup: bool = True) -> tuple[tuple[float, float, Any], tuple | None]:
    """Time ``fa`` and ``fb`` alternately (so that load changes hit both alike), after one
    untimed call of each (imports, caches) when ``warmup``."""
    ta, tb = [], []
    oa = ob = None
    if warmup:
        fa()
        if fb is not None:
            fb()
    nb = repeats if repeats_b is None else repeats_b
    for k in range(max(repeats, nb)):
        if k < repeats:
            t0 = time.perf_counter()
            oa = fa()
            ta.append(time.perf_counter() - t0)
        if fb is not None and k < nb:
            t0 = time.perf_counter()
            ob = fb()
            tb.append(time.perf_counter() - t0)
    a = (statistics.median(ta), min(ta), oa)
    b = None if fb is None else (statistics.median(tb), min(tb), ob)
    return a, b


# --------------------------------------------------------------------------- data


def random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    lim = GEOMETRY.workspace_absolute()
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, 6))


def trajectory_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth closed path through the workspace, sampled densely (tracker data)."""
    s = np.linspace(0.0, 1.0, n, endpoint=False)[:, None]
    freq = rng.integers(1, 4, size=(1, 6)) + rng.uniform(0, 0.5, (1, 6))
    phase = rng.uniform(0, 2 * np.pi, (1, 6))
    return GEOMETRY.home_pose + 0.9 * GEOMETRY.workspace[:, 1] * np.sin(2 * np.pi * freq * s + phase)


def linf_problem(n: int, seed: int, trajectory: bool) -> tuple[np.ndarray, np.ndarray]:
    """The first L∞ step of a physical-model calibration from ``n`` measured poses:
    1 mm / 1 mrad-class geometric errors, 10 µm / 10 µrad measurement noise."""
    rng = np.random.default_rng(seed)
    poses = trajectory_poses(n, rng) if trajectory else random_poses(n, rng)
    m = PhysicalModel(GEOMETRY)
    actual = m.geometry(rng.normal(0, 1e-3, m.n_params))
    s = inverse_kinematics(GEOMETRY, poses)
    meas = forward_kinematics(actual, s).poses
    meas = meas + rng.normal(0, 1e-5, meas.shape) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    pred = forward_kinematics(GEOMETRY, s).poses
    prob = build_problem(pose_error(meas, pred), m.jacobian(m.zero(), s, pred),
                         weights=row_weights(GEOMETRY.characteristic_length()),
                         parameter_names=m.parameter_names)
    return prob.A, prob.b


# --------------------------------------------------------------------------- cases


def leg_residual(poses: np.ndarray, readings: np.ndarray) -> float:
    return float(np.max(np.abs(leg_lengths(GEOMETRY, poses) - GEOMETRY.lengths_from_readings(readings))))


def scipy_root_fk(readings: np.ndarray) -> np.ndarray:
    """Forward kinematics the way a user would write it: scipy.optimize.root per pose."""
    from scipy.optimize import root

    a, b = GEOMETRY.a_platform, GEOMETRY.b_base

    def lengths(q: np.ndarray) -> np.ndarray:
        cr, sr, cp, sp = np.cos(q[3]), np.sin(q[3]), np.cos(q[4]), np.sin(q[4])
        cy, sy = np.cos(q[5]), np.sin(q[5])
        R = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                      [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                      [-sp, cp * sr, cp * cr]])
        return np.sqrt(((a @ R.T + q[:3] - b) ** 2).sum(axis=1))

    out = np.empty((len(readings), 6))
    for k, L in enumerate(GEOMETRY.lengths_from_readings(readings)):
        out[k] = root(lambda q, L=L: lengths(q) - L, GEOMETRY.home_pose, method="hybr", tol=1e-12).x
    return out


def case_fk(sizes: list[int], repeats: int, n_base: int) -> list[Row]:
    rng = np.random.default_rng(1)
    rows = []
    chain = HexapodClosedChain(GEOMETRY)
    for n in sizes:
        poses = random_poses(n, rng)
        s = inverse_kinematics(GEOMETRY, poses)
        sub = s[:min(n, n_base)]
        (tp, tpm, fk), (tb, tbm, qb) = interleaved(
            lambda s=s: forward_kinematics(GEOMETRY, s), lambda sub=sub: scipy_root_fk(sub), repeats,
            repeats_b=max(1, repeats // 2))
        assert fk.all_converged
        acc = f"{leg_residual(fk.poses, s):.1e} m (root {leg_residual(qb, sub):.1e} m)"
        big = n == max(sizes)
        r = Row("FK batched vs scipy root", f"{n} poses", tp / n, "scipy.optimize.root/pose",
                tb / len(sub), acc, True, tpm / n, tbm / len(sub),
                target="≤3 µs/pose @100k, res≤1e-12, ≥100x" if big else "")
        if big and n >= 100_000:
            res = leg_residual(fk.poses, s)
            r.met = "yes" if tp / n <= 3e-6 and res <= 1e-12 and (r.ratio or 0) >= 100 else "NO"
        rows.append(r)
    # Pinocchio closed chain, per pose (subsample), against the same batched FK.
    for n in sizes:
        poses = random_poses(n, rng)
        s = inverse_kinematics(GEOMETRY, poses)
        sub = s[:min(n, max(20, n_base // 4))]
        (tp, tpm, fk), (tb, tbm, (qp, resid)) = interleaved(
            lambda s=s: forward_kinematics(GEOMETRY, s), lambda sub=sub: chain.forward_kinematics(sub),
            repeats, repeats_b=max(1, repeats // 2))
        dp = float(np.max(np.abs(pose_error(qp, fk.poses[:len(sub)]))))
        rows.append(Row("FK batched vs Pinocchio", f"{n} poses", tp / n, "closed chain/pose",
                        tb / len(sub), f"pose diff {dp:.1e}; closure {float(np.max(resid)):.1e} m",
                        True, tpm / n, tbm / len(sub), target="(report)"))
    return rows


def case_fk_memory(sizes: list[int]) -> list[Row]:
    rng = np.random.default_rng(2)
    rows = []
    for n in sizes:
        s = inverse_kinematics(GEOMETRY, random_poses(n, rng))
        forward_kinematics(GEOMETRY, s[:10])
        tracemalloc.start()
        t0 = time.perf_counter()
        fk = forward_kinematics(GEOMETRY, s)
        dt = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        inputs = s.nbytes
        big = n == max(sizes)
        rows.append(Row("FK peak memory (tracemalloc)", f"{n} poses", dt / n, "-", None,
                        f"peak {peak / 2**20:.1f} MB (input {inputs / 2**20:.1f} MB, "
                        f"output {fk.poses.nbytes / 2**20:.1f} MB)", True, None, None,
                        target="≤300 MB @100k" if big else "",
                        met=("yes" if peak <= 300 * 2**20 else "NO") if big and n >= 100_000 else ""))
    return rows


def case_linf(sizes: list[int], repeats: int, trajectory: bool) -> list[Row]:
    rows = []
    label = "trajectory" if trajectory else "random"
    for k, n in enumerate(sizes):
        A, b = linf_problem(n, 10 + k, trajectory)
        big = n == max(sizes)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PincalWarning)
            (tp, tpm, ex), (tb, tbm, full) = interleaved(
                lambda A=A, b=b: solve(A, b, method="linf", strategy="exchange"),
                lambda A=A, b=b: solve(A, b, method="linf", solver="highs", strategy="full"),
                repeats, repeats_b=1 if (big and n >= 10_000) else repeats,
                warmup=n < 10_000)
        rel = (ex.objective - full.objective) / full.objective
        acc = (f"rel {rel:+.1e} vs HiGHS ({full.solver}); {ex.iterations} steps, "
               f"{ex.info['rounds']} rounds, W={ex.info['working_set']}")
        r = Row(f"L∞ exchange vs HiGHS, {label}", f"{n} poses ({A.shape[0]}x{A.shape[1]})",
                tp, "HiGHS full LP", tb, acc, False, tpm, tbm,
                target="≤0.5 s @10k, ≥20x, 1e-8" if big else "")
        if big and n >= 10_000:
            r.met = "yes" if tp <= 0.5 and (r.ratio or 0) >= 20 and abs(rel) <= 1e-8 else "NO"
        rows.append(r)
        if A.shape[0] * 2 <= 24000:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", PincalWarning)
                (tq, tqm, prox), _ = interleaved(
                    lambda A=A, b=b: solve(A, b, method="linf", solver="proxsuite",
                                           strategy="full", fallback=False), None, max(1, repeats // 2), warmup=False)
            relp = (prox.objective - full.objective) / full.objective
            rows.append(Row(f"  proxsuite full LP, {label}", f"{n} poses", tq, "-", None,
                            f"rel {relp:+.1e} vs HiGHS", False, tqm, None,
                            target="(report)", extra={"vs_exchange": tq / tp}))
        else:
            rows.append(Row(f"  proxsuite full LP, {label}", f"{n} poses", None, "-", None,
                            "not run: proxsuite 0.8 aborts the process above ~28k constraint rows",
                            False, None, None, target="(report)"))
    return rows


def case_jacobian_physical(sizes: list[int], repeats: int) -> list[Row]:
    rng = np.random.default_rng(3)
    m = PhysicalModel(GEOMETRY)
    delta = rng.normal(0, 1e-3, m.n_params)
    g = m.geometry(delta)
    rows = []
    for n in sizes:
        poses = random_poses(n, rng)
        s = inverse_kinematics(g, poses)
        pred = m.predict(delta, s)
        sub = min(n, 2000)
        (tp, tpm, J), (tb, tbm, Jfd) = interleaved(
            lambda s=s, pred=pred: m.jacobian(delta, s, pred),
            lambda s=s, pred=pred, sub=sub: finite_difference_jacobian(
                m, delta, s[:sub], poses=pred[:sub]), repeats,
            repeats_b=max(1, repeats // 2))
        err = float(np.max(np.abs(J[:sub] - Jfd)))
        big = n == max(sizes)
        r = Row("Jacobian physical vs central FD", f"{n} poses", tp / n, "central FD/pose",
                tb / sub, f"max abs(J - J_fd) {err:.1e}", True, tpm / n, tbm / sub,
                target="≤10 µs/pose" if big else "")
        if big:
            r.met = "yes" if tp / n <= 10e-6 else "NO"
        rows.append(r)
    return rows


def case_jacobian_placement(sizes: list[int], repeats: int, n_base: int) -> list[Row]:
    rng = np.random.default_rng(4)
    hp = HexapodPlacementModel(GEOMETRY)
    delta = rng.normal(0, 1e-4, hp.n_params)
    rows = []
    for n in sizes:
        poses = random_poses(n, rng)
        s = inverse_kinematics(GEOMETRY, poses)
        pred = hp.predict(delta, s)
        sub = min(n, n_base)

        def cold(s: np.ndarray = s, pred: np.ndarray = pred) -> np.ndarray:
            hp._last_configurations = None  # no help from a preceding predict()
            return hp.jacobian(delta, s, pred)

        (tp, tpm, J), (tb, tbm, Jfd) = interleaved(
            cold,
            lambda s=s, pred=pred, sub=sub: finite_difference_jacobian(
                hp, delta, s[:sub], poses=pred[:sub]), repeats,
            repeats_b=1,
            warmup=False)
        err = float(np.max(np.abs(J[:sub] - Jfd)))
        big = n == max(sizes)
        r = Row("Jacobian placement (Pinocchio) vs FD", f"{n} poses", tp / n, "central FD/pose",
                tb / sub, f"max abs(J - J_fd) {err:.1e} (cold: closures solved)", True, tpm / n,
                tbm / sub, target="≤0.3 ms/pose, ≥30x" if big else "")
        if big:
            r.met = "yes" if tp / n <= 0.3e-3 and (r.ratio or 0) >= 30 else "NO"
        rows.append(r)
        # As an identification calls it: right after predict() at the same poses.
        hp.predict(delta, s)
        (tw, twm, _), _ = interleaved(lambda s=s, pred=pred: hp.jacobian(delta, s, pred), None,
                                      repeats)
        rows.append(Row("  placement Jacobian after predict()", f"{n} poses", tw / n, "-", None,
                        "configurations reused from predict()", True, twm / n, None,
                        target="(report)"))
    return rows


def case_generic(sizes: list[int], repeats: int, n_base: int) -> list[Row]:
    """The generic path on the hexapod: its URDF and sidecar as any mechanism is read
    (pincal.load_geometry("seed-hexapod.urdf")), the vectorised evaluator of the tree
    (pincal.model.batched) against Pinocchio's own per-pose path on the same model."""
    import pincal
    from pincal.error_models.placement import PlacementModel
    from pincal.mechanisms.urdf.calibration import make_model
    from pincal.mechanisms.urdf.kinematics import batched_evaluator, pinocchio_forward_poses

    robot = pincal.load_geometry("seed-hexapod.urdf")
    ev = batched_evaluator(robot.chain)
    rng = np.random.default_rng(6)
    rows = []
    for n in sizes:
        poses = random_poses(n, rng)
        values = robot.joint_values(inverse_kinematics(GEOMETRY, poses))
        sub = min(n, n_base)
        (tp, tpm, q), (tb, tbm, out) = interleaved(
            lambda values=values: ev.forward(values),
            lambda values=values, sub=sub: pinocchio_forward_poses(robot.chain, values[:sub]),
            repeats, repeats_b=1)
        P = ev.poses(q)
        err = float(np.max(np.abs(pose_error(P[:sub], out[0]))))
        big = n == 10_000
        r = Row("FK generic (URDF, batched) vs Pinocchio", f"{n} poses", tp / n,
                "Pinocchio closed-chain FK/pose", tb / sub,
                f"pose diff {err:.1e}; max closure residual {float(q.residual.max()):.1e}",
                True, tpm / n, tbm / sub, target="≤30 µs/pose at 10k" if big else "")
        if big:
            r.met = "yes" if tp / n <= 30e-6 else "NO"
        rows.append(r)
    em = make_model(robot)  # the sidecar's 42 placement parameters (b, a, l0)
    full = make_model(robot.replace(spec=robot.spec.with_changes(extra={
        k: v for k, v in robot.spec.extra.items() if k != "calibration_parameters"})))
    for label, model in (("42 parameters", em), ("150 parameters (every placement)", full)):
        delta = rng.normal(0, 1e-4, model.n_params)
        for n in sizes[:2]:
            poses = random_poses(n, rng)
            s = inverse_kinematics(GEOMETRY, poses)
            sub = min(n, max(10, n_base // 4))

            def batched(s: np.ndarray = s, model: Any = model, delta: np.ndarray = delta) -> Any:
                model._batched = None  # cold: the closures are solved first
                return model.jacobian(delta, s, None)

            def per_pose(s: np.ndarray = s, model: Any = model, delta: np.ndarray = delta,
                         sub: int = sub) -> Any:
                model._last_configurations = None
                return PlacementModel.jacobian(model, delta, s[:sub], np.zeros((sub, 6)))

            (tp, tpm, J), (tb, tbm, Jp) = interleaved(batched, per_pose, repeats, repeats_b=1)
            err = float(np.max(np.abs(J[:sub] - Jp)))
            big = n == 10_000 and label.startswith("42")
            r = Row(f"Jacobian placement generic, {label}", f"{n} poses", tp / n,
                    "Pinocchio per pose (cold)", tb / sub, f"max abs difference {err:.1e}", True,
                    tpm / n, tbm / sub, target="≤100 µs/pose" if big else "")
            if big:
                r.met = "yes" if tp / n <= 100e-6 else "NO"
            rows.append(r)
    return rows


def case_calibration(sizes: list[int], repeats: int) -> list[Row]:
    rng = np.random.default_rng(5)
    from pincal.mechanisms.hexapod.error_tables import load_error_set

    actual = load_error_set("table4").actual(GEOMETRY)
    rows = []
    for n in sizes:
        poses = random_poses(n, rng)
        s = inverse_kinematics(GEOMETRY, poses)
        meas = forward_kinematics(actual, s).poses
        meas = meas + rng.normal(0, 1e-5, meas.shape) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
        M = Measurements(s, meas)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PincalWarning)
            (tp, tpm, fast), (tb, tbm, full) = interleaved(
                lambda M=M: calibrate_hexapod(GEOMETRY, M, model="physical", method="linf"),
                lambda M=M: calibrate_hexapod(GEOMETRY, M, model="physical", method="linf",
                                              solver="proxsuite", strategy="full"), repeats)
        rel = (fast.objective_after - full.objective_after) / full.objective_after
        first = n == min(sizes)
        r = Row("Calibration, iterated L∞, physical", f"{n} poses", tp, "full LP steps (proxsuite)",
                tb, f"rel {rel:+.1e}; {fast.iterations} iterations", False, tpm, tbm,
                target="≤50 ms @32" if first else "")
        if first and n == 32:
            r.met = "yes" if tp <= 0.05 else "NO"
        rows.append(r)
    return rows


def case_campaign(repeats: int) -> list[Row]:
    """A real-looking campaign (issue 13's): 108 poses, readings in revolutions with gains,
    both frames unknown, two gross errors excluded. L1 and L∞ with the default solver
    against least squares of the same options in the same run (target: <= 2 s)."""
    import pincal

    nominal = GEOMETRY.replace(reading_unit="rev", gains=np.full(6, 5e-3), stroke=(-180.0, 180.0))
    actual = pincal.perturb(nominal, errors="table4").replace(
        gains=np.full(6, 5e-3) * (1 + np.array([0.01, -0.02, 0.015, 0.03, -0.01, 0.02])),
        instrument_T_base=np.array([2.0, -1.5, 0.4, np.radians(90), np.radians(20), np.radians(-15)]),
        output_T_target=np.array([0.05, 0.06, 0.01, 0.0, 0.0, np.radians(40)]))
    poses = pincal.plan(nominal, 108, design="random", seed=1).poses
    m = pincal.simulate(nominal, actual, poses, instrument="pose", noise=1e-4, seed=2)
    P = m.poses.copy()
    P[7, :3] += 0.004
    P[41, 0] -= 0.005
    m = Measurements(m.readings, P, ids=m.ids)
    opts = dict(gains=True, unknown_frames=("instrument", "target"), outliers="exclude")
    rows = []
    for method in ("l1", "linf"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", PincalWarning)
            (tp, tpm, cal), (tb, tbm, _) = interleaved(
                lambda method=method: pincal.calibrate(nominal, m, method=method, **opts),
                lambda: pincal.calibrate(nominal, m, method="ls", **opts), repeats)
        rows.append(Row(f"Campaign calibration, {method} (default solver {cal.solver})",
                        "108 poses", tp, "least squares, same options", tb,
                        f"{cal.iterations} iterations; outliers {', '.join(cal.outliers['ids'])}",
                        False, tpm, tbm, target="≤2 s", met="yes" if tp <= 2.0 else "NO"))
    return rows


_COMPENSATE_MAIN = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "HEADER"
static double now(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
                          return ts.tv_sec + 1e-9 * ts.tv_nsec; }
int main(int argc, char **argv) {
    const long n = atol(argv[2]); const int reps = atoi(argv[3]);
    double *p = malloc(sizeof(double) * 6 * n), *c = malloc(sizeof(double) * 6 * n);
    FILE *f = fopen(argv[1], "rb");
    if (!f || fread(p, sizeof(double), 6 * n, f) != (size_t)(6 * n)) return 2;
    fclose(f);
    int status = 0; double sink = 0.0;
    for (int r = 0; r <= reps; ++r) {  /* r = 0: untimed warm-up */
        double t0 = now();
        for (long i = 0; i < n; ++i) status |= pincal_compensate(p + 6 * i, c + 6 * i);
        double t1 = now();
        for (long i = 0; i < n; ++i) { double s[6]; status |= pincal_inverse_kinematics(p + 6 * i, s);
                                       sink += s[i % 6]; }
        double t2 = now();
        if (r) printf("%.9e %.9e\n", t1 - t0, t2 - t1);
    }
    fprintf(stderr, "%d %g\n", status, sink);
    f = fopen(argv[4], "wb"); fwrite(c, sizeof(double), 6 * n, f); fclose(f);
    return 0;
}
"""


def case_compensate(sizes: list[int], repeats: int) -> list[Row]:
    """The exported C correction (``pincal_compensate``: calibrated IK + Newton on the
    controller's legs from the desired pose) per pose in a compiled loop, against the
    exported IK alone in the same loop; and pincal's batched numpy ``compensate`` against
    the exported pure-Python function."""
    import importlib.util
    import shutil
    import tempfile

    from pincal.compensation import compensate
    from pincal.export import export_c_header, export_python_module
    from pincal.mechanisms.hexapod.error_tables import load_error_set

    cc = shutil.which("gcc") or shutil.which("cc")
    actual = load_error_set("table2").actual(GEOMETRY)
    lim = GEOMETRY.workspace_absolute()
    inner = lim.mean(axis=1)[:, None] + 0.97 * (lim - lim.mean(axis=1)[:, None])
    rng = np.random.default_rng(7)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        export_c_header(actual, d / "h.h", controller=GEOMETRY)
        export_python_module(actual, d / "m.py", controller=GEOMETRY)
        if cc is None:
            rows.append(Row("compensate, C (compiled loop)", "-", None, "C inverse kinematics",
                            None, "no C compiler", True))
        else:
            (d / "main.c").write_text(_COMPENSATE_MAIN.replace("HEADER", str(d / "h.h")))
            subprocess.run([cc, "-std=c99", "-O2", str(d / "main.c"), "-o", str(d / "bench"),
                            "-lm"], check=True, capture_output=True)
            cc_version = subprocess.run([cc, "--version"], capture_output=True, text=True,
                                        check=False).stdout.splitlines()[0]
            for n in sizes:
                q = rng.uniform(inner[:, 0], inner[:, 1], size=(n, 6))
                q.tofile(d / "poses.bin")
                out = subprocess.run([str(d / "bench"), str(d / "poses.bin"), str(n),
                                      str(repeats), str(d / "cmd.bin")], capture_output=True,
                                     text=True, check=True).stdout
                t = np.array([[float(v) for v in line.split()] for line in out.splitlines()])
                got = np.fromfile(d / "cmd.bin").reshape(n, 6)
                want = compensate(actual, q, controller=GEOMETRY).commands
                diff = float(np.max(np.abs(got - want)))
                tc, tik = np.median(t[:, 0]), np.median(t[:, 1])
                rows.append(Row("compensate, C (compiled loop, gcc -O2)", f"{n} poses", tc / n,
                                "C inverse kinematics", tik / n,
                                f"{tc / tik:.1f}x the IK; vs pincal {diff:.1e}", True,
                                float(t[:, 0].min()) / n, float(t[:, 1].min()) / n,
                                target="(report)", extra={"compiler": cc_version}))
        spec = importlib.util.spec_from_file_location("bench_export", d / "m.py")
        mod = importlib.util.module_from_spec(spec)
        assert spec.loader is not None
        spec.loader.exec_module(mod)
        for n in sizes:
            q = rng.uniform(inner[:, 0], inner[:, 1], size=(n, 6))
            sub = q[:min(n, 500)]
            (tp, tpm, res), (tb, tbm, py) = interleaved(
                lambda q=q: compensate(actual, q, controller=GEOMETRY),
                lambda sub=sub: [mod.compensate(*p) for p in sub], repeats,
                repeats_b=max(1, repeats // 2))
            diff = float(np.max(np.abs(np.array(py) - res.commands[:len(sub)])))
            rows.append(Row("compensate, pincal (numpy, batched, checked)", f"{n} poses", tp / n,
                            "exported pure Python/pose", tb / len(sub), f"diff {diff:.1e}", True,
                            tpm / n, tbm / len(sub), target="(report)"))
    return rows


def case_study(run: bool) -> list[Row]:
    """The default ``pincal study`` grid on all cores, if this pincal has it."""
    try:
        from pincal.study import StudyConfig, run_study
    except ImportError as err:
        return [Row("pincal study, default grid", "default", None, "-", None,
                    f"not run: {err}", False, None, None, target="≤60 s wall", met="NO")]
    if not run:
        return [Row("pincal study, default grid", "default", None, "-", None,
                    "not run in --quick mode", False, None, None, target="≤60 s wall")]
    cfg = StudyConfig()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = run_study(GEOMETRY, cfg, workers=os.cpu_count(), progress=False)
    dt = time.perf_counter() - t0
    return [Row("pincal study, default grid", f"{cfg.n_cases()} cases, {os.cpu_count()} workers",
                dt, "-", None, f"{len(rows)} calibrations", False, None, None,
                target="≤60 s wall", met="yes" if dt <= 60 else "NO")]


# --------------------------------------------------------------------------- files

_REFERENCE = """
import sys, numpy as np
from pincal.mechanisms.hexapod.geometry_file import load_geometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
g = load_geometry("seed-hexapod")
kind, src, dst = sys.argv[1:4]
x = np.loadtxt(src, delimiter=",", skiprows=1, usecols=range(1, 7), ndmin=2)
if kind == "fk":
    q = forward_kinematics(g, x * 1e-3).poses
    out = np.hstack([q[:, :3] * 1e3, np.degrees(q[:, 3:])])
    head = "x_mm,y_mm,z_mm,roll_deg,pitch_deg,yaw_deg"
else:
    out = inverse_kinematics(g, np.hstack([x[:, :3] * 1e-3, np.radians(x[:, 3:])])) * 1e3
    head = "s1_mm,s2_mm,s3_mm,s4_mm,s5_mm,s6_mm"
np.savetxt(dst, out, delimiter=",", header=head, comments="")
"""


#: Runs a command and reports its wall time and peak RSS. A small process of its own: a
#: child's peak RSS starts from its parent's at the fork, and this benchmark's process is
#: large (Pinocchio, the test data).
_MEASURE = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
r = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
wall = time.perf_counter() - t0
if r.returncode:
    sys.stderr.write(r.stderr.decode()[-400:])
    sys.exit(r.returncode)
u = resource.getrusage(resource.RUSAGE_CHILDREN)
print(wall, u.ru_maxrss / 1024.0, u.ru_utime + u.ru_stime)
"""


def run_measured(cmd: list[str], cpu: list[float] | None = None) -> tuple[float, float]:
    """Wall time [s] and peak resident memory [MB] of a child process (its CPU time, user +
    system, appended to ``cpu``: on a loaded machine the wall time an idle one would see)."""
    r = subprocess.run([sys.executable, "-c", _MEASURE, *cmd], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}): {r.stderr[-400:]}")
    wall, rss, cpu_s = r.stdout.split()
    if cpu is not None:
        cpu.append(float(cpu_s))
    return float(wall), float(rss)


def io_files(folder: Path, n: int) -> tuple[Path, Path]:
    """READINGS.csv (id, s1_mm..s6_mm) and POSES.csv (id, x_mm..yaw_deg) of ``n`` random
    workspace poses, written by pincal (shortest round-trip digits, as pincal writes)."""
    from pincal.io.tables import write_table

    rng = np.random.default_rng(n)
    q = GEOMETRY.home_pose + 0.5 * (random_poses(n, rng) - GEOMETRY.home_pose)
    s = inverse_kinematics(GEOMETRY, q)
    ids = [f"P{k}" for k in range(n)]
    rd, ps = folder / f"readings-{n}.csv", folder / f"poses-{n}.csv"
    write_table(rd, [("id", ids)] + [(f"s{k + 1}_mm", s[:, k] * 1e3) for k in range(6)])
    write_table(ps, [("id", ids)] + [(f"{c}_mm", q[:, k] * 1e3) for k, c in enumerate("xyz")]
                + [(f"{c}_deg", np.degrees(q[:, 3 + k])) for k, c in enumerate(("roll", "pitch", "yaw"))])
    return rd, ps


def case_io(sizes: list[int], repeats: int) -> list[Row]:
    """``pincal fk`` / ``pincal ik`` CSV -> CSV as a user runs them (a new process: start,
    imports, read, checks, kinematics, write), against a Python process doing
    ``numpy.loadtxt`` + the same batched kinematics + ``numpy.savetxt`` (no checks, no
    pass-through column). Interleaved; wall and peak RSS of each child."""
    import tempfile

    rows: list[Row] = []
    py = sys.executable
    with tempfile.TemporaryDirectory(prefix="pincal-bench-") as tmp:
        folder = Path(tmp)
        for n in sizes:
            rd, ps = io_files(folder, n)
            reps = repeats if n <= 100_000 else max(1, min(repeats, 2))
            for kind, src in (("fk", rd), ("ik", ps)):
                out_p, out_r = folder / f"{kind}-pincal.csv", folder / f"{kind}-ref.csv"
                tp, tr, cp, cr = [], [], [], []
                for _ in range(reps):
                    tp.append(run_measured([py, "-m", "pincal", kind, "seed-hexapod", str(src),
                                            "-o", str(out_p), "--force"], cp))
                    tr.append(run_measured([py, "-c", _REFERENCE, kind, str(src), str(out_r)], cr))
                a = np.loadtxt(out_p, delimiter=",", skiprows=1, usecols=range(1, 7), ndmin=2)
                b = np.loadtxt(out_r, delimiter=",", skiprows=1, ndmin=2)
                diff = float(np.max(np.abs(a - b)))
                wall_p = [w for w, _ in tp]
                wall_r = [w for w, _ in tr]
                rss_p, rss_r = max(m for _, m in tp), max(m for _, m in tr)
                target, met = "", ""
                if kind == "fk" and n == 100_000:
                    target = "≤1.0 s idle, ≤1.5x ref"
                    ok = statistics.median(wall_p) <= 1.0 and \
                        statistics.median(wall_p) <= 1.5 * statistics.median(wall_r)
                    met = "yes" if ok else "NO"
                elif kind == "fk" and n == 1_000_000:
                    target = "≤15 s, ≤1 GB RSS"
                    met = "yes" if statistics.median(wall_p) <= 15 and rss_p <= 1024 else "NO"
                elif kind == "ik" and n == 1_000_000:
                    target = "(report memory)"
                rows.append(Row(f"pincal {kind} CSV->CSV", f"{n} rows", statistics.median(wall_p),
                                "loadtxt+batch+savetxt", statistics.median(wall_r),
                                f"CPU {statistics.median(cp):.3g} s (ref {statistics.median(cr):.3g} s); "
                                f"peak RSS {rss_p:.0f} MB (ref {rss_r:.0f} MB); max |diff| "
                                f"{diff:.1e}", False, min(wall_p), min(wall_r),
                                target=target, met=met))
                for f in (out_p, out_r):
                    f.unlink(missing_ok=True)
            rd.unlink()
            ps.unlink()
    return rows


def case_help(repeats: int) -> list[Row]:
    """``pincal --help`` (imports only the command list) against ``python -c "import numpy"``."""
    py = sys.executable
    tp, tr, cp, cr = [], [], [], []
    for _ in range(max(repeats, 5)):
        tp.append(run_measured([py, "-m", "pincal", "--help"], cp)[0])
        tr.append(run_measured([py, "-c", "import numpy"], cr)[0])
    med_p, med_r = statistics.median(tp), statistics.median(tr)
    return [Row("pincal --help", "-", med_p, "python -c 'import numpy'", med_r,
                f"{med_p / med_r:.2f}x the numpy import; CPU {statistics.median(cp) * 1e3:.0f} "
                f"ms (ref {statistics.median(cr) * 1e3:.0f} ms)", False, min(tp), min(tr),
                target="≤3x import numpy", met="yes" if med_p <= 3 * med_r else "NO")]


# --------------------------------------------------------------------------- machine


def machine() -> dict[str, str]:
    info = {"python": platform.python_version(), "numpy": np.__version__}
    for mod in ("scipy", "pinocchio", "proxsuite"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001
            info[mod] = "?"
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=False).stdout
        for line in lscpu.splitlines():
            k, _, v = line.partition(":")
            if k.strip() in ("Model name", "CPU(s)", "L2 cache"):
                info[k.strip()] = v.strip()
    except OSError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]  # type: ignore[index]
        info["blas"] = f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # noqa: BLE001
        pass
    info["BLAS threads"] = os.environ.get("OPENBLAS_NUM_THREADS", "default (all cores)")
    info["load average at start"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller sizes and fewer repeats (< 1 min)")
    ap.add_argument("--repeats", type=int, default=None, help="repeats per measurement")
    ap.add_argument("--baseline-poses", type=int, default=None,
                    help="poses per-pose baselines are timed on")
    ap.add_argument("--markdown", type=Path, default=None,
                    help="write the machine description and the table into this file")
    ap.add_argument("--blas-threads", default=None,
                    help="BLAS threads (sets OPENBLAS/OMP/MKL_NUM_THREADS before numpy loads; "
                         "default: the library's own choice)")
    ap.add_argument("--only", default=None,
                    help="comma-separated subset: fk,memory,linf,jacobian,placement,generic,"
                         "calibration,campaign,compensate,io,help,study")
    args = ap.parse_args(argv)
    quick = args.quick
    rep = args.repeats or (3 if quick else 5)
    n_base = args.baseline_poses or (50 if quick else 200)
    only = set(args.only.split(",")) if args.only else None

    def want(name: str) -> bool:
        return only is None or name in only

    t_start = time.perf_counter()
    info = machine()
    print("pincal benchmark" + (" (quick)" if quick else ""))
    for k, v in info.items():
        print(f"  {k}: {v}")
    rows: list[Row] = []
    steps: list[tuple[str, Callable[[], list[Row]]]] = []
    if want("fk"):
        steps.append(("fk", lambda: case_fk([1000, 10_000, 100_000], rep, n_base)))
    if want("memory"):
        steps.append(("memory", lambda: case_fk_memory([1000, 10_000, 100_000])))
    if want("linf"):
        lp_sizes = [100, 300, 1000] if quick else [100, 1000, 10_000]
        steps.append(("linf", lambda: case_linf(lp_sizes, max(1, rep // 2) if quick else 3, True)))
        if not quick:
            steps.append(("linf", lambda: case_linf(lp_sizes, 3, False)))
    if want("jacobian"):
        js = [1000, 10_000, 30_000] if quick else [1000, 10_000, 100_000]
        steps.append(("jacobian", lambda: case_jacobian_physical(js, rep)))
    if want("placement"):
        ps = [10, 30, 100] if quick else [10, 100, 1000]
        steps.append(("placement", lambda: case_jacobian_placement(ps, max(1, rep // 2) if quick else 3,
                                                                  10 if quick else 25)))
    if want("generic"):
        steps.append(("generic", lambda: case_generic([1000, 10_000], rep, 40 if quick else 200)))
    if want("calibration"):
        steps.append(("calibration", lambda: case_calibration([32, 64, 128], rep)))
    if want("campaign"):
        steps.append(("campaign", lambda: case_campaign(max(1, rep // 2))))
    if want("compensate"):
        steps.append(("compensate", lambda: case_compensate([1000, 10_000, 100_000], rep)))
    if want("help"):
        steps.append(("help", lambda: case_help(rep)))
    if want("io"):
        io_sizes = [10_000, 100_000] if quick else [10_000, 100_000, 1_000_000]
        steps.append(("io", lambda: case_io(io_sizes, rep)))
    for name, fn in steps:
        t0 = time.perf_counter()
        rows += fn()
        print(f"  ... {name} done in {time.perf_counter() - t0:.1f} s", flush=True)
    if want("study"):
        t0 = time.perf_counter()
        rows += case_study(not quick)
        print(f"  ... study done in {time.perf_counter() - t0:.1f} s", flush=True)
    table = render(rows)
    print()
    print(table)
    print(f"\ntotal {time.perf_counter() - t_start:.1f} s")
    if args.markdown:
        write_markdown(args.markdown, info, table, quick, time.perf_counter() - t_start,
                       only=sorted(only) if only else None)
    return 0


def write_markdown(path: Path, info: dict[str, str], table: str, quick: bool, total: float,
                   only: list[str] | None = None) -> None:
    """Replace the text between this configuration's bench markers in ``path`` (``bench:``
    plus ``default`` or ``blas-threads-N``, plus ``-quick``, plus ``-CASE...`` for
    ``--only``) by this run's results."""
    name = "default" if not os.environ.get("OPENBLAS_NUM_THREADS") else \
        f"blas-threads-{os.environ['OPENBLAS_NUM_THREADS']}"
    name += "-quick" if quick else ""
    name += "".join(f"-{c}" for c in only or ())
    START, END = f"<!-- bench:{name}:start -->", f"<!-- bench:{name}:end -->"
    lines = ["| machine | |", "|---|---|"] + [f"| {k} | {v} |" for k, v in info.items()]
    cmd = "python tools/bench.py" + (" --quick" if quick else "")
    if only:
        cmd += f" --only {','.join(only)}"
    if os.environ.get("OPENBLAS_NUM_THREADS"):
        cmd += f" --blas-threads {os.environ['OPENBLAS_NUM_THREADS']}"
    block = (f"{START}\n\n`{cmd}`, {time.strftime('%Y-%m-%d')}, {total:.0f} s in all.\n\n"
             + "\n".join(lines) + "\n\n" + table + f"\n\n{END}")
    text = path.read_text() if path.exists() else f"# Benchmarks\n\n{START}\n{END}\n"
    if START in text and END in text:
        head, rest = text.split(START, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    path.write_text(text)


if __name__ == "__main__":
    sys.exit(main())
