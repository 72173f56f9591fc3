"""Measured poses with the actuator readings at which they were taken."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError

__all__ = ["Measurements", "FULL_POSE", "POSITION_ONLY"]

Array = NDArray[np.float64]
FULL_POSE = (True,) * 6
POSITION_ONLY = (True, True, True, False, False, False)


@dataclass(frozen=True, eq=False)
class Measurements:
    """One row per measured pose.

    Attributes
    ----------
    readings:
        (N, k) actuator readings [m] (or the actuator's own unit when the
        geometry declares one).
    poses:
        (N, 6) measured poses ``[x, y, z, roll, pitch, yaw]`` [m, rad]; for
        position-only data the orientation columns are zeros and unused.
    components:
        Which pose components were measured (6 booleans).
    ids:
        Row labels (an ``id`` column, or ``row 1``, ``row 2``, ...).
    source:
        Where the data came from (a file name), for messages.
    passthrough:
        Extra columns of the file, copied to outputs.
    units:
        Units the file used (``position``, ``orientation``, ``readings``).
    checksum:
        SHA-256 of the file the measurements were read from, or ``None``.
    """

    readings: Array
    poses: Array
    components: tuple[bool, ...] = FULL_POSE
    ids: tuple[str, ...] = ()
    source: str = "<measurements>"
    passthrough: dict[str, list[str]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    checksum: str | None = None

    def __post_init__(self) -> None:
        r = np.array(self.readings, dtype=float)
        p = np.array(self.poses, dtype=float)
        if r.ndim != 2 or p.ndim != 2 or p.shape[1] != 6 or r.shape[0] != p.shape[0]:
            raise InputError(f"readings {r.shape} and poses {p.shape} do not pair up row by row",
                             source=self.source)
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(p))):
            raise InputError("measurements contain NaN or infinite values", source=self.source)
        if len(self.components) != 6 or not any(self.components[:3]):
            raise InputError("components: expected 6 flags with at least one position component")
        r.flags.writeable = False
        p.flags.writeable = False
        object.__setattr__(self, "readings", r)
        object.__setattr__(self, "poses", p)
        ids = tuple(self.ids) if self.ids else tuple(f"row {i + 1}" for i in range(r.shape[0]))
        if len(ids) != r.shape[0]:
            raise InputError("ids: one label per row expected", source=self.source)
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "components", tuple(bool(c) for c in self.components))

    def __len__(self) -> int:
        return self.readings.shape[0]

    @property
    def mask(self) -> NDArray[np.bool_]:
        return np.array(self.components)

    @property
    def position_only(self) -> bool:
        return self.components == POSITION_ONLY

    def subset(self, rows: Sequence[int] | NDArray[np.int64] | NDArray[np.bool_]) -> Measurements:
        """The measurements of the given rows (indices or a boolean mask)."""
        idx = np.arange(len(self))[np.asarray(rows)]
        return Measurements(
            readings=self.readings[idx],
            poses=self.poses[idx],
            components=self.components,
            ids=tuple(self.ids[i] for i in idx),
            source=self.source,
            passthrough={k: [v[i] for i in idx] for k, v in self.passthrough.items()},
            units=dict(self.units),
            checksum=self.checksum,
        )
