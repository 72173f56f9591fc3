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
  100 random evaluation poses, before and after calibration. Every row holds
  three evaluations of "before" and "after" (columns ``*_robot_*``,
  ``*_paper_*``, ``*_linear_*``); ``StudyConfig.evaluate`` picks the one the
  plain columns (``pos_max_after_mm`` ...) and the figures show:

  - ``robot``: the *true* robot (forward kinematics of the actual geometry)
    commanded through the calibrated geometry (for seed60: the geometry of its
    ``δl, δa, δb``, whether or not ``pincal calibrate`` would write it);
  - ``paper``: as the paper's Section 5.2, "pose errors were computed before
    and after kinematic calibration by using the pose error model": before
    ``J δp_true``, after ``J (δp_true - δp_identified)``, ``J`` the model's
    linear error Jacobian at the evaluation poses;
  - ``linear``: the true robot, commanded by the nominal controller at the
    pose corrected by the model's linear prediction, ``q - J δp_identified``
    (how a linear error model with no geometry is deployed; to first order
    the true pose error minus the model's prediction).

  Pose sets are pincal's (D-optimal for the physical model) or, with
  ``pose_design="paper"``, designed by the paper's rule (:func:`paper_pose_sets`).
* :func:`table7` -- Table 7's four indicators at 24 verification poses,
  before and after L∞ and least-squares calibration (any model, evaluation and
  pose design; the paper's Section 5.3 procedure with ``pose_design="paper"``).
* :func:`explanation_study` and :func:`win_rates` -- the experiment that
  explains the paper's result: how often L∞ gives the smaller maximum error
  than least squares, per model, evaluation, noise distribution, instrument.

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

from pincal.choices import STUDY_EVALUATIONS, STUDY_POSE_DESIGNS
from pincal.design import evenly_distributed, make_design
from pincal.instruments import Instrument, PointsInstrument, PoseInstrument, default_targets
from pincal.mechanisms.hexapod.calibration import calibrate_hexapod
from pincal.mechanisms.hexapod.design import hexapod_design_space
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.error_tables import ErrorSet, load_error_set, random_error_set
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics
from pincal.mechanisms.hexapod.simulate import simulate_measurements
from pincal.metrics import indicators
from pincal.rotations import matrix_to_rpy, pose_error, rpy_to_matrix, so3_exp

__all__ = [
    "markdown_table7",
    "StudyConfig",
    "PoseSetSpec",
    "run_study",
    "dask_executor",
    "design_pose_sets",
    "model_verification",
    "table7",
    "summarise",
    "findings",
    "verification_path",
    "DEFAULT_POSE_SETS",
    "ERROR_SET_LABELS",
    "paper_pose_sets",
    "explanation_study",
    "win_rates",
    "explanation_statements",
    "model_error_statements",
    "markdown_win_rates",
    "markdown_identification_by_pose_set",
    "markdown_reduction_vs_noise",
    "markdown_verification",
    "evaluate_after",
    "table7_trials",
    "markdown_table7_trials",
    "EVALUATIONS",
]

#: What each evaluation of "after" means (see the module docstring).
EVALUATIONS = {
    "robot": "true robot, commanded through the calibrated geometry",
    "paper": "linear error model with the identified parameters (paper Section 5.2)",
    "linear": "true robot, commanded at the pose corrected by the linear model",
}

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
    evaluate: str = "robot"  # which evaluation the plain columns show (EVALUATIONS)
    pose_design: str = "pincal"  # or "paper": the paper's pose-selection rule

    def __post_init__(self) -> None:
        from pincal.exceptions import UsageError

        if self.evaluate not in STUDY_EVALUATIONS:
            raise UsageError(f"evaluate {self.evaluate!r}: valid: {', '.join(STUDY_EVALUATIONS)}")
        if self.pose_design not in STUDY_POSE_DESIGNS:
            raise UsageError(f"pose design {self.pose_design!r}: valid: "
                             f"{', '.join(STUDY_POSE_DESIGNS)}")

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
    evaluate: str = "robot"


def design_pose_sets(nominal: HexapodGeometry, config: StudyConfig) -> dict[str, Array]:
    """The study's pose sets, designed once (seeded): pincal's (``config.criterion`` on the
    physical model's Jacobian) or, with ``config.pose_design == "paper"``, the paper's
    (:func:`paper_pose_sets`)."""
    if config.pose_design == "paper":
        return paper_pose_sets(nominal, config.pose_sets, seed=config.seed)
    space = hexapod_design_space(nominal)
    out = {}
    for k, spec in enumerate(config.pose_sets):
        rng = np.random.default_rng([config.seed, 1000 + k])
        out[spec.label] = make_design(space, spec.design, spec.n, rng, config.criterion).poses
    return out


def paper_pose_sets(nominal: HexapodGeometry, specs: Sequence[PoseSetSpec] = DEFAULT_POSE_SETS,
                    *, seed: int = 0) -> dict[str, Array]:
    """Pose sets 1-4 by the paper's own rule, as far as it is published.

    Section 5.2: set 1 "32 random poses"; set 2 "24 poses based on a full factorial
    exploration of the six pose variable limits"; sets 3-4 "selected from the workspace
    using a coordinate exchange algorithm for optimal experimental design". Section 3:
    the condition number of the error Jacobian (eq. 23) "will be used to choose the
    optimal pose measurement configurations". So: the criterion is the condition number
    (``cond``) of the paper's 60-parameter Jacobian (``seed60``; on its 36 identifiable
    columns, the only ones with a finite condition number), set 2 the 24 of the 64
    factorial corners that minimise it together, sets 3-4 coordinate exchange on it.
    The paper says neither which 24 corners nor which criterion its coordinate exchange
    optimised; this is the reading closest to its text. pincal's own designs
    (:func:`design_pose_sets`) use D-optimality on the physical model instead.
    """
    space = hexapod_design_space(nominal, model="seed60")
    out = {}
    for k, spec in enumerate(specs):
        rng = np.random.default_rng([seed, 2000 + k])
        out[spec.label] = make_design(space, spec.design, spec.n, rng, "cond").poses
    return out


def _true_delta(model: str, nominal: HexapodGeometry, errors: ErrorSet) -> Array:
    return errors.physical_delta(nominal) if model == "physical" else errors.seed60_delta(nominal)


def _max_components(e: Array) -> tuple[float, float]:
    return float(np.max(np.abs(e[:, :3]))), float(np.max(np.abs(e[:, 3:])))


def _linear_model(model: str, nominal: HexapodGeometry) -> PhysicalModel | Seed60Model:
    return PhysicalModel(nominal) if model == "physical" else Seed60Model(nominal)


def _robot_errors(actual: HexapodGeometry, readings: Array, poses: Array) -> Array:
    """Pose errors of the true robot at ``readings`` against the desired ``poses``; a pose
    the robot cannot reach (forward kinematics fails) counts as an infinite error."""
    fk = forward_kinematics(actual, readings, initial_poses=poses, raise_on_failure=False)
    e = pose_error(fk.poses, poses)
    e[~np.asarray(fk.converged, dtype=bool)] = np.inf
    return e


def _corrected_poses(poses: Array, d: Array) -> Array:
    """``poses`` moved against a predicted pose error ``d``: ``t - δt``, ``exp(-δω) R``."""
    R = so3_exp(-d[:, 3:]) @ rpy_to_matrix(poses[:, 3:])
    return np.concatenate([poses[:, :3] - d[:, :3], matrix_to_rpy(R)], axis=1)


def evaluate_after(model: str, nominal: HexapodGeometry, actual: HexapodGeometry,
                   delta: Array, true_delta: Array, poses: Array,
                   J: Array | None = None, before: Array | None = None
                   ) -> dict[str, tuple[Array, Array]]:
    """``{evaluation: (before, after)}`` pose errors (N, 6) [m, rad] at ``poses`` for a
    ``model`` estimate ``delta`` of a robot whose true parameters are ``true_delta``
    (:data:`EVALUATIONS`; ``J``: the model's Jacobian at ``poses`` and ``before``: the
    true robot's errors there, if already known)."""
    em = _linear_model(model, nominal)
    s = inverse_kinematics(nominal, poses)
    if J is None:
        J = em.jacobian(em.zero(), s, poses)
    if before is None:
        before = _robot_errors(actual, s, poses)
    predicted = np.einsum("nkp,p->nk", J, delta)
    g = em.geometry(delta)
    return {
        "robot": (before, _robot_errors(actual, inverse_kinematics(g, poses), poses)),
        "paper": (np.einsum("nkp,p->nk", J, true_delta),
                  np.einsum("nkp,p->nk", J, true_delta - delta)),
        "linear": (before, _robot_errors(
            actual, inverse_kinematics(nominal, _corrected_poses(poses, predicted)), poses)),
    }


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
    s_ev = inverse_kinematics(nominal, ev)
    before_ev = _robot_errors(actual, s_ev, ev)
    rows = []
    for model in case.models:
        true = _true_delta(model, nominal, errors)
        true_rms = float(np.sqrt(np.mean(true**2)))
        em = _linear_model(model, nominal)
        J_ev = em.jacobian(em.zero(), s_ev, ev)
        for method in case.methods:
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                # seed60: its geometry is evaluated below whether or not it would be
                # written, so the (cross-validated) geometry check is not needed here.
                res = calibrate_hexapod(nominal, sim.measurements, model=model, method=method,
                                        outliers="off", geometry_check=False)
            elapsed = time.perf_counter() - t0
            err_rms = float(np.sqrt(np.mean((res.delta - true) ** 2)))
            evals = evaluate_after(model, nominal, actual, res.delta, true, ev, J_ev, before_ev)
            metrics: dict[str, float] = {}
            for name, (b, a) in evals.items():
                pb, rb = _max_components(b)
                pa, ra = _max_components(a)
                metrics.update({f"pos_max_before_{name}_mm": pb * 1e3,
                                f"pos_max_after_{name}_mm": pa * 1e3,
                                f"rot_max_before_{name}_deg": float(np.degrees(rb)),
                                f"rot_max_after_{name}_deg": float(np.degrees(ra))})
            sel = case.evaluate
            pos_b, pos_a = metrics[f"pos_max_before_{sel}_mm"], metrics[f"pos_max_after_{sel}_mm"]
            rot_b, rot_a = metrics[f"rot_max_before_{sel}_deg"], metrics[f"rot_max_after_{sel}_deg"]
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
                "evaluate": sel,
                "pos_max_before_mm": pos_b,
                "pos_max_after_mm": pos_a,
                "rot_max_before_deg": rot_b,
                "rot_max_after_deg": rot_a,
                "pos_reduction_pct": 100.0 * (1.0 - pos_a / pos_b),
                "rot_reduction_pct": 100.0 * (1.0 - rot_a / rot_b),
                **metrics,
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
                                       config.noise_distribution, config.instrument,
                                       config.evaluate))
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
    per_eval = [f"{q}_{w}_{e}_{u}" for e in EVALUATIONS for q, u in (("pos_max", "mm"),
                                                                      ("rot_max", "deg"))
                for w in ("before", "after")]
    for (es, noise, ps, model, method), rs in sorted(groups.items()):
        out.append({
            "error_set": es, "noise_mm": noise, "pose_set": ps, "model": model, "method": method,
            "runs": len(rs), "evaluate": rs[0].get("evaluate", "robot"),
            **{f"mean_{k}": float(np.mean([r[k] for r in rs])) for k in (
                "param_reduction_pct", "pos_max_after_mm", "rot_max_after_deg", "pos_reduction_pct",
                "rot_reduction_pct")},
            "pos_max_before_mm": float(np.mean([r["pos_max_before_mm"] for r in rs])),
            "rot_max_before_deg": float(np.mean([r["rot_max_before_deg"] for r in rs])),
            **{f"mean_{k}": float(np.mean([r[k] for r in rs])) for k in per_eval if k in rs[0]},
        })
    return out


