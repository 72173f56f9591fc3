"""A linearised identification problem as an ``.npz`` file (numpy arrays, no pickles)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pincal.exceptions import InputError
from pincal.identify.problem import LinearProblem
from pincal.io.atomic import atomic_open

__all__ = ["save_problem", "load_problem"]

_KEYS = ("A", "b", "row_pose", "row_component", "weights", "parameter_names", "parameter_units")


def save_problem(path: str | os.PathLike[str], problem: LinearProblem) -> Path:
    """Write ``problem`` to ``path`` (compressed ``.npz``), atomically."""
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, A=problem.A, b=problem.b, row_pose=problem.row_pose,
                            row_component=problem.row_component, weights=problem.weights,
                            parameter_names=np.array(problem.parameter_names),
                            parameter_units=np.array(problem.parameter_units))
    return Path(path)


def load_problem(path: str | os.PathLike[str]) -> LinearProblem:
    """Read a problem written by :func:`save_problem`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in _KEYS if k not in z.files]
            if missing:
                raise InputError(f"not a pincal problem file: missing {', '.join(missing)}",
                                 source=str(path))
            return LinearProblem(z["A"], z["b"], z["row_pose"], z["row_component"], z["weights"],
                                 [str(s) for s in z["parameter_names"]],
                                 [str(s) for s in z["parameter_units"]])
    except (OSError, ValueError) as err:
        raise InputError(f"cannot read the problem file: {err}", source=str(path)) from None
