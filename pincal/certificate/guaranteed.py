"""The guaranteed (set-membership) certificate: worst case of every pose-error component
over the polytope of consistent parameters, maximised over the workspace."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.certificate.instrument_errors import InstrumentModel
from pincal.certificate.polytope import (
    Polytope,
    leaking_groups,
    unbounded_message,
    unbounded_report,
)
from pincal.certificate.problem import CertificationProblem, SearchOptions
from pincal.certificate.remainder import box_remainder, row_bch_allowance, workspace_remainder
from pincal.certificate.results import (
    COMPONENT_LABELS,
    GROUPS,
    GroupBound,
    GuaranteedCertificate,
    group_of,
)
from pincal.certificate.search import (
    ascend,
    bound_maps,
    first_order_gain,
    path_order,
    sample_poses,
    structured_poses,
)
from pincal.exceptions import UsageError

Array = NDArray[np.float64]

def signed_directions(C: Array) -> Array:
    """(N, 6, P) -> (N*6*2, P): every component with both signs, index (n, i, s)."""
    N, six, P = C.shape
    return np.stack([C, -C], axis=2).reshape(N * six * 2, P)


class _GuaranteedEvaluator:
    """Exact worst cases ``max_{z∈P} |c^T z|`` per pose and component, with bookkeeping."""

    def __init__(self, poly: Polytope, directions: Callable[[Array], Array]) -> None:
        self.poly = poly
        self.directions = directions
        self.n_exact = 0
        self.n_pruned = 0

    def exact(self, Q: Array, groups: Sequence[int] = range(6),
              stop_below: dict[str, float] | None = None, chunk: int | None = None,
              bounds: Array | None = None) -> tuple[Array, Array, Array]:
        """(N, 6) bounds (NaN for components not asked), (N, 6) sign of the worst case,
        (N, 6, P) worst-case vertex. With ``stop_below`` per group, values proven below it
        are returned as that proven upper bound (not exact). With ``chunk``, the poses are
        solved ``chunk`` at a time along a nearest-neighbour tour (``bounds`` normalise the
        distances), so every chunk warm-starts from the vertices of the previous ones."""
        Q = np.atleast_2d(Q)
        if chunk is not None and len(Q) > chunk:
            order = path_order(Q, bounds) if bounds is not None else np.arange(len(Q))
            out = [self.exact(Q[order[s:s + chunk]], groups, stop_below)
                   for s in range(0, len(Q), chunk)]
            inv = np.empty_like(order)
            inv[order] = np.arange(len(order))
            return tuple(np.concatenate([o[i] for o in out])[inv] for i in range(3))
        C = self.directions(Q)
        N = Q.shape[0]
        comps = list(groups)
        sub = C[:, comps, :]
        S = signed_directions(sub)
        thr = None
        if stop_below is not None:
            t = np.array([stop_below.get(group_of(i), -np.inf) for i in comps])
            thr = np.repeat(np.tile(t, N)[:, None], 2, axis=1).reshape(-1)
        res = self.poly.support(S, stop_below=thr)
        self.n_exact += int(np.sum(res.exact))
        self.n_pruned += int(np.sum(~res.exact))
        up = res.upper.reshape(N, len(comps), 2)
        vx = res.vertex.reshape(N, len(comps), 2, -1)
        out = np.full((N, 6), np.nan)
        sign = np.zeros((N, 6))
        vert = np.zeros((N, 6, self.poly.P))
        k = np.argmax(up, axis=2)
        out[:, comps] = np.take_along_axis(up, k[..., None], axis=2)[..., 0]
        sign[:, comps] = np.where(k == 0, 1.0, -1.0)
        vert[:, comps] = np.take_along_axis(vx, k[..., None, None], axis=2)[:, :, 0]
        return out, sign, vert

    def ls_dual_upper(self, C: Array) -> Array:
        """Sound, cheap upper bounds of ``max |c^T z|`` from the least-squares dual (N, 6)."""
        poly = self.poly
        N = C.shape[0]
        Cw = poly.to_w(C.reshape(-1, poly.P))
        s = poly.singular_values
        U = poly.M / s  # (m, r) = U_r
        lam = (Cw / s) @ U.T  # (K, m): M^T lam = c
        centre = lam @ poly.bh
        spread = np.abs(lam).sum(axis=1)
        up = np.abs(centre) + spread
        lk = poly.leakage(C.reshape(-1, poly.P))
        up[lk > 1e-9] = np.inf
        return up.reshape(N, 6)

#: A bound within this factor of the smallest consistent one gets a warning.
CONSISTENCY_MARGIN = 2.0


def _instrument_rotation(problem: CertificationProblem, instrument: InstrumentModel,
                         eps: float, eps_rows: Array) -> Array:
    """(n, 6) bound of each pose component's instrument error [m, rad]."""
    n = problem.measured_poses.shape[0]
    per_pose = np.zeros((n, 6))
    comp = np.nonzero(np.asarray(problem.components, dtype=bool) & (problem.weights > 0))[0]
    per_pose[:, comp] = eps_rows.reshape(n, len(comp)) / problem.weights[comp]
    if instrument.kind == "points":
        G = instrument.pose_error_map(problem.measured_poses)
        per_pose[:, 3:] = eps * np.abs(G[:, 3:]).sum(axis=2)
    return per_pose


