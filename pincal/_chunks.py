"""Per-pose work in blocks of rows, so that memory does not grow with the row count.

A batched computation on N poses often builds temporaries many times the size of
its input (Jacobians along a path: 16 x 36 numbers per pose). :func:`map_rows`
runs such a function on blocks of :data:`CHUNK_ROWS` rows and writes the results
into arrays allocated once: the peak is the inputs, the outputs and one block's
temporaries, whatever N.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

__all__ = ["CHUNK_ROWS", "row_blocks", "map_rows"]

#: Rows per block: large enough that numpy's per-call overhead is negligible, small
#: enough that a block's temporaries stay in the tens of megabytes.
CHUNK_ROWS = 16384


def row_blocks(n: int, size: int | None = None) -> Iterator[slice]:
    """Slices ``[lo, hi)`` covering ``range(n)`` in blocks of ``size`` rows (default
    :data:`CHUNK_ROWS`, read at call time)."""
    size = max(int(CHUNK_ROWS if size is None else size), 1)
    for lo in range(0, n, size):
        yield slice(lo, min(n, lo + size))


def map_rows(fn: Callable[..., Any], *arrays: Any, size: int | None = None) -> Any:
    """``fn(*blocks)`` over row blocks of ``arrays`` (equal first dimension), results
    stacked along the first axis. ``fn`` returns an array or a tuple of arrays, each with
    one row per input row; with a single block, ``fn``'s own result is returned."""
    n = len(arrays[0])
    size = max(int(CHUNK_ROWS if size is None else size), 1)
    if n <= size:
        return fn(*arrays)
    out: Any = None
    is_tuple = False
    for s in row_blocks(n, size):
        res = fn(*(a[s] for a in arrays))
        is_tuple = isinstance(res, tuple)
        parts = res if is_tuple else (res,)
        if out is None:
            out = [np.empty((n,) + np.shape(p)[1:], dtype=np.asarray(p).dtype) for p in parts]
        for o, p in zip(out, parts):
            o[s] = p
    return tuple(out) if is_tuple else out[0]
