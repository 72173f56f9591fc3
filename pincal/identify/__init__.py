"""Identification: build the weighted linearised problem (``problem``), analyse
what it can identify (``identifiability``), solve it by L∞ / L1 / least squares
(``solvers``), iterate to convergence (``calibrate``)."""

from pincal.identify.identifiability import Identifiability, analyse_identifiability
from pincal.identify.problem import LinearProblem, build_problem
from pincal.identify.solvers import METHODS, SOLVERS, Solution, solve

__all__ = [
    "Identifiability",
    "analyse_identifiability",
    "LinearProblem",
    "build_problem",
    "solve",
    "Solution",
    "METHODS",
    "SOLVERS",
]
