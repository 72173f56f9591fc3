"""The statistical certificate: a Scheffe band around the generalised-least-squares
estimate, simultaneous over the whole workspace."""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.instrument_errors import InstrumentModel
from pincal.certificate.polytope import (
    DEFAULT_RCOND,
    Polytope,
    leakage,
    leaking_groups,
    unbounded_message,
    unbounded_report,
)
from pincal.certificate.problem import CertificationProblem, SearchOptions
from pincal.certificate.remainder import ball_remainder, workspace_remainder
from pincal.certificate.results import (
    COMPONENT_LABELS,
    GROUPS,
    GroupBound,
    StatisticalCertificate,
)
from pincal.certificate.search import (
    ascend,
    bound_maps,
    first_order_gain,
    sample_poses,
    structured_poses,
)
from pincal.exceptions import InputError, UsageError

Array = NDArray[np.float64]

def scheffe_factor(confidence: float, rank: int, dof: int | None) -> float:
    """``sqrt(χ²_r(conf))`` (σ known, ``dof`` None) or ``sqrt(r F_{r,dof}(conf))``."""
    from scipy import special

    if not 0 < confidence < 1:
        raise UsageError(f"confidence {confidence}: expected a probability in (0, 1), e.g. 0.95")
    if rank <= 0:
        return 0.0
    if dof is None:
        return float(np.sqrt(special.chdtri(rank, 1.0 - confidence)))
    if dof <= 0:
        return float("inf")
    return float(np.sqrt(rank * special.fdtri(rank, dof, confidence)))

# --------------------------------------------------------------------------- the statistical certificate
class _StatisticalBand:
    """``|c^T ẑ| + k σ |S⁻¹ c_w| + bias`` per pose component (closed form)."""

    def __init__(self, problem: CertificationProblem, instrument: InstrumentModel,
                 sigma: float | None, confidence: float, rcond: float = DEFAULT_RCOND) -> None:
        A, b = problem.A, problem.b
        n = problem.measured_poses.shape[0]
        cov = instrument.row_covariance(1.0, problem.measured_poses, problem.components,
                                        problem.weights, problem.rot_weight)
        q = cov.shape[1]
        self.L = np.linalg.cholesky(cov)  # (N, q, q)
        At = np.linalg.solve(self.L, A.reshape(n, q, -1)).reshape(n * q, -1)
        bt = np.linalg.solve(self.L, b.reshape(n, q, 1)).reshape(-1)
        col = np.linalg.norm(At, axis=0)
        self.col = np.where(col > 0, col, 1.0)
        U, s, Vt = np.linalg.svd(At / self.col, full_matrices=True)
        smax = float(s[0]) if s.size else 0.0
        r = int(np.sum(s > rcond * smax)) if smax > 0 else 0
        self.rank = r
        self.S = s[:r]
        self.V = Vt[:r].T
        self.N = Vt[r:].T
        self.U = U[:, :r]
        self.w_hat = (self.U.T @ bt) / self.S
        resid = bt - self.U @ (self.S * self.w_hat)
        self.m = At.shape[0]
        self.dof = self.m - r
        self.sigma_estimated = sigma is None
        if sigma is None:
            if self.dof <= 0:
                raise InputError(f"{self.m} residual rows for {r} identifiable parameters: no "
                                 "degrees of freedom to estimate the noise; give --sigma-mm")
            sigma = float(np.sqrt(resid @ resid / self.dof))
        if not (sigma >= 0 and np.isfinite(sigma)):
            raise UsageError(f"noise sigma {sigma!r}: expected a non-negative length")
        self.sigma = float(sigma)
        self.confidence = confidence
        self.rows_bias = 0.0
        self.k = scheffe_factor(confidence, r, self.dof if self.sigma_estimated else None)

    def set_effective_rank(self, C: Array) -> None:
        """Use the dimension actually spanned by the workspace's directions (Scheffé over a
        subspace) when it is smaller than the identifiable rank."""
        Cw = (C.reshape(-1, C.shape[-1]) / self.col) @ self.V / self.S
        sv = np.linalg.svd(Cw, compute_uv=False)
        r_eff = int(np.sum(sv > 1e-9 * sv[0])) if sv.size and sv[0] > 0 else 0
        if 0 < r_eff < self.rank:
            self.k = scheffe_factor(self.confidence, r_eff,
                                    self.dof if self.sigma_estimated else None)
        self.r_eff = min(r_eff, self.rank) if r_eff else self.rank

    def leakage(self, C: Array) -> Array:
        return leakage(C, self.col, self.N)

    def radius(self) -> float:
        """Radius of the confidence region in the principal coordinates ``S w`` (about 0)."""
        return float(np.linalg.norm(self.S * self.w_hat) + self.sigma * self.k)

    def __call__(self, C: Array) -> Array:
        shp = C.shape[:-1]
        flat = C.reshape(-1, C.shape[-1])
        Cw = (flat / self.col) @ self.V
        centre = np.abs(Cw @ self.w_hat)
        sd = np.linalg.norm(Cw / self.S, axis=1)
        band = centre + self.k * self.sigma * sd + np.sqrt(self.m) * sd * self.rows_bias
        band[self.leakage(flat) > 1e-9] = np.inf
        return band.reshape(shp)


