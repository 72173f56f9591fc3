"""Accuracy certificates: how large the calibrated robot's pose error can be anywhere.

Two certificates bound the pose error of the *calibrated* robot (the controller
uses the calibrated model; the robot has its true, unknown geometry) over the
whole workspace, for position and for orientation:

**Guaranteed** (set membership, bounded instrument error)
    Every measured coordinate has an error of at most ``ε`` (a datasheet
    value). Linearised at the calibrated parameters, the true parameter
    deviation ``z = δp_true − δp̂`` lies in the polytope

        P = {z : |b_i − A_i z| ≤ ε_i  for every residual row i}

    (``A``, ``b`` the weighted identification Jacobian and residuals at the
    calibrated parameters; ``ε_i`` each row's bound, see
    :class:`InstrumentModel`). The first-order pose error at a commanded pose
    ``q`` is ``J_q z``, so each error component is bounded by the support
    function ``max_{z∈P} |c^T z|`` with ``c`` a row of ``J_q``: one linear
    program per component and sign. Every value pincal reports is an *upper*
    bound backed by a dual certificate (a basis whose parallelotope contains
    ``P``), so rounding inside the LP solver cannot make it too small.
    If ``P`` is empty, the bound ``ε`` or the model is wrong: the smallest
    consistent bound is the L∞ fit's optimum ``y*`` (rows scaled by
    ``ε_i``), and the rows active at that optimum are the conflicting
    measurements (:class:`Consistency`).

**Statistical** (Gaussian instrument noise)
    With noise ``N(0, σ² Ω)`` on the weighted residual rows (``σ`` given, or
    estimated from the generalised-least-squares residuals with ``m − r``
    degrees of freedom), the GLS estimate ``ẑ`` of ``z`` has covariance
    ``Σ = σ² (Aᵀ Ω⁻¹ A)⁻¹`` on the identifiable subspace. Whatever estimate
    was deployed (L∞, least squares), ``z = ẑ − ξ`` with ``ξ ~ N(0, Σ)``
    and ``ẑ`` known, so with probability ``conf``, simultaneously for every
    direction ``c`` (every pose and component -- Scheffé's argument),

        |c^T z| ≤ |c^T ẑ| + k sqrt(c^T Σ c),   k = sqrt(χ²_r(conf))  (σ known)
                                               k = sqrt(r F_{r,m−r}(conf))  (σ estimated).

    The band holds at every pose at once, so the workspace search only looks
    for its largest value; the probability statement does not depend on it.

Linearisation remainder
    Both certificates use the linear model. The second-order remainder is
    bounded with Hessians of the pose error (central differences of the
    model Jacobian) in the polytope's principal axes: with ``Ã = U S Vᵀ``
    (rows scaled by ``ε_i``, columns by their norms) and ``w = Vᵀ z̃``,
    ``|ρ(z)| ≤ ½ Wᵀ |Vᵀ H̃ V| W`` where ``W_j = max_{z∈P} |w_j|`` (``2r``
    LPs). Measured rows' remainders widen ``ε_i`` (a fixed point, iterated
    until it holds; if it cannot hold the status is ``nonlinear``). The
    workspace remainder -- the largest over the corners, the worst poses and
    some samples, doubled to cover the poses in between -- is added to the
    bound, with ``½ θ²`` more for orientation (rotation vector versus
    integrated twist). Third-order terms are neglected. For the statistical
    certificate the same bound uses the confidence ellipsoid
    (``|S w| ≤ |S ŵ| + σ k``) and the spectral norm; the measured rows'
    remainders enter as a bias of the GLS estimate.

Speed
    The support function is evaluated by a primal simplex batched across
    directions, each warm-started at the cached vertex that is best for it,
    with the poses visited in nearest-neighbour chunks so that consecutive
    LPs start near their optimum; a direction stops as soon as its dual bound
    is below the incumbent (it cannot change the maximum). BLAS runs
    single-threaded (the matrices are small).

What is and is not guaranteed about the workspace search
    The bound at any pose that pincal evaluates is proven (given the
    assumptions). The *maximum over the workspace* is found by search:
    every corner of the workspace box (where pose-error bounds of a
    hexapod peak), face centres, random samples (half of them pushed to the
    box faces) and projected-gradient ascent from the best poses. Samples
    whose sound but cheap least-squares-dual bound is already below the
    incumbent are skipped without an LP, so the reported maximum is the exact
    maximum over all samples; the worst pose is checked to be a local maximum
    to first order (no feasible coordinate step increases the bound); between
    samples nothing is proven. A Lipschitz
    covering of the 6-D box at this accuracy would need ~10⁶ cells of 12 LPs
    (the bound varies by about its own size across the workspace), which is
    not done; the report states the search's size and how much the local
    refinement added.

This package is mechanism independent: :class:`CertificationProblem` holds
the linearised measurement rows and callbacks for the workspace (pose-error
Jacobians at commanded poses, Hessians, feasibility); the hexapod glue is
:mod:`pincal.mechanisms.hexapod.certification`.

Modules: :mod:`~pincal.certificate.problem` (what is certified),
:mod:`~pincal.certificate.polytope` (the consistent parameters and the LP
engine), :mod:`~pincal.certificate.instrument_errors` (row bounds and noise of
each instrument), :mod:`~pincal.certificate.remainder` (second-order terms),
:mod:`~pincal.certificate.search` (the workspace search and maps),
:mod:`~pincal.certificate.guaranteed`, :mod:`~pincal.certificate.statistical`,
:mod:`~pincal.certificate.results` and :mod:`~pincal.certificate.run` (both at once).
"""

from pincal.certificate.guaranteed import certify_guaranteed
from pincal.certificate.instrument_errors import InstrumentModel
from pincal.certificate.polytope import Consistency, Polytope, SupportResult
from pincal.certificate.problem import CertificationProblem, SearchOptions
from pincal.certificate.remainder import ball_remainder, box_remainder
from pincal.certificate.results import (
    COMPONENT_LABELS,
    Certificate,
    GroupBound,
    GuaranteedCertificate,
    StatisticalCertificate,
)
from pincal.certificate.run import certify_problem
from pincal.certificate.search import path_order, sample_poses, structured_poses
from pincal.certificate.statistical import certify_statistical, scheffe_factor

__all__ = [
    "Polytope",
    "SupportResult",
    "Consistency",
    "InstrumentModel",
    "CertificationProblem",
    "SearchOptions",
    "GroupBound",
    "GuaranteedCertificate",
    "StatisticalCertificate",
    "Certificate",
    "certify_problem",
    "certify_guaranteed",
    "certify_statistical",
    "structured_poses",
    "sample_poses",
    "path_order",
    "scheffe_factor",
    "box_remainder",
    "ball_remainder",
    "COMPONENT_LABELS",
]
