"""The exceptions pincal raises.

Every error pincal raises on purpose derives from :class:`PincalError`, so a
caller can catch one class. The subclasses say *what kind* of problem it was,
and the command line maps each kind to its own exit code:

========================  ====  ==============================================
class                     exit  meaning
========================  ====  ==============================================
``UsageError``            2     the command was called wrongly (bad option)
``InputError``            3     a file or value given by the user is invalid
``NumericalError``        4     a computation failed (no convergence, solver)
========================  ====  ==============================================

Messages say what was wrong, where (file, row, column, leg, parameter) and
what would be valid.
"""

from __future__ import annotations

__all__ = [
    "PincalError",
    "UsageError",
    "InputError",
    "NumericalError",
    "ConvergenceError",
    "SingularityError",
    "SolverError",
    "PincalWarning",
    "warn",
]


class PincalError(Exception):
    """Root of every error pincal raises on purpose."""

    exit_code = 1


class UsageError(PincalError):
    """The caller asked for something that is not a valid option."""

    exit_code = 2


class InputError(PincalError, ValueError):
    """A file or value supplied by the user is invalid.

    Parameters
    ----------
    message:
        What is wrong and what would be valid.
    source:
        The file (or other origin) of the value, if known.
    row, column:
        Where in a table the value was found: ``row`` is the 1-based data row
        (the header is not counted), ``column`` the column name.
    """

    exit_code = 3

    def __init__(
        self,
        message: str,
        *,
        source: str | None = None,
        row: int | None = None,
        column: str | None = None,
    ) -> None:
        self.source = source
        self.row = row
        self.column = column
        self.detail = message
        where = []
        if source is not None:
            where.append(str(source))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column!r}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class NumericalError(PincalError, ArithmeticError):
    """A numerical computation could not produce a trustworthy result."""

    exit_code = 4


class ConvergenceError(NumericalError):
    """An iterative solver (forward kinematics, closure) did not converge.

    ``rows`` holds the 1-based indices of the poses or readings that failed.
    """

    def __init__(self, message: str, rows: list[int] | None = None) -> None:
        self.rows = list(rows or [])
        super().__init__(message)


class SingularityError(NumericalError):
    """A configuration is at or too near a singularity of the mechanism."""

    def __init__(
        self, message: str, rows: list[int] | None = None, condition: list[float] | None = None
    ) -> None:
        self.rows = list(rows or [])
        self.condition = list(condition or [])
        super().__init__(message)


class SolverError(NumericalError):
    """An optimisation backend failed or reported a non-optimal status."""

    def __init__(self, message: str, solver: str | None = None, status: str | None = None) -> None:
        self.solver = solver
        self.status = status
        super().__init__(message)


class PincalWarning(UserWarning):
    """A result is usable but the user should know something about it."""


def warn(message: str, category: type[Warning] = PincalWarning) -> None:
    """Warn, naming the user's call site: the first frame outside the pincal package
    (so a warning raised deep inside a calibration points at the user's line, not at
    a line of pincal)."""
    import sys
    import warnings

    frame = sys._getframe(1)  # warn()'s caller: stacklevel 2 for warnings.warn
    level = 2
    while frame is not None and frame.f_globals.get("__name__", "").split(".")[0] == "pincal":
        frame = frame.f_back
        level += 1
    warnings.warn(message, category, stacklevel=level)
