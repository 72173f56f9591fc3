"""Measured poses with the actuator readings at which they were taken."""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError

__all__ = ["Measurements", "FULL_POSE", "POSITION_ONLY", "combine_sessions", "session_names_for"]

Array = NDArray[np.float64]
FULL_POSE = (True,) * 6
POSITION_ONLY = (True, True, True, False, False, False)
_SESSION = re.compile(r"[A-Za-z0-9_.\-]{0,40}")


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
    sessions:
        Each row's measurement session (a ``session`` column, or the file a row came
        from when several are given): the instrument may have been moved between
        sessions, so each has its own instrument frame. ``""`` for all rows when there is
        only one.
    """

    readings: Array
    poses: Array
    components: tuple[bool, ...] = FULL_POSE
    ids: tuple[str, ...] = ()
    source: str = "<measurements>"
    passthrough: dict[str, list[str]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    checksum: str | None = None
    sessions: tuple[str, ...] = ()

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
        sessions = tuple(str(x) for x in self.sessions) if self.sessions else ("",) * r.shape[0]
        if len(sessions) != r.shape[0]:
            raise InputError("sessions: one label per row expected", source=self.source)
        bad = sorted({x for x in sessions if not _SESSION.fullmatch(x)})
        if bad:
            raise InputError(f"session names {bad[:3]}: use letters, digits, '_', '-' and '.' "
                             "(at most 40 characters)", source=self.source)
        object.__setattr__(self, "sessions", sessions)
        if len(set(ids)) < len(ids):
            object.__setattr__(self, "ids", _unique_ids(ids, sessions, self.source))

    def __len__(self) -> int:
        return self.readings.shape[0]

    @property
    def mask(self) -> NDArray[np.bool_]:
        return np.array(self.components)

    @property
    def position_only(self) -> bool:
        return self.components == POSITION_ONLY

    @property
    def session_names(self) -> tuple[str, ...]:
        """The sessions in order of first appearance."""
        return tuple(dict.fromkeys(self.sessions))

    @property
    def session_index(self) -> NDArray[np.int64]:
        """Each row's session as an index into :attr:`session_names`."""
        where = {name: k for k, name in enumerate(self.session_names)}
        return np.array([where[x] for x in self.sessions], dtype=np.int64)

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
            sessions=tuple(self.sessions[i] for i in idx),
        )


def session_names_for(labels: Iterable[str]) -> list[str]:
    """Valid, distinct session names made from free text (file names): characters other
    than letters, digits, ``_ - .`` become ``_``, at most 40 characters; repeated ones
    are numbered (``1-day``, ``2-day``)."""
    names = [re.sub(r"[^A-Za-z0-9_.\-]+", "_", str(x)).strip("_")[:40] or "session"
             for x in labels]
    if len(set(names)) < len(names):
        names = [f"{k + 1}-{n}"[:40] for k, n in enumerate(names)]
    return names


def _unique_ids(ids: tuple[str, ...], sessions: tuple[str, ...], source: str) -> tuple[str, ...]:
    """Ids repeated across sessions get the session in front (``mon/P001``); an id
    repeated within a session is an error (rows are found by their id: the fit set, the
    outliers, a certificate's poses)."""
    first: dict[tuple[str, str], int] = {}
    for k, key in enumerate(zip(sessions, ids)):
        if key in first:
            where = f" in session {key[0]!r}" if key[0] else ""
            raise InputError(
                f"id {key[1]!r} is repeated{where} (rows {first[key] + 1} and {k + 1}): every "
                "measurement needs its own id -- give a repeated measurement of a pose its "
                "own (P001a, P001b), or leave the id column out", source=source)
        first[key] = k
    return tuple(f"{s}/{i}" for s, i in zip(sessions, ids))


def combine_sessions(parts: Sequence[Measurements], names: Sequence[str]) -> Measurements:
    """Measurements of several files as one set, each file a session (named ``names``)
    unless its rows carry their own ``session`` labels. Ids repeated across files get
    the session name in front (``day1/P001``)."""
    if not parts:
        raise InputError("no measurements given")
    if len({m.components for m in parts}) > 1:
        raise InputError("the measurement files mix full poses and positions only: "
                         + ", ".join(f"{m.source} ({'position only' if m.position_only else 'full poses'})"
                                     for m in parts))
    if len({m.readings.shape[1] for m in parts}) > 1:
        raise InputError("the measurement files have different numbers of reading columns")
    sessions: list[str] = []
    for m, name in zip(parts, names):
        own = m.session_names != ("",)
        sessions += list(m.sessions) if own else [name] * len(m)
    all_ids = [i for m in parts for i in m.ids]
    if len(set(all_ids)) < len(all_ids):
        all_ids = [f"{s}/{i}" for s, i in zip(sessions, all_ids)]
    keys = sorted(set().union(*(m.passthrough for m in parts)))
    return Measurements(
        readings=np.vstack([m.readings for m in parts]),
        poses=np.vstack([m.poses for m in parts]),
        components=parts[0].components,
        ids=tuple(all_ids),
        source=" + ".join(m.source for m in parts),
        passthrough={k: [v for m in parts for v in m.passthrough.get(k, [""] * len(m))]
                     for k in keys if k not in ("id", "session")},  # now ids and sessions
        units=dict(parts[0].units),
        checksum=parts[0].checksum if len(parts) == 1 else None,
        sessions=tuple(sessions),
    )