def findings(summary: Sequence[dict[str, Any]]) -> list[str]:
    """The paper's claims checked against a study's cell means, as sentences with counts."""
    by = {(r["error_set"], r["noise_mm"], r["pose_set"], r["model"], r["method"]): r for r in summary}
    out: list[str] = []
    ev = summary[0].get("evaluate", "robot") if summary else "robot"
    where = "at held-out poses" + ("" if ev == "robot" else f" ({ev} evaluation: {EVALUATIONS[ev]})")

    def count(pred, filt) -> tuple[int, int]:
        keys = [k for k in by if filt(k)]
        return sum(bool(pred(k)) for k in keys), len(keys)

    for model in sorted({k[3] for k in by}):
        for metric, label in (("mean_pos_max_after_mm", f"max position error {where}"),
                              ("mean_rot_max_after_deg", f"max orientation error {where}")):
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
    model: str = "physical",
    evaluate: str = "robot",
    pose_design: str = "pincal",
    noise_seed: int | None = None,
) -> dict[str, Any]:
    """Table 7's indicators at verification poses, before and after each method's calibration.

    The fit set is a union of factorial corners and a coordinate-exchange design, as the
    paper's Section 5.3 ("the union of a full factorial exploration and a coordinate
    exchange algorithm"): pincal's (D-optimal, physical model; random verification
    poses) or, with ``pose_design="paper"``, the paper's rule (condition number of the
    seed60 Jacobian, :func:`paper_pose_sets`; verification poses "evenly distributed in
    the workspace", a Halton set). ``model`` is calibrated; ``evaluate`` says how
    "before" and "after" are obtained (:data:`EVALUATIONS`): ``robot`` and ``linear``
    measure the true robot again with the same instrument (commanded through the
    calibrated geometry, or at the linearly corrected pose), ``paper`` uses the linear
    model (before ``J δp_true``, after ``J (δp_true - δp)``, no measurement).
    ``noise_seed``: draw the measurement noise from its own stream (the poses stay those of
    ``seed``), for repeating the experiment over noise draws (:func:`table7_trials`).
    """
    from pincal.exceptions import PincalError, UsageError

    if evaluate not in EVALUATIONS:
        raise UsageError(f"evaluate {evaluate!r}: valid: {', '.join(EVALUATIONS)}")
    if isinstance(errors, str):
        errors = load_error_set(errors)
    fit, verify, rng = _table7_poses(nominal, seed, n_fit, n_verify, pose_design)
    if noise_seed is not None:
        rng = np.random.default_rng([seed, 7, 1 + int(noise_seed)])
    actual = errors.actual(nominal)
    inst = PointsInstrument(default_targets(nominal.characteristic_length()), noise_mm * 1e-3)
    sim = simulate_measurements(nominal, actual, fit, inst, rng)
    ver = simulate_measurements(nominal, actual, verify, inst, rng)
    em = _linear_model(model, nominal)
    true = _true_delta(model, nominal, errors)
    s_ver = inverse_kinematics(nominal, verify)
    J = em.jacobian(em.zero(), s_ver, verify)
    before = pose_error(ver.measurements.poses, verify)
    if evaluate == "paper":
        before = np.einsum("nkp,p->nk", J, true)
    out: dict[str, Any] = {"before": indicators(before), "fit_poses": fit, "verify_poses": verify,
                           "per_pose": {"before": before}, "model": model, "evaluate": evaluate,
                           "pose_design": pose_design}
    for m in methods:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = calibrate_hexapod(nominal, sim.measurements, method=m, model=model,
                                    outliers="off", geometry_check=False)
        if evaluate == "paper":
            e = np.einsum("nkp,p->nk", J, true - res.delta)
        else:
            # Command the verification poses (through the calibrated geometry, or at the
            # linearly corrected pose with the nominal one) and measure again.
            try:
                if evaluate == "robot":
                    again = simulate_measurements(em.geometry(res.delta), actual, verify, inst, rng)
                else:
                    corrected = _corrected_poses(verify, np.einsum("nkp,p->nk", J, res.delta))
                    again = simulate_measurements(nominal, actual, corrected, inst, rng)
                e = pose_error(again.measurements.poses, verify)
            except PincalError:  # a commanded pose out of stroke, or not reachable
                e = np.full((len(verify), 6), np.inf)
        out[m] = indicators(e)
        out["per_pose"][m] = e
        out[f"{m}_result"] = res
    return out


