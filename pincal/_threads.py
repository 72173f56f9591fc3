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
from typing import Any

__all__ = ["single_threaded_blas"]

_CONTROLLER: Any = None  # threadpoolctl.ThreadpoolController, made once (it scans the loaded libraries)
_UNAVAILABLE = False


def _controller() -> Any:
    global _CONTROLLER, _UNAVAILABLE
    if _CONTROLLER is None and not _UNAVAILABLE:
        try:
            # The controller sees only the libraries loaded when it is made: load SciPy's
            # LAPACK/BLAS (a separate OpenBLAS from numpy's) first, or it would never be limited.
            import scipy.linalg  # noqa: F401
            from threadpoolctl import ThreadpoolController

            _CONTROLLER = ThreadpoolController()
        except Exception:  # noqa: BLE001 - not installed, or no BLAS found
            _UNAVAILABLE = True
    return _CONTROLLER


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """BLAS limited to ``PINCAL_BLAS_THREADS`` (default 1) threads inside the block."""
    n = int(os.environ.get("PINCAL_BLAS_THREADS", "1") or 1)
    ctl = _controller()
    if ctl is None:  # pragma: no cover - threadpoolctl is a dependency
        yield
        return
    with ctl.limit(limits=n, user_api="blas"):
        yield
