"""The paper's simulation study (Section 5), reproducible and parallel.

* :func:`model_verification` -- Section 5.1: pose errors that forward
  kinematics of a perturbed robot produces along a pose path, against the
  predictions of each error model (Figures 4-5).
* :func:`run_study` -- Section 5.2: parameter error sets I-III (Tables 3-5),
  instrument noise levels, pose sets 1-4 (32 random, 24 factorial, 32 and 64
  coordinate-exchange), Monte-Carlo repeats; for every case, calibration by
  each method (L∞, least squares) and error model (physical, seed60). Metrics
  as the paper's: RMS parameter identification error (and its reduction in
  %), and the maximum absolute position / orientation error component over
  100 random evaluation poses, before and after calibration. pincal measures
  "after" on the *true* robot (forward kinematics of the actual geometry with
  the calibrated model's commands), not with the linear error model.
* :func:`table7` -- Table 7's four indicators at 24 verification poses,
  before and after L∞ and least-squares calibration.

Cases are independent: they run through any
:class:`concurrent.futures.Executor` (a process pool by default; a
``dask.distributed`` client's executor works too). Prefer process-based
executors: BLAS thread limits are process-wide, so cases sharing a process
through threads may run with more BLAS threads than one. Every case draws its
random numbers from ``SeedSequence([seed, case index])`` and runs with one
BLAS thread, so results are identical run to run and whatever the number of
workers (least squares bit for bit; the LP solvers' vectorised code can
reorder sums depending on memory alignment, which moves L∞ results by about
1e-10 relative; for the rank-deficient seed60 model such a last-bit difference
can change which of several equivalent columns QR pivoting keeps, and so its
written-out geometry).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.design import make_design
from pincal.instruments import Instrument, PointsInstrument, PoseInstrument, default_targets
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.error_tables import ErrorSet, load_error_set, random_error_set
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from pincal.metrics import indicators
from pincal.rotations import pose_error

__all__ = [
    "markdown_table7",
    "StudyConfig",
    "PoseSetSpec",
    "run_study",
    "dask_executor",
    "design_pose_sets",
    "model_verification",
    "table7",
    "DEFAULT_POSE_SETS",
    "ERROR_SET_LABELS",
]

Array = NDArray[np.float64]
ERROR_SET_LABELS = {"table3": "I", "table4": "II", "table5": "III"}
_SIGMA_OF = {"table3": 1e-5, "table4": 1e-4, "table5": 1e-3}


@dataclass(frozen=True)
class PoseSetSpec:
    label: str
    design: str
    n: int


DEFAULT_POSE_SETS = (
    PoseSetSpec("1", "random", 32),
    PoseSetSpec("2", "factorial", 24),
    PoseSetSpec("3", "coordinate-exchange", 32),
    PoseSetSpec("4", "coordinate-exchange", 64),
)


@dataclass
class StudyConfig:
    """The grid of a study. Defaults reproduce the paper's Section 5.2."""

    error_sets: tuple[str, ...] = ("table3", "table4", "table5")
    noise_mm: tuple[float, ...] = (0.0001, 0.001, 0.01, 0.1)
    pose_sets: tuple[PoseSetSpec, ...] = DEFAULT_POSE_SETS
    methods: tuple[str, ...] = ("linf", "ls")
    models: tuple[str, ...] = ("physical", "seed60")
    repeats: int = 5
    n_eval: int = 100
    seed: int = 0
    random_errors: bool = False  # draw a fresh error set of the table's sigma per repeat
    criterion: str = "d"
    noise_distribution: str = "gaussian"  # or "uniform" (bounded, same standard deviation)
    instrument: str = "points"  # CMM feature points (the paper's), or "pose" (6-D tracker)

    def n_cases(self) -> int:
        return len(self.error_sets) * len(self.noise_mm) * len(self.pose_sets) * self.repeats

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pose_sets"] = [asdict(p) for p in self.pose_sets]
        return d


@dataclass
class _Case:
    index: int
    nominal: HexapodGeometry
    error_set: str
    noise_mm: float
    pose_set: str
    poses: Array
    repeat: int
    eval_poses: Array
    methods: tuple[str, ...]
    models: tuple[str, ...]
    seed: int
    random_errors: bool
    noise_distribution: str = "gaussian"
    instrument: str = "points"


def design_pose_sets(nominal: HexapodGeometry, config: StudyConfig) -> dict[str, Array]:
    """The study's pose sets, designed once (seeded) for the physical model."""
    space = hexapod_design_space(nominal)
    out = {}
    for k, spec in enumerate(config.pose_sets):
        rng = np.random.default_rng([config.seed, 1000 + k])
        out[spec.label] = make_design(space, spec.design, spec.n, rng, config.criterion).poses
    return out