_T7_CACHE: dict[tuple, tuple[HexapodGeometry, Array, Array, dict]] = {}


def _table7_poses(nominal: HexapodGeometry, seed: int, n_fit: int, n_verify: int,
                  pose_design: str) -> tuple[Array, Array, np.random.Generator]:
    """Table 7's fit and verification poses and the random stream after them (designed
    once per nominal geometry and options in a process: every model and evaluation of a
    study's Table 7 sees the same poses and noise)."""
    key = (id(nominal), seed, n_fit, n_verify, pose_design)
    hit = _T7_CACHE.get(key)
    if hit is None or hit[0] is not nominal:
        rng = np.random.default_rng([seed, 7])
        paper = pose_design == "paper"
        space = hexapod_design_space(nominal, model="seed60" if paper else "physical")
        crit = "cond" if paper else "d"
        fact = make_design(space, "factorial", n_fit // 2, rng, crit).poses
        ce = make_design(space, "coordinate-exchange", n_fit - len(fact), rng, crit).poses
        from pincal.design import sample_feasible

        verify = (evenly_distributed(space, n_verify, rng) if paper
                  else sample_feasible(space, n_verify, rng))
        hit = (nominal, np.vstack([fact, ce]), verify, rng.bit_generator.state)
        if len(_T7_CACHE) > 8:
            _T7_CACHE.clear()
        _T7_CACHE[key] = hit
    rng = np.random.default_rng()
    rng.bit_generator.state = hit[3]
    return hit[1].copy(), hit[2].copy(), rng


def table7_trials(nominal: HexapodGeometry, errors: ErrorSet | str = "table2", *,
                  trials: int = 30, noise_mm: float = 0.01, seed: int = 0,
                  cases: Sequence[tuple[str, str]] = (("physical", "robot"), ("seed60", "paper"),
                                                      ("seed60", "linear"), ("seed60", "robot")),
                  pose_design: str = "pincal") -> list[dict[str, Any]]:
    """Table 7's experiment repeated over ``trials`` noise draws (same robot and poses): per
    (model, evaluation), how often L∞ gives the smaller maximum position / orientation
    error at the verification poses, and the median reductions [%]."""
    out = []
    for model, ev in cases:
        res = [table7(nominal, errors, noise_mm=noise_mm, seed=seed, model=model, evaluate=ev,
                      pose_design=pose_design, noise_seed=k) for k in range(trials)]
        row: dict[str, Any] = {"model": model, "evaluate": ev, "trials": trials}
        for kind in ("position", "orientation"):
            a = np.array([getattr(t["linf"], f"{kind}_max") for t in res])
            b = np.array([getattr(t["ls"], f"{kind}_max") for t in res])
            before = np.array([getattr(t["before"], f"{kind}_max") for t in res])
            row[f"{kind}_linf_wins"] = int(np.sum(a < b))
            row[f"{kind}_median_reduction_linf_pct"] = float(np.median(100 * (1 - a / before)))
            row[f"{kind}_median_reduction_ls_pct"] = float(np.median(100 * (1 - b / before)))
        out.append(row)
    return out


def markdown_table7_trials(rows: Sequence[dict[str, Any]]) -> str:
    """:func:`table7_trials` as a Markdown table."""
    lines = ["| model | after | L∞ smaller max position | L∞ smaller max orientation | "
             "max position reduction L∞ / LS [%] | max orientation reduction L∞ / LS [%] |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['evaluate']} | {r['position_linf_wins']}/{r['trials']} | "
            f"{r['orientation_linf_wins']}/{r['trials']} | "
            f"{r['position_median_reduction_linf_pct']:.2f} / {r['position_median_reduction_ls_pct']:.2f} | "
            f"{r['orientation_median_reduction_linf_pct']:.2f} / "
            f"{r['orientation_median_reduction_ls_pct']:.2f} |")
    return "\n".join(lines)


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
    from pincal.validation import RANGE_DEFINITION

    return "\n".join(lines) + f"\n\n({RANGE_DEFINITION})"


# ---------------------------------------------------------------------- the explanation
#: The explanation experiment's grid: noise far below and about equal to the parameter
#: errors (random robots of error set II's sigma, 0.1 mm), the paper's CMM points and a
#: 6-D tracker, Gaussian and uniform (bounded) noise, pose set 3.
EXPLANATION_NOISE_MM = (0.001, 0.1)
EXPLANATION_INSTRUMENTS = ("points", "pose")
EXPLANATION_DISTRIBUTIONS = ("gaussian", "uniform")


def explanation_study(
    nominal: HexapodGeometry,
    *,
    trials: int = 30,
    noise_mm: Sequence[float] = EXPLANATION_NOISE_MM,
    instruments: Sequence[str] = EXPLANATION_INSTRUMENTS,
    distributions: Sequence[str] = EXPLANATION_DISTRIBUTIONS,
    error_set: str = "table4",
    pose_set: PoseSetSpec = DEFAULT_POSE_SETS[2],
    n_eval: int = 100,
    seed: int = 0,
    workers: int | None = None,
    executor: Executor | None = None,
    progress: bool = False,
    pose_sets: dict[str, Array] | None = None,
) -> list[dict[str, Any]]:
    """Rows of the experiment behind :func:`win_rates`: for every instrument and noise
    distribution, ``trials`` random robots (fresh errors of ``error_set``'s sigma per
    trial) per noise level, each calibrated by L∞ and least squares with the physical
    and the seed60 model; every row carries all evaluations (:data:`EVALUATIONS`)."""
    rows: list[dict[str, Any]] = []
    sets = pose_sets
    for instrument in instruments:
        for dist in distributions:
            cfg = StudyConfig(error_sets=(error_set,), noise_mm=tuple(noise_mm),
                              pose_sets=(pose_set,), repeats=trials, n_eval=n_eval, seed=seed,
                              random_errors=True, noise_distribution=dist, instrument=instrument)
            if sets is None:
                sets = design_pose_sets(nominal, cfg)
            rows += run_study(nominal, cfg, executor=executor, workers=workers,
                              progress=progress, pose_sets=sets)
    return rows


def win_rates(rows: Sequence[dict[str, Any]], *, metric: str = "pos") -> list[dict[str, Any]]:
    """How often L∞ gives a smaller maximum error than least squares, per cell.

    A trial is one robot with one noise draw, calibrated by both methods with one
    model; L∞ *wins* it when its maximum absolute ``metric`` (``pos`` or ``rot``) error
    component at the evaluation poses is smaller. Cells: (model, evaluation,
    instrument, noise distribution, noise level); each carries the trials, L∞'s wins,
    the win rate, and the two methods' median maximum errors [mm or deg].
    """
    from collections import defaultdict

    unit = "mm" if metric == "pos" else "deg"
    pairs: dict[tuple, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in rows:
        key = (r["model"], r.get("instrument", "points"), r.get("noise_distribution", "gaussian"),
               r["noise_mm"], r["error_set"], r["case"])
        pairs[key][r["method"]] = r
    cells: dict[tuple, list[tuple[float, float]]] = defaultdict(list)
    for (model, inst, dist, noise, _es, _case), by in pairs.items():
        if "linf" not in by or "ls" not in by:
            continue
        for ev in EVALUATIONS:
            col = f"{metric}_max_after_{ev}_{unit}"
            if col in by["linf"]:
                cells[(model, ev, inst, dist, noise)].append((by["linf"][col], by["ls"][col]))
    out = []
    order = {e: k for k, e in enumerate(EVALUATIONS)}
    for (model, ev, inst, dist, noise), v in sorted(
            cells.items(), key=lambda kv: (kv[0][0], order[kv[0][1]], kv[0][2], kv[0][3], kv[0][4])):
        a = np.array(v, dtype=float)
        wins = int(np.sum(a[:, 0] < a[:, 1]))
        out.append({"model": model, "evaluate": ev, "instrument": inst, "noise_distribution": dist,
                    "noise_mm": noise, "metric": metric, "trials": len(a), "linf_wins": wins,
                    "win_rate": wins / len(a), f"median_linf_{unit}": float(np.median(a[:, 0])),
                    f"median_ls_{unit}": float(np.median(a[:, 1]))})
    return out


def _cells(cells: Sequence[dict[str, Any]], **match: Any) -> list[dict[str, Any]]:
    return [c for c in cells if all(c[k] == v for k, v in match.items())]


def _rate(cs: Sequence[dict[str, Any]]) -> tuple[int, int]:
    return sum(c["linf_wins"] for c in cs), sum(c["trials"] for c in cs)


def explanation_statements(cells: Sequence[dict[str, Any]]) -> list[str]:
    """The explanation of the paper's result, as sentences whose numbers are computed from
    ``cells`` (:func:`win_rates`): where "L∞ gives fewer pose errors" appears and where not."""
    out: list[str] = []
    noises = sorted({c["noise_mm"] for c in cells})
    lo, hi = noises[0], noises[-1]

    def pct(w: int, n: int) -> str:
        return f"{w} of {n} trials ({100 * w / n:.0f} %)" if n else "no trials"

    for model in ("physical", "seed60"):
        for ev in EVALUATIONS:
            for noise in noises:
                cs = _cells(cells, model=model, evaluate=ev, noise_mm=noise)
                if not cs:
                    continue
                w, n = _rate(cs)
                spread = ", ".join(f"{c['instrument']}/{c['noise_distribution']} "
                                   f"{100 * c['win_rate']:.0f} %" for c in cs)
                out.append(f"{model}, {ev} evaluation, noise {noise:g} mm: L∞ gives the smaller "
                           f"maximum error in {pct(w, n)} [{spread}]")
    # The paper's claim: L∞ better when the noise is below the parameter errors.
    s_lin = _rate(_cells(cells, model="seed60", evaluate="linear", noise_mm=lo))
    s_pap = _rate(_cells(cells, model="seed60", evaluate="paper", noise_mm=lo))
    s_hi = _rate(_cells(cells, model="seed60", evaluate="linear", noise_mm=hi))
    p_all = _rate(_cells(cells, model="physical", evaluate="robot"))
    p_pts = _rate(_cells(cells, model="physical", evaluate="robot", instrument="points"))
    p_box = _rate(_cells(cells, model="physical", evaluate="robot", instrument="pose",
                         noise_distribution="uniform"))
    if s_lin[1] and p_all[1]:
        text = (f"The paper's model evaluated through its own linear prediction: seed60 at noise "
                f"{lo:g} mm, L∞ wins {pct(*s_lin)} (linear-model correction on the true robot) "
                f"and {pct(*s_pap)} (the paper's Section 5.2 evaluation)")
        if hi != lo:
            text += f"; at noise {hi:g} mm it wins {pct(*s_hi)} (linear-model correction)"
        text += (f". The physical model on the true robot: L∞ wins {pct(*p_all)}, "
                 f"{pct(*p_pts)} with the paper's CMM points")
        if p_box[1]:
            text += (f" and {pct(*p_box)} with a 6-D instrument whose every component has a "
                     "bounded uniform error")
        out.append(text + ".")
    return out


def model_error_statements(rows: Sequence[dict[str, Any]]) -> list[str]:
    """What is left after a least-squares fit, against the noise: the median RMS residual of
    each model's fit [mm] per noise level (systematic model error when it exceeds the
    noise, which for a CMM fit of the pose is about the point noise)."""
    out = []
    for model in sorted({r["model"] for r in rows}):
        for noise in sorted({r["noise_mm"] for r in rows}):
            v = [r["fit_objective_mm"] for r in rows
                 if r["model"] == model and r["noise_mm"] == noise and r["method"] == "ls"]
            if v:
                med = float(np.median(v))
                out.append(f"{model}, noise {noise:g} mm: least-squares fit leaves a median RMS "
                           f"residual of {med:.4g} mm ({med / noise:.3g} times the noise)")
    return out


def markdown_win_rates(cells: Sequence[dict[str, Any]]) -> str:
    """The win rates as a Markdown table: rows (model, evaluation), columns (instrument,
    distribution, noise); each entry ``wins/trials``."""
    cols = sorted({(c["instrument"], c["noise_distribution"], c["noise_mm"]) for c in cells},
                  key=lambda t: (t[0] != "points", t[1] != "gaussian", t[2]))
    head = "| model | evaluation | " + " | ".join(
        f"{i}, {d}, {n:g} mm" for i, d, n in cols) + " |"
    lines = [head, "|---|---|" + "---:|" * len(cols)]
    for model in sorted({c["model"] for c in cells}):
        for ev in EVALUATIONS:
            row = []
            for i, d, n in cols:
                cs = _cells(cells, model=model, evaluate=ev, instrument=i, noise_distribution=d,
                            noise_mm=n)
                row.append(f"{cs[0]['linf_wins']}/{cs[0]['trials']}" if cs else "-")
            if any(x != "-" for x in row):
                lines.append(f"| {model} | {ev} | " + " | ".join(row) + " |")
    return "\n".join(lines)


# ---------------------------------------------------------------------- tables in the figures' layout
def _mean(rows: Sequence[dict[str, Any]], col: str, **match: Any) -> float:
    v = [r[col] for r in rows if all(r[k] == m for k, m in match.items())]
    return float(np.mean(v)) if v else float("nan")


def markdown_identification_by_pose_set(rows: Sequence[dict[str, Any]], model: str) -> str:
    """Figures 6-8 as a table: mean parameter-error reduction [%] per error set and pose
    set (rows) and method and noise (columns), for ``model``."""
    noises = sorted({r["noise_mm"] for r in rows})
    methods = [m for m in ("linf", "ls") if any(r["method"] == m for r in rows)]
    label = {"linf": "L∞", "ls": "LS"}
    head = "| error set | pose set | " + " | ".join(
        f"{label.get(m, m)} {n:g} mm" for m in methods for n in noises) + " |"
    lines = [head, "|---|---|" + "---:|" * (len(methods) * len(noises))]
    for es in sorted({r["error_set"] for r in rows}):
        for ps in sorted({r["pose_set"] for r in rows}):
            vals = [_mean(rows, "param_reduction_pct", model=model, error_set=es, pose_set=ps,
                          method=m, noise_mm=n) for m in methods for n in noises]
            lines.append(f"| {es} | {ps} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
    return "\n".join(lines)


def markdown_reduction_vs_noise(rows: Sequence[dict[str, Any]], model: str, metric: str = "pos",
                                pose_set: str = "3",
                                evaluations: Sequence[str] = tuple(EVALUATIONS)) -> str:
    """Figures 9-10 as a table: mean reduction [%] of the maximum position (``pos``) or
    orientation (``rot``) error component at the evaluation poses, per error set and noise
    (rows), evaluation and method (columns), for ``model`` and ``pose_set``."""
    unit = "mm" if metric == "pos" else "deg"
    label = {"linf": "L∞", "ls": "LS"}
    sub = [r for r in rows if r["model"] == model and r["pose_set"] == pose_set]
    head = "| error set | noise σ [mm] | " + " | ".join(
        f"{ev}: {label[m]}" for ev in evaluations for m in ("linf", "ls")) + " |"
    lines = [head, "|---|---:|" + "---:|" * (2 * len(evaluations))]
    for es in sorted({r["error_set"] for r in sub}):
        for n in sorted({r["noise_mm"] for r in sub}):
            vals = []
            for ev in evaluations:
                for m in ("linf", "ls"):
                    rs = [r for r in sub if r["error_set"] == es and r["noise_mm"] == n
                          and r["method"] == m]
                    red = [100.0 * (1.0 - r[f"{metric}_max_after_{ev}_{unit}"]
                                    / r[f"{metric}_max_before_{ev}_{unit}"]) for r in rs]
                    vals.append(float(np.mean(red)) if red else float("nan"))
            lines.append(f"| {es} | {n:g} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
    return "\n".join(lines)


def markdown_verification(ver: dict[str, Array], every: int = 10) -> str:
    """Figures 4-5 as a table: the true pose error along the path and each model's
    prediction, every ``every``-th pose, plus the largest prediction error [mm, deg]."""
    models = [k for k in ver if k != "true"]
    head = ("| pose | " + " | ".join(f"{w} δ{c}" for c in ("x", "y", "z") for w in ["true", *models])
            + " | " + " | ".join(f"{w} δω{c}" for c in ("x", "y", "z") for w in ["true", *models])
            + " |")
    n_cols = 6 * (1 + len(models))
    lines = [head, "|---:|" + "---:|" * n_cols]
    for k in range(0, len(ver["true"]), every):
        cells = [f"{ver[w][k, c] * 1e3:.4f}" for c in range(3) for w in ["true", *models]]
        cells += [f"{np.degrees(ver[w][k, 3 + c]):.5f}" for c in range(3) for w in ["true", *models]]
        lines.append(f"| {k + 1} | " + " | ".join(cells) + " |")
    worst = [f"largest \\|prediction − true\\|: {m} {np.abs(ver[m] - ver['true'])[:, :3].max() * 1e3:.4f} mm, "
             f"{np.degrees(np.abs(ver[m] - ver['true'])[:, 3:].max()):.5f}°" for m in models]
    return "\n".join(lines) + "\n\n" + "; ".join(worst) + (
        f" (true errors up to {np.abs(ver['true'][:, :3]).max() * 1e3:.4f} mm, "
        f"{np.degrees(np.abs(ver['true'][:, 3:]).max()):.5f}°)")
