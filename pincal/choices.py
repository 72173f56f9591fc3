"""The named choices pincal's functions and commands accept, in one light module.

The command line builds its help from these without importing the numerics;
the library modules that implement each choice import them from here.
"""

from __future__ import annotations

__all__ = [
    "METHODS", "SOLVERS", "STRATEGIES", "MODELS", "FRAME_CHOICES", "RESIDUALS", "OUTLIER_MODES",
    "DESIGNS", "CRITERIA", "SIMULATED_INSTRUMENTS", "CERTIFIED_INSTRUMENTS",
    "NOISE_DISTRIBUTIONS", "EXPORTS", "DEFAULT_MAX_CONDITION", "PAPER_ERROR_TABLES",
    "STUDY_EVALUATIONS", "STUDY_POSE_DESIGNS",
]

#: Fit criteria: minimax (the paper's LP), least absolute deviations, least squares.
METHODS = ("linf", "l1", "ls")
#: LP backends for ``linf`` and ``l1`` (least squares uses LAPACK).
SOLVERS = ("proxsuite", "highs")
#: How L-infinity steps are solved: row exchange when it pays (auto), one full LP, always exchange.
STRATEGIES = ("auto", "full", "exchange")
#: Error models of the hexapod.
MODELS = ("physical", "seed60", "placement")
#: Measurement frames a calibration can identify.
FRAME_CHOICES = ("instrument", "target")
#: Residual spaces: measured pose vs forward kinematics, or leg lengths from measured poses.
RESIDUALS = ("pose", "leg")
#: What happens to gross errors: detected and named, also excluded, or not looked for.
OUTLIER_MODES = ("detect", "exclude", "off")
#: Measurement pose designs and their criteria.
DESIGNS = ("random", "factorial", "coordinate-exchange")
CRITERIA = ("d", "cond", "bound")
#: Instruments pincal can simulate, and those its certificates model.
SIMULATED_INSTRUMENTS = ("points", "position", "distances", "pose")
CERTIFIED_INSTRUMENTS = ("points", "pose", "position")
NOISE_DISTRIBUTIONS = ("gaussian", "uniform")
#: What ``pincal export`` writes.
EXPORTS = ("urdf", "control", "ros2", "python", "c_header")
#: Poses whose scaled leg-Jacobian condition number exceeds this are not used for
#: measurements or certified (a margin from singularities).
DEFAULT_MAX_CONDITION = 50.0
#: The paper's error tables (Table 2: model verification; 3-5: error sets I-III).
PAPER_ERROR_TABLES = ("table2", "table3", "table4", "table5")
#: How a study evaluates "after": on the true robot driven by the calibrated geometry
#: (robot), with the linear error model and the identified parameters as the paper's
#: Section 5.2 (paper), or on the true robot commanded with the linear model's pose
#: correction (linear).
STUDY_EVALUATIONS = ("robot", "paper", "linear")
#: Whose pose sets a study uses: pincal's (D-optimal for the physical model) or the
#: paper's rule (condition number of the paper's error Jacobian, eq. 23).
STUDY_POSE_DESIGNS = ("pincal", "paper")
