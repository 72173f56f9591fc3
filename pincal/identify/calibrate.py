"""Iterated identification: forward kinematics -> residual -> solve -> update.

Each iteration linearises the model at the current estimate (forward
kinematics with the corrected parameters), builds the weighted problem
``A step ≈ b``, solves it in the identifiable subspace by the chosen method
and applies the step. Iterating removes the linearisation error, so large
errors (the paper's Table 5) are identified as exactly as small ones. The
identifiable set is fixed at the first linearisation and reported; dropped
parameters stay at their nominal values, never at a meaningless estimate.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.base import ErrorModel
from pincal.exceptions import InputError, NumericalError, warn
from pincal.identify.identifiability import DEFAULT_RCOND, Identifiability, analyse_identifiability
from pincal.identify.minimax import least_squares_among_minimax
from pincal.identify.problem import LinearProblem, build_problem, row_weights
from pincal.identify.solvers import METHODS, Solution, solve
from pincal.measurements import Measurements
from pincal.metrics import FitIndicators

#: Above this many residual rows the L∞ tie-break QP is skipped (dense QP too large).
TIEBREAK_MAX_ROWS = 20_000
#: How much the final tie-break step may raise the largest (nonlinear) residual, relative.
TIEBREAK_TOLERANCE = 1e-3

__all__ = ["ParameterEstimate", "IterationRecord", "CalibrationResult", "calibrate", "fit_objective"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ParameterEstimate:
    """An identified parameter correction [SI unit]."""

    name: str
    unit: str
    group: str
    value: float
    identifiable: bool
    geometric: bool
    description: str = ""


@dataclass(frozen=True)
class IterationRecord:
    iteration: int
    objective: float  # method's objective of the weighted residuals before the step [m]
    position_max: float  # [m]
    orientation_max: float  # [rad]
    predicted_change: float  # max |A step| [m]
    solver: str
    status: str
    solve_time: float
    model_time: float


def fit_objective(method: str, weighted_residuals: Array) -> float:
    """The method's objective of weighted residuals: max |r|, mean |r| or RMS [m]."""
    r = np.asarray(weighted_residuals).ravel()
    if r.size == 0:
        return 0.0
    if method == "linf":
        return float(np.max(np.abs(r)))
    if method == "l1":
        return float(np.mean(np.abs(r)))
    return float(np.sqrt(np.mean(r**2)))


class FitObjective:
    """The fit's objective and identifiability summary, for results that hold
    ``method``, ``weights`` (6,), ``components``, ``residuals_before``/``_after`` and an
    ``identifiability`` (:class:`CalibrationResult` and the calibration record)."""

    method: str
    weights: Array
    components: tuple[bool, ...]
    residuals_before: Array
    residuals_after: Array
    identifiability: Identifiability

    @property
    def rank(self) -> int:
        """Number of identifiable parameters."""
        return self.identifiability.rank

    @property
    def condition_number(self) -> float:
        """Condition number of the column-scaled Jacobian on the identifiable set."""
        return self.identifiability.condition_identifiable

    def weighted(self, residuals: Array) -> Array:
        """The residual components the fit used (measured, weight > 0), weighted [m]."""
        c = np.asarray(self.components, dtype=bool) & (np.asarray(self.weights) > 0)
        return np.asarray(residuals)[:, c] * np.asarray(self.weights)[c]

    @property
    def objective_before(self) -> float:
        """The method's objective of the weighted residuals before [m]."""
        return fit_objective(self.method, self.weighted(self.residuals_before))

    @property
    def objective_after(self) -> float:
        """The method's objective of the weighted residuals after [m]."""
        return fit_objective(self.method, self.weighted(self.residuals_after))