def _true_delta(model: str, nominal: HexapodGeometry, errors: ErrorSet) -> Array:
    return errors.physical_delta(nominal) if model == "physical" else errors.seed60_delta(nominal)


def _max_components(e: Array) -> tuple[float, float]:
    return float(np.max(np.abs(e[:, :3]))), float(np.max(np.abs(e[:, 3:])))


def _run_case(case: _Case) -> list[dict[str, Any]]:
    # One BLAS thread per case, whatever the executor: multi-threaded BLAS sums in a
    # different order, and results must be identical for any number of workers.
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _run_case_inner(case)


def _run_case_inner(case: _Case) -> list[dict[str, Any]]:
    rng = np.random.default_rng([case.seed, case.index])
    if case.random_errors:
        errors = random_error_set(_SIGMA_OF.get(case.error_set, 1e-4), rng, name=case.error_set)
    else:
        errors = load_error_set(case.error_set)
    nominal = case.nominal
    actual = errors.actual(nominal)
    sigma = case.noise_mm * 1e-3
    L = nominal.characteristic_length()
    if case.instrument == "pose":
        instrument: Instrument = PoseInstrument(sigma, L, case.noise_distribution)
    else:
        instrument = PointsInstrument(default_targets(L), sigma, case.noise_distribution)
    sim = simulate_measurements(nominal, actual, case.poses, instrument, rng)
    ev = case.eval_poses
    before = pose_error(forward_kinematics(actual, inverse_kinematics(nominal, ev),
                                           initial_poses=ev).poses, ev)
    pos_b, rot_b = _max_components(before)
    rows = []
    for model in case.models:
        true = _true_delta(model, nominal, errors)
        true_rms = float(np.sqrt(np.mean(true**2)))
        for method in case.methods:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = calibrate_hexapod(nominal, sim.measurements, model=model, method=method,
                                        outliers="off")
            elapsed = time.perf_counter() - t0
            err_rms = float(np.sqrt(np.mean((res.delta - true) ** 2)))
            after = pose_error(forward_kinematics(actual, inverse_kinematics(res.calibrated, ev),
                                                  initial_poses=ev).poses, ev)
            pos_a, rot_a = _max_components(after)
            rows.append({
                "case": case.index,
                "error_set": ERROR_SET_LABELS.get(case.error_set, case.error_set),
                "noise_mm": case.noise_mm,
                "noise_distribution": case.noise_distribution,
                "instrument": case.instrument,
                "pose_set": case.pose_set,
                "n_poses": len(case.poses),
                "repeat": case.repeat,
                "model": model,
                "method": method,
                "rank": res.rank,
                "iterations": res.iterations,
                "param_rms_true_mm": true_rms * 1e3,
                "param_rms_error_mm": err_rms * 1e3,
                "param_reduction_pct": 100.0 * (1.0 - err_rms / true_rms),
                "pos_max_before_mm": pos_b * 1e3,
                "pos_max_after_mm": pos_a * 1e3,
                "rot_max_before_deg": float(np.degrees(rot_b)),
                "rot_max_after_deg": float(np.degrees(rot_a)),
                "pos_reduction_pct": 100.0 * (1.0 - pos_a / pos_b),
                "rot_reduction_pct": 100.0 * (1.0 - rot_a / rot_b),
                "fit_objective_mm": res.objective_after * 1e3,
                "time_s": elapsed,
            })
    return rows


class _Progress:
    def __init__(self, total: int, enabled: bool, stream: Any = None) -> None:
        self.total, self.enabled, self.done = total, enabled, 0
        self.stream = stream or sys.stderr
        self.t0 = time.perf_counter()

    def step(self) -> None:
        self.done += 1
        if not self.enabled:
            return
        frac = self.done / max(self.total, 1)
        bar = "#" * int(30 * frac)
        el = time.perf_counter() - self.t0
        eta = el / frac - el if frac > 0 else 0.0
        self.stream.write(f"\r[{bar:<30s}] {self.done}/{self.total} cases  {el:6.1f} s  "
                          f"eta {eta:5.1f} s")
        if self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()


@contextlib.contextmanager
def dask_executor(address: str, *, timeout: float = 30.0) -> Iterator[Executor]:
    """A :class:`concurrent.futures.Executor` on the Dask cluster whose scheduler is at
    ``address`` (``tcp://host:8786``), for :func:`run_study` (``pip install
    'pincal[cluster]'``; every worker needs the same pincal installed)."""
    from pincal.exceptions import UsageError

    try:
        from distributed import Client
    except ImportError:
        raise UsageError("--scheduler needs dask.distributed: pip install 'pincal[cluster]'"
                         ) from None
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as err:
        raise UsageError(f"--scheduler {address}: cannot reach a Dask scheduler there "
                         f"({type(err).__name__}: {err})") from None
    try:
        yield client.get_executor(pure=False)
    finally:
        client.close()


