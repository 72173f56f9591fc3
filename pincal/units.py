"""Units at the edges, SI inside.

Everything inside pincal is metres and radians. Files carry their units
explicitly: a geometry file has a ``units:`` block, a CSV column carries its
unit as a suffix (``x_mm``, ``roll_deg``). This module converts between the
two and lists the valid choices when something else is given.
"""

from __future__ import annotations

import math

from pincal.exceptions import InputError

__all__ = [
    "LENGTH_UNITS",
    "ANGLE_UNITS",
    "length_factor",
    "angle_factor",
    "unit_factor",
    "unit_kind",
    "to_si",
    "from_si",
]

#: Length units and their size in metres.
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
#: Angle units and their size in radians.
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3}


# Units whose size is 1/N of the SI unit convert by dividing by N, which is
# correctly rounded (3091.2 mm -> 3.0912 m exactly as typed), unlike
# multiplying by the inexact 1e-3.
_PER_SI = {"m": 1.0, "mm": 1000.0, "um": 1e6, "rad": 1.0, "mrad": 1000.0}


def to_si(value, unit: str):  # noqa: ANN001, ANN201 - floats or arrays
    """Convert ``value`` in ``unit`` (length or angle) to SI (m, rad)."""
    if unit in _PER_SI:
        return value / _PER_SI[unit]
    if unit in ANGLE_UNITS:
        return value * ANGLE_UNITS[unit]
    if unit in LENGTH_UNITS:
        return value * LENGTH_UNITS[unit]
    raise InputError(
        f"unknown unit {unit!r}; valid: {', '.join(list(LENGTH_UNITS) + list(ANGLE_UNITS))}"
    )


def from_si(value, unit: str):  # noqa: ANN001, ANN201
    """Convert ``value`` in SI (m, rad) to ``unit``."""
    if unit in _PER_SI:
        return value * _PER_SI[unit]
    if unit == "deg":
        return value * (180.0 / math.pi)
    if unit in ANGLE_UNITS:
        return value / ANGLE_UNITS[unit]
    if unit in LENGTH_UNITS:
        return value / LENGTH_UNITS[unit]
    raise InputError(
        f"unknown unit {unit!r}; valid: {', '.join(list(LENGTH_UNITS) + list(ANGLE_UNITS))}"
    )


def length_factor(unit: str, *, where: str = "length unit") -> float:
    """Metres per ``unit``; raises :class:`InputError` naming the valid units."""
    try:
        return LENGTH_UNITS[unit]
    except (KeyError, TypeError):
        raise InputError(
            f"{where}: unknown length unit {unit!r}; valid: {', '.join(LENGTH_UNITS)}"
        ) from None


def angle_factor(unit: str, *, where: str = "angle unit") -> float:
    """Radians per ``unit``; raises :class:`InputError` naming the valid units."""
    try:
        return ANGLE_UNITS[unit]
    except (KeyError, TypeError):
        raise InputError(
            f"{where}: unknown angle unit {unit!r}; valid: {', '.join(ANGLE_UNITS)}"
        ) from None


def unit_kind(unit: str) -> str | None:
    """``"length"``, ``"angle"`` or ``None`` for an unknown unit."""
    if unit in LENGTH_UNITS:
        return "length"
    if unit in ANGLE_UNITS:
        return "angle"
    return None


def unit_factor(unit: str, kind: str, *, where: str = "unit") -> float:
    """SI size of ``unit`` for a quantity of ``kind`` (``"length"`` or ``"angle"``)."""
    if kind == "length":
        return length_factor(unit, where=where)
    if kind == "angle":
        return angle_factor(unit, where=where)
    raise ValueError(f"unknown quantity kind {kind!r}")