@dataclass
class CalibrationResult(FitObjective, FitIndicators):
    """Everything a calibration produced; :meth:`to_dict` is the ``report.json`` content."""

    model: str
    method: str
    solver: str
    solver_status: str
    converged: bool
    iterations: int
    delta: Array
    parameters: list[ParameterEstimate]
    identifiability: Identifiability
    weights: Array
    residuals_before: Array
    residuals_after: Array
    components: tuple[bool, ...]
    history: list[IterationRecord]
    timings: dict[str, float]
    warnings: list[str] = field(default_factory=list)
    notes: dict[str, Any] = field(default_factory=dict)
    calibrated: Any = None
    row_ids: tuple[str, ...] = ()
    solution: Solution | None = None
    linear_fit_residuals: Array | None = None
    #: (N, 6) pose errors a linear model predicts at the fit poses (``seed60``), [m, rad].
    linear_prediction: Array | None = None
    #: What ``residuals_after`` are residuals of: ``"geometry"`` (the calibrated model) or
    #: ``"linear model"`` (a linear error model with no geometry written).
    after_model: str = "geometry"

    def parameter(self, name: str) -> ParameterEstimate:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_dict(self, length_unit: str = "mm", angle_unit: str = "deg") -> dict[str, Any]:
        from pincal.units import from_si

        def value(p: ParameterEstimate) -> tuple[float, str]:
            if p.unit == "m":
                return float(from_si(p.value, length_unit)), length_unit
            if p.unit == "rad":
                return float(from_si(p.value, angle_unit)), angle_unit
            return float(p.value), p.unit

        params = []
        for p in self.parameters:
            v, u = value(p)
            params.append({"name": p.name, "value": v, "unit": u, "value_si": p.value,
                           "unit_si": p.unit, "group": p.group, "identifiable": p.identifiable,
                           "geometric": p.geometric, "description": p.description})
        return {
            "model": self.model,
            "method": self.method,
            "solver": self.solver,
            "solver_status": self.solver_status,
            "converged": self.converged,
            "iterations": self.iterations,
            "rank": self.rank,
            "n_parameters": len(self.parameters),
            "condition_number": self.condition_number,
            "rot_weight_m_per_rad": float(self.weights[3]),
            "component_weights": self.weights.tolist(),
            "measured_components": list(self.components),
            "objective": {"units": "m (weighted)", "before": self.objective_before,
                          "after": self.objective_after},
            "fit": {"before": self.before.to_dict(length_unit, angle_unit),
                    "after": self.after.to_dict(length_unit, angle_unit)},
            "parameters": params,
            "identifiability": self.identifiability.to_dict(),
            "linear_model_fit": None if self.linear_fit is None
            else self.linear_fit.to_dict(length_unit, angle_unit),
            "history": [r.__dict__ for r in self.history],
            "timings_s": self.timings,
            "warnings": list(self.warnings),
            "notes": self.notes,
            "per_pose": {
                "ids": list(self.row_ids),
                "units": "m, rad",
                "residual_before": self.residuals_before.tolist(),
                "residual_after": self.residuals_after.tolist(),
            },
        }