def run_study(
    nominal: HexapodGeometry,
    config: StudyConfig | None = None,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: bool = True,
    pose_sets: dict[str, Array] | None = None,
    on_result: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every case of ``config``; return tidy rows (one per case, model, method)."""
    config = config or StudyConfig()
    sets = pose_sets or design_pose_sets(nominal, config)
    lim = nominal.workspace_absolute()
    eval_rng = np.random.default_rng([config.seed, 999])
    space = hexapod_design_space(nominal)
    from pincal.design import sample_feasible

    eval_poses = sample_feasible(space, config.n_eval, eval_rng)
    assert np.all(eval_poses >= lim[:, 0] - 1e-12)
    cases: list[_Case] = []
    idx = 0
    for es in config.error_sets:
        for noise in config.noise_mm:
            for spec in config.pose_sets:
                for rep in range(config.repeats):
                    cases.append(_Case(idx, nominal, es, float(noise), spec.label, sets[spec.label],
                                       rep, eval_poses, tuple(config.methods),
                                       tuple(config.models), config.seed, config.random_errors,
                                       config.noise_distribution, config.instrument))
                    idx += 1
    bar = _Progress(len(cases), progress)
    results: dict[int, list[dict[str, Any]]] = {}
    own = None
    if executor is None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n > 1 and len(cases) > 1:
            # Each case limits itself to one BLAS thread (see _run_case).
            own = ProcessPoolExecutor(max_workers=n)
            executor = own
    try:
        if executor is None:
            for c in cases:
                results[c.index] = _run_case(c)
                if on_result:
                    on_result(results[c.index])
                bar.step()
        else:
            futures = {executor.submit(_run_case, c): c.index for c in cases}
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                if on_result:
                    on_result(results[futures[fut]])
                bar.step()
    finally:
        if own is not None:
            own.shutdown()
    return [row for k in sorted(results) for row in results[k]]


def summarise(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean metrics per (error set, noise, pose set, model, method) cell."""
    from collections import defaultdict

    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[(r["error_set"], r["noise_mm"], r["pose_set"], r["model"], r["method"])].append(r)
    out = []
    for (es, noise, ps, model, method), rs in sorted(groups.items()):
        out.append({
            "error_set": es, "noise_mm": noise, "pose_set": ps, "model": model, "method": method,
            "runs": len(rs),
            **{f"mean_{k}": float(np.mean([r[k] for r in rs])) for k in (
                "param_reduction_pct", "pos_max_after_mm", "rot_max_after_deg", "pos_reduction_pct",
                "rot_reduction_pct")},
            "pos_max_before_mm": float(np.mean([r["pos_max_before_mm"] for r in rs])),
            "rot_max_before_deg": float(np.mean([r["rot_max_before_deg"] for r in rs])),
        })
    return out


def findings(summary: Sequence[dict[str, Any]]) -> list[str]:
    """The paper's claims checked against a study's cell means, as sentences with counts."""
    by = {(r["error_set"], r["noise_mm"], r["pose_set"], r["model"], r["method"]): r for r in summary}
    out: list[str] = []

    def count(pred, filt) -> tuple[int, int]:
        keys = [k for k in by if filt(k)]
        return sum(bool(pred(k)) for k in keys), len(keys)

    for model in sorted({k[3] for k in by}):
        for metric, label in (("mean_pos_max_after_mm", "max position error at held-out poses"),
                              ("mean_rot_max_after_deg", "max orientation error at held-out poses")):
            for noise in sorted({k[1] for k in by}):
                w, n = count(lambda k, metric=metric: by[k][metric] < by[(k[0], k[1], k[2], k[3], "ls")][metric],
                             lambda k, noise=noise, model=model: k[3] == model and k[1] == noise
                             and k[4] == "linf" and (k[0], k[1], k[2], k[3], "ls") in by)
                if n:
                    out.append(f"{model}: L∞ gives a smaller {label} than least squares in {w} of {n} "
                               f"cells at noise {noise:g} mm")
        w, n = count(lambda k: by[k]["mean_param_reduction_pct"]
                     > by[(k[0], k[1], k[2], k[3], "ls")]["mean_param_reduction_pct"],
                     lambda k, model=model: k[3] == model and k[4] == "linf"
                     and (k[0], k[1], k[2], k[3], "ls") in by)
        if n:
            out.append(f"{model}: L∞ identifies the parameters better than least squares in {w} of "
                       f"{n} cells")
    pose_sets = sorted({k[2] for k in by})
    if "1" in pose_sets and "2" in pose_sets:
        w, n = count(lambda k: by[k]["mean_pos_max_after_mm"]
                     > by[(k[0], k[1], "2", k[3], k[4])]["mean_pos_max_after_mm"],
                     lambda k: k[2] == "1" and k[3] == "physical" and (k[0], k[1], "2", k[3], k[4]) in by)
        if n:
            out.append(f"physical: pose set 1 (32 random) is worse than pose set 2 (24 factorial) "
                       f"in {w} of {n} cells")
    for ps in pose_sets:
        ratios = [by[k]["mean_pos_max_after_mm"] / k[1] for k in by
                  if k[2] == ps and k[3] == "physical" and k[4] == "ls" and k[1] >= 0.001]
        if ratios:
            out.append(f"physical, least squares, pose set {ps}: max position error after calibration "
                       f"is {min(ratios):.2g}-{max(ratios):.2g} times the point noise sigma "
                       "(noise >= 0.001 mm)")
    return out


def model_verification(nominal: HexapodGeometry, errors: ErrorSet | str,
                       poses: Array) -> dict[str, Array]:
    """Section 5.1: true pose errors along ``poses`` and each model's prediction (N, 6) each
    (``errors``: an error set, or a paper table's name such as ``"table2"``)."""
    if isinstance(errors, str):
        errors = load_error_set(errors)
    actual = errors.actual(nominal)
    s = inverse_kinematics(nominal, poses)
    true = pose_error(forward_kinematics(actual, s, initial_poses=poses).poses, poses)
    out = {"true": true}
    for m, delta in ((PhysicalModel(nominal), errors.physical_delta(nominal)),
                     (Seed60Model(nominal), errors.seed60_delta(nominal))):
        out[m.name] = np.einsum("nkp,p->nk", m.jacobian(m.zero(), s, poses), delta)
    return out


def verification_path(nominal: HexapodGeometry, n: int = 60) -> Array:
    """A pose path through the workspace (each coordinate a different sinusoid)."""
    lim = nominal.workspace_absolute()
    c, h = lim.mean(axis=1), 0.9 * (lim[:, 1] - lim[:, 0]) / 2
    t = np.linspace(0, 1, n)[:, None]
    freq = np.array([1, 2, 1, 3, 2, 1])
    phase = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    return c + h * np.sin(2 * np.pi * freq * t + phase)


def table7(
    nominal: HexapodGeometry,
    errors: ErrorSet | str,
    *,
    noise_mm: float = 0.01,
    seed: int = 0,
    n_fit: int = 32,
    n_verify: int = 24,
    methods: Sequence[str] = ("linf", "ls"),
) -> dict[str, Any]:
    """Table 7's indicators at verification poses, before and after each method's calibration.

    The fit set is a union of factorial corners and a coordinate-exchange design
    (as the paper's Section 5.3); the verification poses are random in the workspace.
    """
    if isinstance(errors, str):
        errors = load_error_set(errors)
    rng = np.random.default_rng([seed, 7])
    space = hexapod_design_space(nominal)
    fact = make_design(space, "factorial", n_fit // 2, rng, "d").poses
    ce = make_design(space, "coordinate-exchange", n_fit - len(fact), rng, "d").poses
    fit = np.vstack([fact, ce])
    from pincal.design import sample_feasible

    verify = sample_feasible(space, n_verify, rng)
    actual = errors.actual(nominal)
    inst = PointsInstrument(default_targets(nominal.characteristic_length()), noise_mm * 1e-3)
    sim = simulate_measurements(nominal, actual, fit, inst, rng)
    ver = simulate_measurements(nominal, actual, verify, inst, rng)
    out: dict[str, Any] = {"before": indicators(pose_error(ver.measurements.poses, verify)),
                           "fit_poses": fit, "verify_poses": verify, "per_pose": {}}
    out["per_pose"]["before"] = pose_error(ver.measurements.poses, verify)
    for m in methods:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = calibrate_hexapod(nominal, sim.measurements, method=m, outliers="off")
        # Command the verification poses with the calibrated model, measure again.
        cal = res.calibrated
        again = simulate_measurements(cal, actual, verify, inst, rng)
        e = pose_error(again.measurements.poses, verify)
        out[m] = indicators(e)
        out["per_pose"][m] = e
        out[f"{m}_result"] = res
    return out


def markdown_table7(t7: dict) -> str:
    """Table 7 (before, L∞, least squares) as a Markdown table, mm and degrees."""
    def fmt(ind, kind, key, scale):
        return f"{getattr(ind, f'{kind}_{key}') * scale:.4f}"

    lines = ["| indicator | before pos [mm] | before ori [deg] | L∞ pos [mm] | L∞ ori [deg] | LS pos [mm] | LS ori [deg] |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for key, label in (("max", "Maximum error"), ("range", "Range of error"),
                       ("mean", "Average error"), ("rms", "Root-mean-square error")):
        row = [label]
        for which in ("before", "linf", "ls"):
            ind = t7[which]
            row += [fmt(ind, "position", key, 1e3), fmt(ind, "orientation", key, np.degrees(1.0))]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)