def _inconsistent(cert: GuaranteedCertificate, problem: CertificationProblem, raw: Polytope,
                  base_rows: Array, eps: float, t0: float) -> GuaranteedCertificate:
    scale = raw.consistency.scale
    cert.status = "inconsistent"
    for c in raw.consistency.conflicts[:50]:
        i = c["row"]
        k = int(problem.row_component[i])
        w = problem.weights[k]
        need = abs(problem.b[i] - problem.A[i] @ _w_to_z(raw)) / w
        cert.conflicts.append({
            "measurement": problem.pose_ids[int(problem.row_pose[i])],
            "component": COMPONENT_LABELS[k],
            "residual_at_best_fit": float(need),
            "residual_unit": "m" if k < 3 else "rad",
            "bound": float(base_rows[i] / w),
            "ratio": float(c["residual_over_bound"]),
            "weight": c["weight"],
        })
    cert.message = (
        f"the instrument bound is inconsistent with the measurements: no parameter set "
        f"explains every measured coordinate within its bound (the smallest consistent "
        f"bound is {scale:.4g} times the given one). Either the bound is too small or the "
        f"error model misses an error source; the {len(raw.consistency.conflicts)} "
        "measurement components active at the best L-infinity fit conflict (listed by "
        "their weight in the fit's dual, largest first)")
    cert.search = {"time_s": time.perf_counter() - t0}
    return cert


def _refusal_advice(poly: Polytope, problem: CertificationProblem, rho: Array,
                    base_rows: Array) -> list[str]:
    """What would make a refused (nonlinear) certificate possible, in the user's terms."""
    advice: list[str] = []
    ratio = rho / base_rows
    finite = np.isfinite(ratio)
    worst = float(np.max(ratio[finite])) if np.any(finite) else float("inf")
    k = int(np.argmax(np.where(finite, ratio, np.inf))) if np.any(finite) else 0
    pid = problem.pose_ids[int(problem.row_pose[k])] if len(problem.pose_ids) else "?"
    if np.isfinite(worst):
        advice.append(
            f"the remainder reaches {worst:.2g} times the instrument bound (measurement {pid}, "
            f"{COMPONENT_LABELS[int(problem.row_component[k])]}); relative to the bound it grows "
            f"with the consistent parameters' spread, so an instrument about "
            f"{max(2.0, 6 * worst):.2g} times more accurate would make it certifiable")
    else:
        advice.append("the consistent parameters reach so far that a leg could fold over its "
                      "base joint: the linear model is meaningless there; only a much more "
                      "accurate instrument, or many more and more varied poses, can help")
    if poly.rank:
        W, _ = poly.box()
        j = int(np.argmax(W))
        v = poly.V[:, j] / poly.col
        v = v / np.max(np.abs(v))
        order = np.argsort(-np.abs(v))[:4]
        names = problem.parameter_names
        combo = ", ".join(f"{v[i]:+.2f} {names[i]}" for i in order if abs(v[i]) > 0.05)
        advice.append(f"the least determined parameter combination is ({combo}); measure more "
                      "poses that separate it (poses far from home in orientation and position, "
                      "which turn the legs the most), or full poses instead of positions")
    return advice