def calibrate(
    model: ErrorModel,
    measurements: Measurements,
    *,
    method: str = "linf",
    solver: str = "auto",
    rot_weight: float,
    axis_weights: Array | None = None,
    max_iter: int = 20,
    xtol: float = 1e-11,
    rcond: float = DEFAULT_RCOND,
    regularization: float = 0.0,
    prior_sigma: Array | None = None,
    tiebreak: bool | None = None,
    strategy: str = "auto",
) -> CalibrationResult:
    """Identify ``model``'s parameters from ``measurements``.

    Parameters
    ----------
    method:
        ``linf`` (minimax LP, the paper's), ``l1`` (least absolute deviations)
        or ``ls`` (least squares).
    solver:
        ``proxsuite`` or ``highs`` for the LPs (least squares uses LAPACK).
    rot_weight:
        Length per radian [m/rad] that weights orientation residual rows.
    axis_weights:
        Optional extra weights of the six pose-error components.
    max_iter:
        Re-linearisations at most; ``1`` is the paper's single linear solve.
    xtol:
        Stop when a step changes no weighted residual by more than this [m]
        (plus ``1e-9`` of the largest residual), or when no weighted residual
        exceeds it.
    rcond:
        Relative singular-value threshold of the identifiability analysis.
    regularization:
        Tikhonov weight on the column-scaled parameters (0: none).
    prior_sigma:
        Optional Gaussian prior standard deviations per parameter [SI]; with
        ``regularization`` = the noise variance [m²] this is a MAP estimate.
    tiebreak:
        For ``linf``, the estimate is the least-squares point among the minimax solutions
        (unique; see :mod:`pincal.identify.minimax`). ``None`` (default): exchange
        vertices while iterating (fast, warm-started), the tie-break once at the
        converged point -- and at every step with ``strategy="full"``, whose LP solvers
        return arbitrary points of the optimal face. ``True``: the tie-break at every
        step. ``False``: never (the estimate is then one vertex of the optimal face).
        Skipped above :data:`TIEBREAK_MAX_ROWS` rows.
    strategy:
        How L∞ steps are solved (:func:`~pincal.identify.solvers.solve`): ``"auto"``
        uses the exchange algorithm for every unpenalised L∞ step (the re-linearised
        LPs are near-degenerate, where it is exact and fastest), ``"full"`` one LP by
        ``solver``, ``"exchange"`` always the exchange.
    """
    if method not in METHODS:
        raise InputError(f"method {method!r}: valid methods are {', '.join(METHODS)}")
    if max_iter < 1:
        raise InputError(f"max_iter must be at least 1, got {max_iter}")
    from pincal._threads import single_threaded_blas

    with single_threaded_blas():
        return _calibrate(model, measurements, method=method, solver=solver, rot_weight=rot_weight,
                          axis_weights=axis_weights, max_iter=max_iter, xtol=xtol, rcond=rcond,
                          regularization=regularization, prior_sigma=prior_sigma,
                          tiebreak=tiebreak, strategy=strategy)


def _calibrate(model: ErrorModel, measurements: Measurements, **options: Any) -> CalibrationResult:
    return _IteratedFit(model, measurements, **options).run()


