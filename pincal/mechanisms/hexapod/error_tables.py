"""Geometric error sets of a hexapod: the paper's Tables 2-5 and random draws.

An error set gives, per leg, the platform joint error ``δa_i`` (platform
frame), the base joint error ``δb_i`` (base frame) and a *leg vector* error
``δl_i`` (3-vector, base frame), as the paper's tables do. The real robot
with these errors ("actual" geometry) has ``a_i + δa_i``, ``b_i + δb_i`` and
``l0_i + u_i . δl_i`` with ``u_i`` the nominal home leg direction: only the
component of ``δl_i`` along the leg changes its length; the perpendicular
part would only tilt the leg, which the passive joints undo.

For the paper's 60-parameter model the same set maps to ``δl_i = u_i . δl_i``
and ``δu_i = u_i x δl_i / l_i`` (the rotation that tilts the home leg vector
by the perpendicular part), so both models can be fed the tables.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError
from pincal.io.tables import ColumnGroup, read_table, write_table
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.units import from_si

__all__ = [
    "ErrorSet",
    "PAPER_TABLES",
    "load_error_set",
    "read_error_set",
    "write_error_set",
    "random_error_set",
]

Array = NDArray[np.float64]
PAPER_TABLES = {
    "table2": "Table 2: assumed errors for model verification (Section 5.1)",
    "table3": "Table 3: error set I, sigma 0.01 mm (Section 5.2)",
    "table4": "Table 4: error set II, sigma 0.1 mm",
    "table5": "Table 5: error set III, sigma 1 mm",
}
_DA = ColumnGroup("da", ("da_x", "da_y", "da_z"), "length")
_DB = ColumnGroup("db", ("db_x", "db_y", "db_z"), "length")
_DL = ColumnGroup("dl", ("dl_x", "dl_y", "dl_z"), "length")


@dataclass(frozen=True, eq=False)
class ErrorSet:
    """Per-leg errors ``δa`` (6, 3), ``δb`` (6, 3), ``δl`` (6, 3) [m]."""

    name: str
    delta_a: Array
    delta_b: Array
    delta_l: Array

    def actual(self, nominal: HexapodGeometry) -> HexapodGeometry:
        """The geometry of the robot that has these errors."""
        u = nominal.home_leg_directions()
        dl0 = np.einsum("ij,ij->i", u, self.delta_l)
        return nominal.perturbed(self.delta_a, self.delta_b, dl0,
                                 name=f"{nominal.name}+{self.name}")

    def physical_delta(self, nominal: HexapodGeometry) -> Array:
        """The 42-vector of the ``physical`` model (per leg l0, a, b)."""
        u = nominal.home_leg_directions()
        dl0 = np.einsum("ij,ij->i", u, self.delta_l)
        return np.concatenate([dl0[:, None], self.delta_a, self.delta_b], axis=1).reshape(-1)

    def seed60_delta(self, nominal: HexapodGeometry) -> Array:
        """The 60-vector of the paper's model (per leg δl, δu, δa, δb), see module docstring."""
        v = nominal.home_leg_vectors()
        lengths = np.linalg.norm(v, axis=1)
        u = v / lengths[:, None]
        dl = np.einsum("ij,ij->i", u, self.delta_l)
        du = np.cross(u, self.delta_l) / lengths[:, None]
        return np.concatenate([dl[:, None], du, self.delta_a, self.delta_b], axis=1).reshape(-1)

    def rms(self) -> float:
        return float(np.sqrt(np.mean(np.concatenate([self.delta_a, self.delta_b, self.delta_l]) ** 2)))


def read_error_set(path: str | os.PathLike[str], name: str | None = None) -> ErrorSet:
    """Read an error-set CSV (columns ``leg, da_x_mm … dl_z_mm``)."""
    t = read_table(path, required=[_DA, _DB, _DL])
    if t.n_rows != N_LEGS:
        raise InputError(f"expected {N_LEGS} rows (one per leg), got {t.n_rows}", source=str(path))
    return ErrorSet(name or Path(path).stem, t.values["da"], t.values["db"], t.values["dl"])


def load_error_set(name: str) -> ErrorSet:
    """One of the paper's tables by name (``table2`` … ``table5``) or a CSV path."""
    if name in PAPER_TABLES:
        p = resources.files("pincal.presets") / "errors" / f"{name}.csv"
        return read_error_set(Path(str(p)), name)
    p = Path(name)
    if not p.exists():
        raise InputError(f"no error set {name!r}; paper tables: {', '.join(PAPER_TABLES)}, "
                         "or give a CSV path")
    return read_error_set(p)


def write_error_set(path: str | os.PathLike[str], errors: ErrorSet, unit: str = "mm",
                    force: bool = True) -> Path:
    cols: list = [("leg", [str(i + 1) for i in range(N_LEGS)])]
    for prefix, arr in (("da", errors.delta_a), ("db", errors.delta_b), ("dl", errors.delta_l)):
        cols += [(f"{prefix}_{c}_{unit}", from_si(arr[:, k], unit)) for k, c in enumerate("xyz")]
    return write_table(path, cols, force=force, comments=(f"error set {errors.name}",))


def random_error_set(sigma: float, rng: np.random.Generator, name: str | None = None) -> ErrorSet:
    """Errors drawn from N(0, sigma²) for every component [m], as the paper's Tables 3-5."""
    d = rng.normal(0.0, sigma, size=(3, N_LEGS, 3))
    return ErrorSet(name or f"random-sigma{sigma * 1e3:g}mm", d[0], d[1], d[2])
