"""What a pose set can identify: rank, singular values, base parameters, and
the combinations it cannot separate.

The Jacobian's columns are first scaled to unit norm, so that parameters of
different units (m, rad, gains) and sizes compare fairly. Then:

* the singular values of the scaled Jacobian give the numerical rank
  (values above ``rcond`` times the largest) and the condition number;
* QR with column pivoting picks, greedily, the ``rank`` columns that are best
  conditioned together: the *identifiable* (base) parameter set;
* every other parameter is *dropped*: its column is (numerically) a
  combination of the base columns, ``J_j ≈ Σ_k β_kj J_k``, so its effect is
  absorbed by the base parameters. pincal reports these relations in the
  parameters' own units ("b1_z absorbs 1.000 × a1_z") and the null-space
  directions of the full Jacobian as named combinations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

__all__ = ["Identifiability", "analyse_identifiability", "DEFAULT_RCOND"]

Array = NDArray[np.float64]
#: Singular values below this fraction of the largest count as zero.
DEFAULT_RCOND = 1e-7
#: Columns whose norm is below this fraction of the largest column's have no effect.
ZERO_COLUMN = 1e-10


def _format_combo(coefs: dict[str, float], digits: int = 4) -> str:
    parts = []
    for name, c in coefs.items():
        sign = "-" if c < 0 else "+"
        parts.append(f"{sign} {abs(c):.{digits}g}·{name}")
    text = " ".join(parts)
    return text[2:] if text.startswith("+ ") else text


@dataclass
class Identifiability:
    """Identifiability of a model's parameters from a pose set."""

    parameter_names: list[str]
    parameter_units: list[str]
    singular_values: Array
    rank: int
    condition_number: float
    condition_identifiable: float
    identifiable_index: NDArray[np.int64]
    dropped_index: NDArray[np.int64]
    relations: dict[str, dict[str, float]] = field(default_factory=dict)
    null_directions: list[dict[str, float]] = field(default_factory=list)
    rcond: float = DEFAULT_RCOND

    @property
    def identifiable(self) -> list[str]:
        return [self.parameter_names[i] for i in self.identifiable_index]

    @property
    def dropped(self) -> list[str]:
        return [self.parameter_names[i] for i in self.dropped_index]

    @property
    def n_params(self) -> int:
        return len(self.parameter_names)

    @property
    def full_rank(self) -> bool:
        return self.rank == self.n_params

    def relation_text(self, name: str) -> str:
        """``"a1_z is absorbed by: +1·b1_z - 0.5·l0_1"``."""
        combo = self.relations.get(name, {})
        if not combo:
            return f"{name} has no effect on the measured poses"
        return f"{name} is absorbed by: {_format_combo(combo)}"

    def null_direction_texts(self, limit: int = 10) -> list[str]:
        return [_format_combo(d) for d in self.null_directions[:limit]]

    def summary(self) -> str:
        lines = [
            f"rank {self.rank} of {self.n_params} parameters; condition number "
            f"{self.condition_number:.3g} (all), {self.condition_identifiable:.3g} (identifiable set)"
        ]
        if self.dropped:
            lines.append(f"unidentifiable, fixed at nominal: {', '.join(self.dropped)}")
            for name in self.dropped[:12]:
                lines.append("  " + self.relation_text(name))
            if len(self.dropped) > 12:
                lines.append(f"  ... and {len(self.dropped) - 12} more (see calibration.json)")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "rank": self.rank,
            "n_parameters": self.n_params,
            # JSON has no infinity: a rank-deficient Jacobian's condition number is null.
            "condition_number": _finite(self.condition_number),
            "condition_number_identifiable": _finite(self.condition_identifiable),
            "rcond": self.rcond,
            "singular_values_scaled": self.singular_values.tolist(),
            "identifiable": self.identifiable,
            "dropped": self.dropped,
            "relations": {k: v for k, v in self.relations.items()},
            "relation_texts": [self.relation_text(n) for n in self.dropped],
            "null_directions": self.null_directions,
        }

    @classmethod
    def from_dict(cls, d: dict, parameter_names: list[str], parameter_units: list[str]) -> Identifiability:
        """The analysis of :meth:`to_dict`'s mapping, for the parameters it was made for."""
        where = {n: k for k, n in enumerate(parameter_names)}
        return cls(
            parameter_names=list(parameter_names),
            parameter_units=list(parameter_units),
            singular_values=np.array(d["singular_values_scaled"], dtype=float),
            rank=int(d["rank"]),
            condition_number=_infinite_if_none(d["condition_number"]),
            condition_identifiable=_infinite_if_none(d["condition_number_identifiable"]),
            identifiable_index=np.array([where[n] for n in d["identifiable"]], dtype=np.int64),
            dropped_index=np.array([where[n] for n in d["dropped"]], dtype=np.int64),
            relations={k: dict(v) for k, v in d.get("relations", {}).items()},
            null_directions=[dict(v) for v in d.get("null_directions", [])],
            rcond=float(d.get("rcond", DEFAULT_RCOND)),
        )


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def _infinite_if_none(v: float | None) -> float:
    return float("inf") if v is None else float(v)


