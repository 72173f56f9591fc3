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
``FileSystemError``       5     a file could not be read or written (not found,
                                permission, read-only file system, no space,
                                file too large, not a regular file)
``ResourceError``         6     the machine ran out of memory
========================  ====  ==============================================

Messages say what was wrong, where (file, row, column, leg, parameter) and
what would be valid.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "PincalError",
    "UsageError",
    "InputError",
    "NumericalError",
    "ConvergenceError",
    "SingularityError",
    "SolverError",
    "FileSystemError",
    "MissingFileError",
    "ResourceError",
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

    def naming(self, where: str | None, ids: Sequence[str] = (), advice: str = ""
               ) -> ConvergenceError:
        """This error as the caller who knows its rows tells it: ``where`` (the file the
        rows were read from) first, the ``ids`` of its rows (when ``rows`` index them) and
        ``advice`` (what the user can do) last. Lower layers raise with row numbers only,
        as they read no files."""
        text = str(self)
        names = [str(ids[r - 1]) for r in self.rows if 0 < r <= len(ids)]
        if names and len(names) == len(self.rows):
            text += (f" (pose{'s' if len(names) > 1 else ''} {', '.join(names[:10])}"
                     f"{' ...' if len(names) > 10 else ''})")
        text = f"{where}: {text}" if where else text
        return ConvergenceError(f"{text}; {advice}" if advice else text, rows=self.rows)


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


class FileSystemError(PincalError):
    """A file or folder could not be read or written.

    The message names the path and the cause (``permission denied (EACCES)``,
    ``no space left on device (ENOSPC)``, ...). ``path`` is that path, ``errno``
    the operating system's error number (``None`` when pincal itself refused,
    e.g. to replace a device node).
    """

    exit_code = 5

    def __init__(self, message: str, *, path: str | None = None,
                 errno: int | None = None) -> None:
        super().__init__(message)
        self.path = path
        self.errno = errno

    @classmethod
    def from_os_error(cls, err: OSError, path: object = None, action: str = "write"
                      ) -> FileSystemError:
        """``PATH: cannot ACTION: CAUSE (ENAME)`` for an :class:`OSError`."""
        where = path if path is not None else err.filename
        text = f"cannot {action}: {describe_os_error(err, action)}"
        if where is None:
            return cls(text.replace(f"cannot {action}:", f"cannot {action} a file:", 1),
                       errno=err.errno)
        return cls(f"{where}: {text}", path=str(where), errno=err.errno)


class MissingFileError(FileSystemError, InputError):
    """An input file or folder the user named is not there: exit 5, as every file that
    could not be read (the README's exit codes).

    It takes :class:`InputError`'s arguments (``message``, ``source``: the path) and is one
    too, so code that catches an input error still catches it; ``path`` is the path and
    ``errno`` ``ENOENT``.
    """

    exit_code = 5

    def __init__(self, message: str = "file not found", *, source: str | None = None,
                 row: int | None = None, column: str | None = None) -> None:
        import errno as errno_mod

        InputError.__init__(self, message, source=source, row=row, column=column)
        self.path = source
        self.errno = errno_mod.ENOENT


def describe_os_error(err: OSError, action: str = "write") -> str:
    """The cause of an :class:`OSError` in words with its symbolic name, plus what to do for
    the common ones (``no space left on device (ENOSPC): free space or write elsewhere``)."""
    import errno as errno_mod
    import os

    code = err.errno
    name = errno_mod.errorcode.get(code, "") if code is not None else ""
    text = (os.strerror(code) if code is not None else str(err)) or type(err).__name__
    text = text[:1].lower() + text[1:]
    where = "" if action == "read" else " or write elsewhere"
    hint = {
        "EACCES": f"check the permissions{where}",
        "EPERM": f"check the permissions{where}",
        "EROFS": "write to a writable folder",
        "ENOSPC": "free some space or write elsewhere",
        "EDQUOT": "free some space or write elsewhere",
        "EFBIG": "the file size limit (ulimit -f) is too small for this output",
        "EISDIR": "give a file name, not a folder",
        "ENOTDIR": "a part of the path is a file, not a folder",
        "ENOENT": "check the path",
    }.get(name, "")
    out = f"{text} ({name})" if name else text
    return f"{out}; {hint}" if hint else out


class ResourceError(PincalError, MemoryError):
    """The machine ran out of memory (the message says for how many rows and what to do)."""

    exit_code = 6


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