class _IteratedFit:
    """The iterated identification, one method per step of :func:`calibrate`:
    :meth:`linearise` -> :meth:`first_analysis` (identifiability, row count, penalty, once)
    -> :meth:`solve_step` -> :meth:`accept_step` (the line-search safeguard), repeated;
    then :meth:`final_tiebreak` (L∞), :meth:`keep_best_iterate`, :meth:`quality_warnings`
    and :meth:`result`."""

    def __init__(self, model: ErrorModel, measurements: Measurements, *, method: str,
                 solver: str, rot_weight: float, axis_weights: Array | None, max_iter: int,
                 xtol: float, rcond: float, regularization: float, prior_sigma: Array | None,
                 tiebreak: bool | None, strategy: str) -> None:
        self.t_start = time.perf_counter()
        self.model, self.measurements = model, measurements
        self.method, self.solver, self.strategy = method, solver, strategy
        self.max_iter, self.xtol, self.rcond = max_iter, xtol, rcond
        self.regularization, self.prior_sigma, self.tiebreak = regularization, prior_sigma, tiebreak
        weights = row_weights(rot_weight, axis_weights)
        comps = measurements.components
        if model.residual_space == "leg":
            # Leg-space residuals are six leg lengths per pose [m]: no rotation weight applies.
            if not all(comps):
                raise InputError("leg-space residuals need full poses (position and orientation); "
                                 "these measurements are position-only: use the pose-space "
                                 "formulation", source=measurements.source)
            weights = np.ones(6) if axis_weights is None else np.asarray(axis_weights, dtype=float)
        self.weights, self.comps = weights, comps
        self.readings, self.measured = measurements.readings, measurements.poses
        self.names = model.parameter_names
        self.units = [p.unit for p in model.parameters]
        self.delta = model.zero()
        self.predicted: Array | None = None
        self.history: list[IterationRecord] = []
        self.ident: Identifiability | None = None
        self.base: NDArray[np.int64] | None = None
        self.warnings: list[str] = []
        self.best: tuple[float, Array] | None = None
        self.linear_fit: Array | None = None
        self.residuals_before: Array | None = None
        self.converged = False
        self.sol: Solution | None = None
        self.model_time = self.solve_time = 0.0
        self.penalty_full: Array | None = None
        self.pending: tuple[Array, Array] | None = None  # residuals the line search evaluated
        self.settled_tiebreak = False
        self.comp_mask = np.asarray(comps) & (np.asarray(weights) > 0)  # rows build_problem keeps
        self.warm = None  # the exchange's last reference: the next step's LP is a nearby one
        # The L∞ tie-break at every step: with the full-LP strategy (its solvers return
        # arbitrary points of the optimal face) and when there is only one step; else once
        # at the end.
        self.tiebreak_each_step = tiebreak if tiebreak is not None else (
            strategy == "full" or max_iter == 1)

    # ------------------------------------------------------------------ helpers
    def _warn(self, msg: str) -> None:
        self.warnings.append(msg)
        warn(msg)

    def weighted_objective(self, res: Array) -> float:
        return fit_objective(self.method, res[:, self.comp_mask] * self.weights[self.comp_mask])

    def _problem(self, r: Array, J: Array) -> LinearProblem:
        return build_problem(r, J, components=self.comps, weights=self.weights,
                             parameter_names=self.names, parameter_units=self.units)

    def unpenalised_step(self, Ab: Array, b: Array, use_tiebreak: bool) -> tuple[Solution, bool]:
        """An L∞ / L1 step, and whether the tie-break was applied to it."""
        method, xtol = self.method, self.xtol
        ls = solve(Ab, b, method="ls")
        r_ls = b - Ab @ ls.x
        if float(np.max(np.abs(r_ls))) <= xtol:
            # A (numerically) consistent system: every method's optimum is below the
            # floor, and interior-point LP solvers struggle with such degenerate problems.
            return ls, False
        # Solve for the correction to the least-squares point: the LP then sees
        # residual-sized numbers, so solver tolerances are relative to the fit's
        # residuals rather than to the (possibly much larger) initial errors.
        # L∞ steps: the exchange algorithm (exact, and fastest on these
        # near-degenerate LPs) unless a strategy is forced.
        strat = "exchange" if self.strategy == "auto" and method == "linf" else (
            "full" if self.strategy == "auto" else self.strategy)
        sol = solve(Ab, r_ls, method=method, solver=self.solver, strategy=strat,
                    warm_start=self.warm)
        self.warm = sol.reference
        sol.x = sol.x + ls.x
        sol.objective = fit_objective("linf", b - Ab @ sol.x) if method == "linf" \
            else float(np.sum(np.abs(b - Ab @ sol.x)))
        tb = method == "linf" and use_tiebreak and Ab.shape[0] <= TIEBREAK_MAX_ROWS
        if tb:
            sol.x = least_squares_among_minimax(Ab, b, sol.x)
        return sol, tb

    # ------------------------------------------------------------------ the steps
    def linearise(self, it: int) -> tuple[Array, Array] | None:
        """Residuals and Jacobian at the current estimate; ``None`` when the updated model
        cannot be evaluated (the iteration diverged: the best iterate is restored)."""
        try:
            if self.pending is None:
                r, self.predicted = self.model.residuals(self.delta, self.readings, self.measured,
                                                         initial=self.predicted)
            else:
                (r, self.predicted), self.pending = self.pending, None
            J = self.model.jacobian(self.delta, self.readings, self.predicted)
        except NumericalError as err:
            if it == 1 or self.best is None:
                raise
            self._warn(f"iteration {it}: the updated model cannot be evaluated ({err}); the "
                       "iteration diverged, returning the best earlier iterate")
            self.delta = self.best[1]
            self.predicted = None
            return None
        return r, J

    def first_analysis(self, prob: LinearProblem) -> None:
        """At the first linearisation: what is identifiable, enough rows, the penalty."""
        names, units, m = self.names, self.units, self.measurements
        prefer = self.model.identification_priority()
        ident = analyse_identifiability(prob.A, names, units, rcond=self.rcond, prefer=prefer)
        self.ident, self.base = ident, ident.identifiable_index
        rows = prob.A.shape[0]
        per_pose = max(1, rows // max(len(m), 1))
        # The minimum for the model's parameters (a pose set this small also caps the rank,
        # so a count from the rank would understate it).
        need = len(names) // per_pose + 1
        if rows <= ident.rank or rows < len(names):
            if rows <= ident.rank:
                raise InputError(
                    f"{len(m)} poses give {rows} residual rows for {len(names)} parameters: the "
                    f"fit would be exact and could not reveal any error; measure at least "
                    f"{need} poses ({per_pose} rows each; 3 or more times that is advisable)",
                    source=m.source)
            self._warn(f"only {rows} residual rows for {len(names)} parameters ({len(m)} poses, "
                       f"{per_pose} rows each): measure at least {need} poses, 3 or more times "
                       "that is advisable")
        if not ident.full_rank:
            self._warn(f"{len(ident.dropped)} of {len(names)} parameters are not identifiable "
                       f"from these {len(m)} poses and stay at nominal: "
                       f"{', '.join(ident.dropped[:12])}"
                       + (f" and {len(ident.dropped) - 12} more (all in the record's "
                          "identifiability)" if len(ident.dropped) > 12 else ""))
        if self.regularization > 0:
            col = np.linalg.norm(prob.A, axis=0)
            if self.prior_sigma is not None:
                self.penalty_full = self.regularization / np.asarray(self.prior_sigma,
                                                                     dtype=float) ** 2
            else:
                self.penalty_full = self.regularization * col**2

    def solve_step(self, prob: LinearProblem) -> tuple[Solution, Array, bool]:
        """The linearised step (full parameter vector) and whether it is tie-broken."""
        assert self.base is not None
        base = self.base
        pen = None if self.penalty_full is None else self.penalty_full[base]
        sol = None
        used_tiebreak = False
        Ab = prob.A[:, base]
        if pen is None and self.method != "ls":
            sol, used_tiebreak = self.unpenalised_step(Ab, prob.b, self.tiebreak_each_step)
        if sol is None:
            # The penalty acts on the total correction delta + step, not on the step alone.
            center = None if pen is None else -np.asarray(self.delta)[base]
            sol = solve(Ab, prob.b, method=self.method, solver=self.solver, penalty=pen,
                        penalty_center=center,
                        strategy="full" if self.strategy == "auto" else self.strategy)
        step = np.zeros(len(self.names))
        step[base] = sol.x
        return sol, step, used_tiebreak

    def accept_step(self, it: int, step: Array, obj: float,
                    fallback: Callable[[], Array] | None = None) -> bool:
        """The safeguard: take the step only if it lowers the (nonlinear) objective, halving
        it up to three times. Near a degenerate minimax optimum the linearised steps can jump
        along a flat face; without this the iteration wandered instead of converging. An L∞
        or L1 step that no halving makes useful is then replaced by ``fallback`` (the
        least-squares step: with an ill-conditioned identifiable set the LP's vertex can
        lean on a weak direction that the nonlinear model does not follow).
        Returns whether to continue iterating."""
        model = self.model
        for attempt in range(8 if fallback is not None else 4):
            if attempt == 4 and fallback is not None:
                step = fallback()
            cand = model.update(self.delta, step)
            t2 = time.perf_counter()
            try:
                r_c, pred_c = model.residuals(cand, self.readings, self.measured,
                                              initial=self.predicted)
                f_c = self.weighted_objective(r_c)
            except (NumericalError, InputError):
                # The candidate is no robot (a leg of non-positive length, no assembly):
                # a rejected step, halved like one that does not help -- never the data's
                # fault, which the starting point has already passed.
                f_c = float("inf")
            self.model_time += time.perf_counter() - t2
            if f_c < obj * (1 - 1e-12) or f_c <= self.xtol:
                self.delta, self.pending = cand, (r_c, pred_c)
                return True
            step = 0.5 * step
        # No step lowers the objective any more: a (local) optimum to rounding -- unless
        # it happens at the first step, where the linearisation should always help.
        self.converged = it > 1
        if it == 1:
            self._warn(f"the first {self.method} step did not lower the objective ({obj:.4g} m); "
                       "the nominal model may be too far from the data for a linearised fit")
        return False

    def iterate(self) -> None:
        model, comps, xtol, max_iter = self.model, self.comps, self.xtol, self.max_iter
        for it in range(1, max_iter + 1):
            t0 = time.perf_counter()
            lin = self.linearise(it)
            if lin is None:
                break
            r, J = lin
            t1 = time.perf_counter()
            self.model_time += t1 - t0
            if self.residuals_before is None:
                self.residuals_before = r.copy()
            prob = self._problem(r, J)
            obj = fit_objective(self.method, prob.b)
            if self.best is None or obj < self.best[0]:
                self.best = (obj, self.delta.copy())
            if self.ident is None:
                self.first_analysis(prob)
            scale = float(np.max(np.abs(prob.b))) if prob.b.size else 0.0
            if it > 1 and scale <= xtol:
                # Nothing measurable is left to fit (noise-free data at the rounding floor).
                self.converged = True
                break
            sol, step, used_tiebreak = self.solve_step(prob)
            self.sol = sol
            self.solve_time += sol.time
            self.linear_fit = r - np.einsum("nkp,p->nk", J, step)
            change = float(np.max(np.abs(prob.A @ step))) if prob.A.size else 0.0
            pos_max = float(np.max(np.linalg.norm(r[:, :3], axis=1))) if r.size else 0.0
            rot_max = float(np.max(np.linalg.norm(r[:, 3:], axis=1))) if any(comps[3:]) else 0.0
            self.history.append(IterationRecord(it, obj, pos_max, rot_max, change, sol.solver,
                                                sol.status, sol.time, t1 - t0))
            if change <= xtol + 1e-9 * scale:
                self.delta = model.update(self.delta, step)
                self.converged = True
                self.settled_tiebreak = used_tiebreak  # the estimate is the tie-break point
                break
            if max_iter == 1 or self.penalty_full is not None:
                # One linearisation only (seed60, as the paper), or a penalised fit, whose
                # merit function would need the penalty too: take the step as it is.
                self.delta = model.update(self.delta, step)
                if max_iter == 1:
                    break
                continue
            def least_squares_step(prob: LinearProblem = prob) -> Array:
                full = np.zeros(len(self.names))
                full[self.base] = solve(prob.A[:, self.base], prob.b, method="ls").x
                return full

            fallback = least_squares_step if self.method != "ls" else None
            if not self.accept_step(it, step, obj, fallback):
                break

    def final_tiebreak(self, r_after: Array, pred_after: Array) -> tuple[Array, float, float]:
        """The L∞ estimate: the least-squares point among the minimax solutions of the
        converged linearisation (unique; an exchange vertex is one arbitrary point of the
        optimal face, and on the demo data it had 2.3x the parameter error of this point).
        Returns the residuals after, the objective and the objective iterates compare with."""
        final_obj = self.weighted_objective(r_after)
        compare_obj = final_obj  # what the iterates are compared with (before the tie-break)
        if not (self.method == "linf" and self.tiebreak is not False and self.base is not None
                and final_obj > self.xtol and self.penalty_full is None and self.max_iter > 1
                and not self.settled_tiebreak
                and r_after[:, self.comp_mask].size <= TIEBREAK_MAX_ROWS):
            return r_after, final_obj, compare_obj
        model = self.model
        try:
            J = model.jacobian(self.delta, self.readings, pred_after)
            prob = self._problem(r_after, J)
            last, _ = self.unpenalised_step(prob.A[:, self.base], prob.b, True)
            step = np.zeros(len(self.names))
            step[self.base] = last.x
            cand = model.update(self.delta, step)
            r_c, _ = model.residuals(cand, self.readings, self.measured, initial=pred_after)
            f_c = self.weighted_objective(r_c)
            # The tie-break gives up <= 1e-6 of the linearised minimax value; its step along
            # the optimal face (~0.3 mm of parameters on the demo data) adds a second-order
            # change of the nonlinear one (+7e-5 relative there). Accept up to 0.1 %.
            if f_c <= final_obj * (1 + TIEBREAK_TOLERANCE) + self.xtol:
                self.delta = cand
                return r_c, f_c, final_obj
        except NumericalError:
            pass
        return r_after, final_obj, compare_obj

    def keep_best_iterate(self, r_after: Array, compare_obj: float) -> Array:
        """The best iterate, if the iteration ended above it (and say so)."""
        best = self.best
        if best is not None and best[0] < compare_obj * (1 - 1e-6) - self.xtol \
                and self.max_iter > 1:
            self._warn(f"the {self.method} iteration ended at objective {compare_obj:.4g} m above "
                       f"the best iterate's {best[0]:.4g} m; returning the best iterate")
            self.delta = best[1]
            r_after, _ = self.model.residuals(self.delta, self.readings, self.measured)
        return r_after

    def quality_warnings(self, r_after: Array) -> None:
        """A fit worse than nominal, or an iteration that did not converge."""
        assert self.residuals_before is not None
        c = np.asarray(self.comps)
        obj_before = fit_objective(self.method, self.residuals_before[:, c] * self.weights[c])
        obj_after = fit_objective(self.method, r_after[:, c] * self.weights[c])
        if obj_after > obj_before * (1 + 1e-6) + self.xtol:
            self._warn(f"the calibrated model fits the measurements WORSE than the nominal one "
                       f"({self.method} objective {obj_after:.4g} m after vs {obj_before:.4g} m "
                       f"before): the {self.model.name} model cannot represent these errors; do "
                       "not use this calibration")
        if not self.converged and self.max_iter > 1:
            self._warn(f"the {self.method} iteration did not converge in {self.max_iter} "
                       "iterations")

    def result(self, r_after: Array) -> CalibrationResult:
        ident, sol, model, delta = self.ident, self.sol, self.model, self.delta
        assert ident is not None and sol is not None and self.residuals_before is not None
        ident_set = set(ident.identifiable_index.tolist())
        params = [
            ParameterEstimate(p.name, p.unit, p.group, float(delta[k]), k in ident_set,
                              p.geometric, p.description)
            for k, p in enumerate(model.parameters)
        ]
        return CalibrationResult(
            model=model.name,
            method=self.method,
            solver=sol.solver,
            solver_status=sol.status,
            converged=self.converged or self.max_iter == 1,
            iterations=len(self.history),
            delta=delta,
            parameters=params,
            identifiability=ident,
            weights=self.weights,
            residuals_before=self.residuals_before,
            residuals_after=r_after,
            components=tuple(self.comps),
            history=self.history,
            timings={"model": self.model_time, "solve": self.solve_time,
                     "total": time.perf_counter() - self.t_start},
            warnings=self.warnings,
            notes=model.describe(delta),
            row_ids=self.measurements.ids,
            solution=sol,
            linear_fit_residuals=self.linear_fit,
        )

    def run(self) -> CalibrationResult:
        self.iterate()
        t0 = time.perf_counter()
        r_after, pred_after = self.model.residuals(self.delta, self.readings, self.measured,
                                                   initial=self.predicted)
        self.model_time += time.perf_counter() - t0
        r_after, _, compare_obj = self.final_tiebreak(r_after, pred_after)
        r_after = self.keep_best_iterate(r_after, compare_obj)
        self.quality_warnings(r_after)
        return self.result(r_after)
