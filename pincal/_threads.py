"""Single-threaded BLAS for pincal's small dense linear algebra.

pincal's matrices are small (hundreds of rows, tens of columns). Multi-threaded
BLAS gains nothing on them, and when the machine is busy its spinning threads
slow each call down by an order of magnitude (seen: a 480 x 60 SVD taking 50 ms
instead of 2 ms on a loaded 2-core machine). Results are also reproducible bit
for bit only with a fixed thread count. Identification and design therefore run
inside :func:`single_threaded_blas`; set ``PINCAL_BLAS_THREADS`` to override.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

__all__ = ["single_threaded_blas"]


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    n = int(os.environ.get("PINCAL_BLAS_THREADS", "1") or 1)
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        yield
        return
    with threadpool_limits(limits=n, user_api="blas"):
        yield
