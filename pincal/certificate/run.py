"""Both certificates of a certification problem, BLAS single-threaded."""

from __future__ import annotations

import time

from pincal.certificate.guaranteed import certify_guaranteed
from pincal.certificate.instrument_errors import InstrumentModel
from pincal.certificate.problem import CertificationProblem, SearchOptions
from pincal.certificate.results import Certificate
from pincal.certificate.statistical import certify_statistical

__all__ = ["certify_problem"]


def certify_problem(problem: CertificationProblem, instrument: InstrumentModel, *,
            bound: float | None = None, confidence: float | None = 0.95,
            sigma: float | None = None, options: SearchOptions | None = None) -> Certificate:
    """Both certificates (the guaranteed one only when an instrument ``bound`` [m] is given,
    the statistical one unless ``confidence`` is None). BLAS runs single-threaded: the LPs
    are small, and threaded BLAS on busy cores is many times slower."""
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    with threadpool_limits(limits=1):
        g = s = None
        if bound is not None:
            g = certify_guaranteed(problem, instrument, bound, options)
            timings["guaranteed"] = time.perf_counter() - t0
        if confidence is not None:
            t1 = time.perf_counter()
            s = certify_statistical(problem, instrument, confidence=confidence, sigma=sigma,
                                    options=options)
            timings["statistical"] = time.perf_counter() - t1
    timings["total"] = time.perf_counter() - t0
    return Certificate(g, s, timings)