def certify_guaranteed(problem: CertificationProblem, instrument: InstrumentModel, eps: float,
                       options: SearchOptions | None = None) -> GuaranteedCertificate:
    """The set-membership certificate for instrument bound ``eps`` [m] (see module docstring)."""
    from pincal.certificate.remainder import ParameterBounds

    opt = options or SearchOptions()
    rng = np.random.default_rng([opt.seed, 1])
    if not (eps > 0 and np.isfinite(eps)):
        raise UsageError(f"instrument bound {eps!r}: expected a positive length")
    t0 = time.perf_counter()
    eps_rows = instrument.row_bounds(eps, problem.measured_poses, problem.components,
                                     problem.weights, problem.rot_weight)
    per_pose = _instrument_rotation(problem, instrument, eps, eps_rows)
    eta_rot = np.linalg.norm(per_pose[:, 3:], axis=1)
    rigorous = problem.row_remainder is not None
    base_rows = eps_rows if rigorous else eps_rows + row_bch_allowance(problem, per_pose[:, 3:])
    cert = GuaranteedCertificate("certified", eps, instrument.describe(),
                                 n_parameters=problem.A.shape[1])
    if problem.identifiable is not None:
        cert.identifiable = problem.identifiable
    H_rows = None
    if not rigorous and problem.row_hessians is not None:
        H_rows = problem.row_hessians()

    def row_rem(poly: Polytope) -> Array:
        if poly.rank == 0:
            return np.zeros(problem.A.shape[0])
        if rigorous:
            return problem.row_remainder(ParameterBounds(poly), eta_rot)  # type: ignore[misc]
        if H_rows is None:
            return np.zeros(problem.A.shape[0])
        W, _ = poly.box()
        return box_remainder(H_rows, poly.V, poly.col, W)

    raw = Polytope(problem.A, problem.b, base_rows)
    poly = raw
    cert.rank = poly.rank
    cert.consistency = raw.consistency
    scale = raw.consistency.scale
    cert.min_consistent_bound = float(eps * scale)
    if raw.consistency.consistent and scale * CONSISTENCY_MARGIN > 1.0:
        cert.warnings.append(
            f"the instrument bound {eps * 1e3:.4g} mm is within a factor {CONSISTENCY_MARGIN:g} of "
            f"the smallest bound consistent with the measurements ({eps * scale * 1e3:.4g} mm): "
            "the certificate rests on the bound being right -- a true instrument error larger "
            "than the bound would go unnoticed and the certified bounds could be exceeded")
    if not raw.consistency.consistent:
        probe = Polytope(problem.A, problem.b, base_rows * scale * (1 + 1e-6))
        rho = row_rem(probe)
        poly = Polytope(problem.A, problem.b, base_rows + np.where(np.isfinite(rho), rho, 0.0))
        if not poly.consistency.consistent:
            return _inconsistent(cert, problem, raw, base_rows, eps, t0)
    # Directions the measurements cannot see, if they move the platform, leave no finite bound.
    S0 = structured_poses(problem.bounds, problem.feasible)
    C0 = problem.directions(S0)
    samples = sample_poses(problem.bounds, problem.feasible, opt.samples, rng)
    Cs = problem.directions(samples)
    leaking: list[str] = []
    if poly.rank < poly.P:
        leaking = leaking_groups(poly.leakage, np.concatenate([C0, Cs]))
        if leaking:
            cert.unbounded = unbounded_report(poly, problem.parameter_names,
                                               np.concatenate([C0, Cs]), np.vstack([S0, samples]))
            cert.message = unbounded_message(poly.rank, poly.P, leaking, problem.parameter_names)
            if len(leaking) == len(GROUPS) or (rigorous and leaking):
                if len(leaking) < len(GROUPS):
                    cert.message += (". The other group cannot be proven either: the linear "
                                     "model's remainder depends on the undetermined one")
                cert.status = "unbounded"
                cert.search = {"time_s": time.perf_counter() - t0}
                return cert
            cert.status = "partial"
        else:
            cert.message = (f"{poly.P - poly.rank} unidentified parameter direction(s) do not "
                            "move the platform; the linearisation remainder ignores them")
    active = {g: idx for g, idx in GROUPS.items() if g not in leaking}
    # Fixed point: every row's bound covers its own linearisation remainder over the
    # (widened) consistent set.
    settled = False
    ratio = 0.0
    iterations = 0
    t_hat = 0.0  # the rows are widened by t_hat times their bounds
    rho = np.zeros_like(base_rows)
    rho0 = None  # over the set consistent with the bound alone: what the advice quotes
    while iterations < 12:
        iterations += 1
        rho = row_rem(poly)
        if rho0 is None:
            rho0 = rho
        ratio = float(np.max(rho / base_rows)) if np.all(np.isfinite(rho)) else float("inf")
        if ratio <= t_hat * (1 + 1e-12) and np.isfinite(ratio):
            settled = True
            if rigorous:
                poly = Polytope(problem.A, problem.b, base_rows + rho)
            break
        if not np.isfinite(ratio) or ratio > 2.0:
            break
        # Quadratic growth: rho(t) ~ rho(0) (1 + t)^2 has a fixed point below t = 1 only if
        # rho(0) < 1/4 of the bound; widen a little beyond the last remainder and retry.
        t_hat = 1.15 * ratio + 1e-3
        poly = Polytope(problem.A, problem.b, base_rows * (1.0 + t_hat))
    if not settled:
        cert.status = "nonlinear"
        r0 = rho if rho0 is None else rho0
        cert.advice = _refusal_advice(poly, problem, r0, base_rows)
        q0 = float(np.max(r0 / base_rows)) if np.all(np.isfinite(r0)) else float("inf")
        # The advice's first item restates the ratio (with the measurement): say it once.
        cert.message = (
            "the parameters consistent with the measurements spread so far that the linearised "
            "model's error (its remainder) is no longer small against the instrument bound "
            "(it must stay below about a quarter of it for the bound to settle): a linear "
            "certificate cannot be trusted. " + "; ".join(cert.advice)
            if cert.advice else
            "the parameters consistent with the measurements spread so far that the linearised "
            "model's remainder reaches " + (f"{q0:.2g} times" if np.isfinite(q0) else "beyond")
            + " the instrument bound: a linear certificate cannot be trusted")
        cert.search = {"time_s": time.perf_counter() - t0}
        return cert
    cert.row_remainder_max = float(np.max(poly.eps - base_rows))
    cert.remainder_iterations = iterations
    cert.rank = poly.rank
    t_poly = time.perf_counter()
    pbounds = ParameterBounds(poly) if rigorous else None

    ev = _GuaranteedEvaluator(poly, problem.directions)
    v0, s0, z0 = ev.exact(S0, chunk=16, bounds=problem.bounds)
    inc = {g: float(np.max(v0[:, list(idx)])) for g, idx in active.items()}
    # Samples: skip those whose least-squares-dual bound is already below the incumbent.
    U_ls = ev.ls_dual_upper(Cs)
    vals = np.full((len(samples), 6), np.nan)
    proven = np.zeros((len(samples), 6), dtype=bool)
    signs_s = np.zeros((len(samples), 6))
    verts_s = np.zeros((len(samples), 6, poly.P))
    n_lp_before = poly.lp_count
    for g, idx in active.items():
        idx_l = list(idx)
        ub = U_ls[:, idx_l].max(axis=1)
        cand = np.nonzero(ub > inc[g])[0]
        proven[np.setdiff1d(np.arange(len(samples)), cand)[:, None], idx_l] = True
        if cand.size:
            # Start at the most promising sample, then walk to near neighbours.
            lower, _ = poly.cached_lower(poly.to_w(signed_directions(Cs[cand][:, idx_l])))
            lower = lower.reshape(cand.size, -1).max(axis=1)
            cand = cand[path_order(samples[cand], problem.bounds, int(np.argmax(lower)))]
        for s in range(0, cand.size, 48):
            blk = cand[s:s + 48]
            v, sg, zz = ev.exact(samples[blk], groups=idx_l, stop_below={g: inc[g]})
            vals[blk[:, None], idx_l] = v[:, idx_l]
            signs_s[blk[:, None], idx_l] = sg[:, idx_l]
            verts_s[blk[:, None], idx_l] = zz[:, idx_l]
            inc[g] = max(inc[g], float(np.nanmax(v[:, idx_l])))
    sample_max = dict(inc)
    n_lp_samples = poly.lp_count - n_lp_before

    # Local refinement from the best poses of each group.
    allQ = np.vstack([S0, samples])
    allV = np.vstack([v0, vals])
    allS = np.vstack([s0, signs_s])
    allZ = np.concatenate([z0, verts_s])
    worst: dict[str, tuple[Array, float]] = {}
    n_refine_evals = 0
    for g, idx in active.items():
        idx_l = list(idx)
        gv = np.nan_to_num(allV[:, idx_l], nan=-np.inf)
        best_c = np.argmax(gv, axis=1)
        score = gv[np.arange(len(gv)), best_c]
        top = np.argsort(-score)[: max(1, opt.refine)]
        top = top[np.isfinite(score[top])]
        comps = np.asarray(idx_l)[best_c[top]]
        q_r, v_r, ne = ascend(lambda Q, gl=idx_l: ev.exact(Q, groups=gl), problem.directions,
                               problem.bounds, problem.feasible, allQ[top], score[top], comps,
                               allS[top, comps], allZ[top, comps], opt.refine_iterations, idx_l)
        n_refine_evals += ne
        k = int(np.argmax(v_r))
        worst[g] = (q_r[k], float(v_r[k]))
        inc[g] = max(inc[g], float(v_r[k]))
    t_search = time.perf_counter()

    # The worst pose per group: the refined one, or a sample or corner that stayed the
    # maximum; its bound's linear part per component, and (rigorous) its remainder.
    peak = dict(worst)
    for g, idx in active.items():
        if worst[g][1] < inc[g]:
            kk = int(np.nanargmax(np.nan_to_num(allV[:, list(idx)], nan=-np.inf).max(axis=1)))
            peak[g] = (allQ[kk], inc[g])
    peak_pv = {g: ev.exact(peak[g][0][None])[0][0] for g in active}

    def pointwise_remainder(Q: Array) -> Array:
        """Rigorous remainder (N, 6) at poses ``Q`` (from their linear bounds)."""
        Q = np.atleast_2d(Q)
        lin, _, _ = ev.exact(Q)
        lin = np.nan_to_num(lin, nan=np.inf)
        return problem.cell_remainder(Q, np.zeros_like(Q), lin, pbounds)  # type: ignore[misc]

    peak_rq = {g: pointwise_remainder(peak[g][0][None])[0] for g in active} if rigorous else {}

    # The proof over the whole box.
    proof: dict[str, Any] = {}
    proof_stats: dict[str, Any] = {}
    if rigorous and opt.prove and problem.cell_curvature is not None:
        from pincal.certificate.branch_bound import BranchAndBoundOptions, prove_maximum

        bb_opt = BranchAndBoundOptions(tolerance=opt.tolerance, time_limit=opt.prove_time,
                                       max_cells=opt.prove_cells)
        # The first target: the search's best poses with their own remainder (cell bounds
        # include the remainder, so the value they are compared with must too).
        inc_rem = {g: max(inc[g], float(np.max((peak_pv[g] + peak_rq[g])[list(idx)])))
                   for g, idx in active.items()}
        proof, proof_stats = prove_maximum(
            poly, problem, bb_opt,
            remainder=lambda c, h, U: problem.cell_remainder(c, h, U, pbounds),  # type: ignore[misc]
            incumbent=inc_rem, groups=list(active))
    if not rigorous:
        ws = workspace_remainder(problem, poly.V, poly.col, poly.box()[0], S0, samples,
                                 [w[0] for w in worst.values()], opt.hessian_poses, rng)
    local_gain: dict[str, float] = {}
    for g in leaking:
        cert.groups[g] = GroupBound.infinite(g)
    for g, idx in active.items():
        idx_l = list(idx)
        q, lin = peak[g]
        pv = peak_pv[g][None]
        per_axis = {COMPONENT_LABELS[i]: float(pv[0, i]) for i in idx}
        local_gain[g] = first_order_gain(
            lambda Q, gl=idx_l: np.max(ev.exact(Q, groups=gl)[0][:, gl], axis=1),
            problem.bounds, q)
        wc = COMPONENT_LABELS[int(np.asarray(idx_l)[np.argmax(pv[0, idx_l])])]
        if rigorous:
            rq = peak_rq[g]
            attained = float(np.max(pv[0, idx_l] + rq[idx_l]))
            r_g = float(np.max(rq[idx_l]))
            pb = proof.get(g)
            if pb is not None:
                # The proof's best corner, with its own pointwise remainder.
                if np.all(np.isfinite(pb.attained_pose)):
                    rb = pointwise_remainder(pb.attained_pose[None])[0]
                    pl = ev.exact(pb.attained_pose[None])[0][0]
                    attained = max(attained, float(np.max(pl[idx_l] + rb[idx_l])))
                bound = float(pb.proven) if np.isfinite(pb.proven) else lin + r_g
            else:
                bound = lin + r_g
        else:
            r_g = ws[g] + (0.5 * lin**2 if g == "orientation" else 0.0)
            bound, attained = lin + r_g, lin
        gb = GroupBound(
            group=g, bound=bound, linear_max=lin, remainder=r_g, worst_pose=q,
            worst_component=wc, per_axis=per_axis,
            norm_bound=float(np.sqrt(3.0) * bound),
            sample_max=sample_max[g],
            refinement_gain=float(lin / sample_max[g] - 1.0) if sample_max[g] > 0 else 0.0)
        gb.attained = attained
        # A budget spent before every cell was bounded proves nothing: the search's bound.
        gb.proven = g in proof and bool(np.isfinite(proof[g].proven))
        if gb.proven:
            gb.proof_complete = bool(proof[g].complete)
        cert.groups[g] = gb
    t_proof = time.perf_counter()
    if rigorous:
        cert._pointwise_remainder = pointwise_remainder  # type: ignore[attr-defined]
    if opt.map_resolution > 0:
        cert.maps = bound_maps(lambda Q: ev.exact(Q, chunk=opt.map_resolution)[0], problem,
                               cert.groups, opt.map_resolution,
                               {g: cert.groups[g].remainder for g in GROUPS})
    t_maps = time.perf_counter()
    guarantee = ("proven over the whole workspace box (branch and bound: the bound is an "
                 "upper bound of every pose's worst case, cell by cell)"
                 if any(gb.proven for gb in cert.groups.values()) else
                 "proven at every evaluated pose; workspace maximum by search (corners, faces, "
                 "samples, local ascent), not proven between samples")
    cert.search = {
        "structured_poses": int(len(S0)),
        "random_samples": int(len(samples)),
        "samples_pruned_by_least_squares_dual": int(np.sum(proven[:, [0, 3]])),
        "lps_for_samples": int(n_lp_samples),
        "refinement_evaluations": int(n_refine_evals),
        "lps_total": int(poly.lp_count),
        "pivots_total": int(poly.pivot_count),
        "lps_solved_to_optimality": int(ev.n_exact),
        "lps_stopped_below_incumbent": int(ev.n_pruned),
        "worst_pose_first_order_gain": local_gain,
        "worst_pose_is_local_maximum": {g: bool(v <= 1e-3) for g, v in local_gain.items()},
        "time_polytope_s": t_poly - t0,
        "time_search_s": t_search - t_poly,
        "time_proof_s": t_proof - t_search,
        "time_maps_s": t_maps - t_proof,
        "time_s": t_maps - t0,
        "guarantee": guarantee,
        "remainder": "rigorous (leg-length analysis)" if rigorous else
                     "Hessian estimate at sampled poses, doubled",
    }
    if proof_stats:
        cert.search["proof"] = proof_stats
    cert._poly = poly  # type: ignore[attr-defined]
    cert._evaluator = ev  # type: ignore[attr-defined]
    return cert


def _w_to_z(poly: Polytope) -> Array:
    return poly.to_params(poly._w_center[None])[0] if poly.rank else np.zeros(poly.P)