def certify_statistical(problem: CertificationProblem, instrument: InstrumentModel, *,
                        confidence: float = 0.95, sigma: float | None = None,
                        options: SearchOptions | None = None) -> StatisticalCertificate:
    """The simultaneous Gaussian certificate (see module docstring)."""
    opt = options or SearchOptions()
    rng = np.random.default_rng([opt.seed, 2])
    t0 = time.perf_counter()
    band = _StatisticalBand(problem, instrument, sigma, confidence)
    cert = StatisticalCertificate("certified", confidence, band.sigma, band.sigma_estimated,
                                  band.k, band.rank, band.dof)
    S0 = structured_poses(problem.bounds, problem.feasible)
    samples = sample_poses(problem.bounds, problem.feasible, opt.stat_samples, rng)
    C0 = problem.directions(S0)
    Cs = problem.directions(samples)
    leaking = leaking_groups(band.leakage, np.concatenate([C0, Cs]))
    if leaking:
        fake = Polytope.__new__(Polytope)
        fake.N, fake.col, fake.P = band.N, band.col, band.col.size
        cert.unbounded = unbounded_report(fake, problem.parameter_names,
                                           np.concatenate([C0, Cs]), np.vstack([S0, samples]))
        cert.message = unbounded_message(band.rank, band.col.size, leaking,
                                          problem.parameter_names)
        if len(leaking) == len(GROUPS):
            cert.status = "unbounded"
            cert.search = {"time_s": time.perf_counter() - t0}
            return cert
        cert.status = "partial"
    active = {g: idx for g, idx in GROUPS.items() if g not in leaking}
    comps = [i for idx in active.values() for i in idx]
    # Scheffé over the subspace the certified directions span.
    band.set_effective_rank(np.concatenate([C0, Cs[:2000]])[:, comps])
    cert.k = band.k
    # Linearisation: measured rows (a bias of the GLS estimate) and workspace poses.
    R = band.radius()
    if problem.row_hessians is not None:
        Hr = problem.row_hessians()
        n = problem.measured_poses.shape[0]
        q = band.L.shape[1]
        # Whiten the rows' Hessians like the rows.
        Hw = np.linalg.solve(band.L, Hr.reshape(n, q, -1)).reshape(Hr.shape)
        rho = ball_remainder(Hw, band.V, band.col, band.S, R)
        band.rows_bias = float(np.max(rho))
    evaluate = lambda Q: (band(problem.directions(Q)), None, None)  # noqa: E731
    v0 = band(C0)
    vs = band(Cs)
    allQ = np.vstack([S0, samples])
    allV = np.vstack([v0, vs])
    worst: dict[str, Array] = {}
    sample_max: dict[str, float] = {}
    for g, idx in active.items():
        idx_l = list(idx)
        score = allV[:, idx_l].max(axis=1)
        sample_max[g] = float(score.max())
        top = np.argsort(-score)[: max(1, opt.refine)]
        comps = np.asarray(idx_l)[np.argmax(allV[top][:, idx_l], axis=1)]
        q_r, v_r, _ = ascend(evaluate, problem.directions, problem.bounds, problem.feasible,
                              allQ[top], score[top], comps, np.ones(len(top)), None,
                              opt.refine_iterations, idx_l)
        worst[g] = q_r[int(np.argmax(v_r))]
    rem = workspace_remainder(problem, band.V, band.col, np.zeros(0), S0, samples,
                               list(worst.values()), opt.hessian_poses, rng, ball=R, S=band.S)
    local_gain: dict[str, float] = {}
    for g in leaking:
        cert.groups[g] = GroupBound.infinite(g)
    for g, idx in active.items():
        q = worst[g]
        pv = band(problem.directions(q[None]))[0]
        lin = float(np.max(pv[list(idx)]))
        if lin < sample_max[g]:
            kk = int(np.argmax(allV[:, list(idx)].max(axis=1)))
            q = allQ[kk]
            pv = band(problem.directions(q[None]))[0]
            lin = float(np.max(pv[list(idx)]))
        r_g = rem[g] + (0.5 * lin**2 if g == "orientation" else 0.0)
        local_gain[g] = first_order_gain(
            lambda Q, gl=list(idx): np.max(band(problem.directions(Q))[:, gl], axis=1),
            problem.bounds, q)
        wc = COMPONENT_LABELS[int(np.asarray(list(idx))[np.argmax(pv[list(idx)])])]
        cert.groups[g] = GroupBound(
            group=g, bound=lin + r_g, linear_max=lin, remainder=r_g, worst_pose=q,
            worst_component=wc, per_axis={COMPONENT_LABELS[i]: float(pv[i]) for i in idx},
            norm_bound=float(np.sqrt(3.0) * (lin + r_g)),
            sample_max=sample_max[g],
            refinement_gain=float(lin / sample_max[g] - 1.0) if sample_max[g] > 0 else 0.0)
    if opt.map_resolution > 0:
        cert.maps = bound_maps(lambda Q: band(problem.directions(Q)), problem, cert.groups,
                          opt.map_resolution, {g: cert.groups[g].remainder for g in GROUPS})
    cert.search = {
        "structured_poses": int(len(S0)),
        "random_samples": int(len(samples)),
        "effective_rank": int(getattr(band, "r_eff", band.rank)),
        "worst_pose_first_order_gain": local_gain,
        "worst_pose_is_local_maximum": {g: bool(v <= 1e-3) for g, v in local_gain.items()},
        "measured_row_bias_bound": band.rows_bias,
        "time_s": time.perf_counter() - t0,
        "guarantee": "the band holds at every pose simultaneously (Scheffe); its workspace "
                     "maximum is found by search",
    }
    cert._band = band  # type: ignore[attr-defined]
    cert._directions = problem.directions  # type: ignore[attr-defined]
    return cert