def _pivot_columns(As: Array, rank: int, tol: float, prefer: NDArray[np.bool_] | None) -> NDArray[np.int64]:
    """``rank`` well-conditioned columns by QR with column pivoting (preferred ones first;
    ``prefer`` may also be priority levels, higher first)."""
    if rank == 0:
        return np.zeros(0, dtype=np.int64)
    if prefer is not None and np.asarray(prefer).dtype != bool:
        levels = np.unique(np.asarray(prefer, dtype=float))[::-1]
        if len(levels) > 2:
            return _pivot_levels(As, rank, tol, np.asarray(prefer, dtype=float), levels)
        prefer = np.asarray(prefer, dtype=float) == levels[0]
    if prefer is None or not np.any(prefer) or np.all(prefer):
        _, _, piv = scipy.linalg.qr(As, mode="economic", pivoting=True)
        return np.sort(piv[:rank])
    pref = np.nonzero(prefer)[0]
    rest = np.nonzero(~np.asarray(prefer))[0]
    sv1 = np.linalg.svd(As[:, pref], compute_uv=False)
    r1 = min(int(np.sum(sv1 > tol)), rank)
    Q, _, p1 = scipy.linalg.qr(As[:, pref], mode="economic", pivoting=True)
    base1 = pref[p1[:r1]]
    Q1 = Q[:, :r1]
    if r1 == rank:
        return np.sort(base1)
    proj = As[:, rest] - Q1 @ (Q1.T @ As[:, rest])
    _, _, p2 = scipy.linalg.qr(proj, mode="economic", pivoting=True)
    base2 = rest[p2[: rank - r1]]
    return np.sort(np.concatenate([base1, base2])).astype(np.int64)


def _pivot_levels(As: Array, rank: int, tol: float, priority: Array, levels: Array
                  ) -> NDArray[np.int64]:
    """:func:`_pivot_columns` over several priority levels: each level's columns, with the
    span of those already chosen projected out, add what they can to the base set."""
    chosen: list[int] = []
    Q = np.zeros((As.shape[0], 0))
    for level in levels:
        cols = np.nonzero(priority == level)[0]
        if not cols.size:
            continue
        B = As[:, cols] - Q @ (Q.T @ As[:, cols])
        sv = np.linalg.svd(B, compute_uv=False)
        r = min(int(np.sum(sv > tol)), rank - len(chosen))
        if r <= 0:
            continue
        _, _, piv = scipy.linalg.qr(B, mode="economic", pivoting=True)
        chosen += [int(c) for c in cols[piv[:r]]]
        Q, _ = np.linalg.qr(As[:, chosen])
        if len(chosen) == rank:
            break
    return np.sort(np.array(chosen, dtype=np.int64))


def analyse_identifiability(
    A: Array,
    parameter_names: list[str],
    parameter_units: list[str] | None = None,
    *,
    rcond: float = DEFAULT_RCOND,
    keep_terms: float = 1e-6,
    max_terms: int = 8,
    prefer: NDArray[np.bool_] | NDArray[np.float64] | None = None,
) -> Identifiability:
    """Analyse the (weighted) identification Jacobian ``A`` (m x P).

    ``prefer`` flags columns to pick first for the identifiable set (e.g. the
    parameters that have a geometric meaning); the others only complete the
    rank.
    """
    A = np.asarray(A, dtype=float)
    m, P = A.shape
    units = list(parameter_units or ["?"] * P)
    col = np.linalg.norm(A, axis=0)
    # A column this much smaller than the largest is rounding (an exact redundancy solved
    # through a factorisation leaves ~1e-16 of the others); scaled to unit norm it would
    # look like an independent, perfectly identifiable direction and take absurd steps.
    zero_cols = col <= ZERO_COLUMN * (float(col.max()) if col.size else 0.0)
    safe = np.where(zero_cols, 1.0, col)
    As = A / safe
    As[:, zero_cols] = 0.0
    sv = np.linalg.svd(As, compute_uv=False) if m and P else np.zeros(0)
    smax = float(sv[0]) if sv.size else 0.0
    rank = int(np.sum(sv > rcond * smax)) if smax > 0 else 0
    # A rank-deficient Jacobian has an infinite condition number, whatever rounding leaves.
    cond = float(smax / sv[-1]) if rank == P and P else float("inf")

    base = _pivot_columns(As, rank, rcond * smax, prefer)
    dropped = np.setdiff1d(np.arange(P), base)
    if rank:
        sb = np.linalg.svd(As[:, base], compute_uv=False)
        cond_base = float(sb[0] / sb[-1]) if sb[-1] > 0 else float("inf")
    else:
        cond_base = float("inf")

    names = list(parameter_names)
    relations: dict[str, dict[str, float]] = {}
    if dropped.size and rank:
        beta, *_ = np.linalg.lstsq(As[:, base], As[:, dropped], rcond=None)
        for jj, j in enumerate(dropped):
            # In physical units: a change d of p_j is absorbed by Δp_k = beta_kj * col_j / col_k * d.
            coef = beta[:, jj] * safe[j] / safe[base]
            order = np.argsort(-np.abs(beta[:, jj]))
            combo = {}
            for k in order[:max_terms]:
                if abs(beta[k, jj]) > keep_terms:
                    combo[names[base[k]]] = float(coef[k])
            relations[names[j]] = combo
    elif dropped.size:
        relations = {names[j]: {} for j in dropped}

    null_dirs: list[dict[str, float]] = []
    if rank < P:
        _, _, Vt = np.linalg.svd(As, full_matrices=m < P)
        for v in Vt[rank:]:
            v = v / np.max(np.abs(v))
            order = np.argsort(-np.abs(v))
            null_dirs.append({names[k]: float(v[k]) for k in order[:max_terms] if abs(v[k]) > 1e-3})

    return Identifiability(
        parameter_names=names,
        parameter_units=units,
        singular_values=sv,
        rank=rank,
        condition_number=cond,
        condition_identifiable=cond_base,
        identifiable_index=base,
        dropped_index=dropped,
        relations=relations,
        null_directions=null_dirs,
        rcond=rcond,
    )
