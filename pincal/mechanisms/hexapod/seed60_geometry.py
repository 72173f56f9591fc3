"""When a seed60 estimate may become a calibrated geometry: the gate.

The paper's model (``seed60``) is linear: its 60 identified parameters predict
pose errors (eq. 22) without any geometry. Only ``δl_i``, ``δa_i`` and ``δb_i``
have geometric counterparts, and the geometry they form is often not a model of
the robot at all: on the paper's own Table 2 robot it makes the robot an order of
magnitude *worse*, and with millimetre errors it can fail to assemble (forward
kinematics has no solution at measured readings). pincal therefore writes that
geometry only when all of these hold:

1. it is a valid geometry and **assembles at every measured pose** (forward
   kinematics converges, away from singularities, at the readings of every
   measurement given, fit and held-out);
2. it does not fit the measurements worse than the nominal robot (weighted
   maximum and RMS pose error);
3. it **lowers the error at held-out poses**: both the largest and the RMS
   weighted pose error (orientation rows times the length per radian) are
   smaller than the nominal robot's. The held-out poses are the measurements
   given for validation, or, without them, a ``k``-fold cross-validation on the
   fit's poses: each fold is predicted by the geometry of a seed60 fit (same
   options) to the other folds.

Otherwise the calibration carries no geometry and says why; its linear model
(the 60 parameters and their pose-error predictions) is always kept.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import observed_poses
from pincal.exceptions import InputError, PincalError
from pincal.identify.calibrate import fit_objective
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.kinematics import SINGULAR_CONDITION, forward_kinematics
from pincal.metrics import indicators
from pincal.rotations import pose_error

__all__ = ["GATE_FOLDS", "geometry_gate"]

Array = NDArray[np.float64]
#: Folds of the cross-validation when no held-out measurements are given.
GATE_FOLDS = 4


def _indicators(r: Array, weights: Array, comps: NDArray[np.bool_]) -> dict[str, float]:
    """The decision's numbers: weighted max and RMS of the residual components [m], and the
    largest position / orientation error (norms, as every pincal summary) [mm, deg]."""
    w = r[:, comps] * weights[comps]
    ind = indicators(r, tuple(bool(c) for c in comps))
    out = {"weighted_max_m": fit_objective("linf", w), "weighted_rms_m": fit_objective("ls", w),
           "position_max_mm": ind.position_max * 1e3}
    if comps[3:].any():
        out["orientation_max_deg"] = float(np.degrees(ind.orientation_max))
    return out


def _assembly(geometry: Any, meas: Measurements) -> tuple[NDArray[np.bool_], Array, Array]:
    """Per measurement: whether the geometry assembles, its poses, its leg-length residual."""
    fk = forward_kinematics(geometry, meas.readings, initial_poses=None, raise_on_failure=False)
    ok = np.asarray(fk.converged, dtype=bool) & (np.asarray(fk.condition) <= SINGULAR_CONDITION)
    return ok, fk.poses, np.asarray(fk.residual, dtype=float)


def _residuals(poses: Array, frames: tuple[Array | None, Array | None], meas: Measurements) -> Array:
    """Pose errors (N, 6) in the base frame, each row through its own instrument frame
    (``frames[0]`` may be one per row)."""
    from pincal.error_models.frames import to_base_frame

    e = to_base_frame(pose_error(meas.poses, observed_poses(poses, *frames)), frames[0])
    e[:, ~np.asarray(meas.components)] = 0.0
    return e


def _row_frames(em: ErrorModel, delta: Array, meas: Measurements
                ) -> tuple[Array | None, Array | None]:
    """``(instrument_T_base per row or one, output_T_target)`` of ``em`` at ``delta`` for
    the rows of ``meas``: a row's session's instrument frame (rows of a session the model
    does not know: the first session's)."""
    from pincal.error_models.frames import instrument_frame_per_row

    I, T = em.frames(delta)
    names = tuple(getattr(em, "session_names", ("",)))
    if len(names) > 1:
        by_session = dict(zip(names, em.instrument_frames(delta)))  # type: ignore[attr-defined]
        I = instrument_frame_per_row(by_session, meas.sessions, by_session[names[0]])
    return I, T


def _lower(after: dict[str, float], before: dict[str, float]) -> bool:
    return (after["weighted_max_m"] < before["weighted_max_m"]
            and after["weighted_rms_m"] < before["weighted_rms_m"])


def _fmt(d: dict[str, float]) -> str:
    s = f"max position {d['position_max_mm']:.4g} mm"
    if "orientation_max_deg" in d:
        s += f", orientation {d['orientation_max_deg']:.4g} deg"
    return s + f" (weighted max {d['weighted_max_m'] * 1e3:.4g} mm, RMS {d['weighted_rms_m'] * 1e3:.4g} mm)"


def geometry_gate(
    em: ErrorModel,
    delta: Array,
    nominal: Any,
    fit: Measurements,
    every: Measurements,
    held_out: Measurements | None,
    weights: Array,
    refit: Callable[[Array], Array],
    folds: int = GATE_FOLDS,
) -> tuple[bool, dict[str, Any], Array | None]:
    """Decide whether the geometry of the seed60 estimate ``delta`` is written.

    ``fit``: the measurements the estimate was fitted to; ``every``: every measurement
    given (outliers included); ``held_out``: validation measurements, or ``None`` for a
    cross-validation in ``folds`` folds, each fitted by ``refit(rows of fit) -> delta``.
    Returns ``(written, record, residuals of the geometry at the fit poses or None)``;
    ``record`` (JSON-able) holds the reason and every number the decision used.
    """
    comps = np.asarray(fit.components, dtype=bool)
    weights = np.asarray(weights, dtype=float)
    record: dict[str, Any] = {"written": False, "reason": "", "criteria": (
        "assembles at every measured pose; does not fit the measurements worse than the nominal "
        "robot; lowers the largest and the RMS weighted pose error at held-out poses")}

    def refuse(reason: str) -> tuple[bool, dict[str, Any], None]:
        record["reason"] = reason
        return False, record, None

    try:
        geometry = em.geometry(delta)
        em.frames(delta)
    except (PincalError, ValueError, np.linalg.LinAlgError) as err:
        return refuse(f"the identified δl, δa, δb do not form a valid geometry ({err})")

    # 1. Assembly at every measured pose.
    checked = every if held_out is None else _concat(every, held_out)
    ok, poses_all, leg_res = _assembly(geometry, checked)
    record["assembles"] = {"poses": len(checked), "failed": int((~ok).sum()),
                           "failed_ids": [checked.ids[k] for k in np.nonzero(~ok)[0][:20]]}
    if not ok.all():
        bad = np.nonzero(~ok)[0]
        return refuse(
            f"the geometry of the identified δl, δa, δb does not assemble at {bad.size} of "
            f"{len(checked)} measured poses ({', '.join(checked.ids[k] for k in bad[:8])}"
            f"{' ...' if bad.size > 8 else ''}): forward kinematics finds no pose for those "
            f"readings (leg-length residuals up to {np.max(leg_res[bad]):.3g} m)")

    # 2. The fit poses: not worse than the nominal robot.
    where = {pid: k for k, pid in enumerate(checked.ids)}
    fit_rows = [where[pid] for pid in fit.ids]
    r_fit = _residuals(poses_all[fit_rows], _row_frames(em, delta, fit), fit)
    r_nom = _residuals(forward_kinematics(nominal, fit.readings).poses,
                       _row_frames(em, em.zero(), fit), fit)
    fb, fa = _indicators(r_nom, weights, comps), _indicators(r_fit, weights, comps)
    record["fit"] = {"nominal": fb, "geometry": fa}
    if not _lower(fa, fb):
        return refuse(f"the geometry of the identified δl, δa, δb fits the measurements worse than "
                      f"the nominal robot: {_fmt(fa)} against {_fmt(fb)}")

    # 3. Held-out poses.
    if held_out is not None:
        r_after = _residuals(poses_all[len(every):], _row_frames(em, delta, held_out), held_out)
        r_before = _residuals(forward_kinematics(nominal, held_out.readings).poses,
                              _row_frames(em, em.zero(), held_out), held_out)
        record["held_out"] = {"source": held_out.source, "poses": len(held_out)}
    else:
        n = len(fit)
        k = min(folds, n)
        r_after = np.zeros((n, 6))
        try:
            for f in range(k):
                test = np.arange(f, n, k)
                train = np.setdiff1d(np.arange(n), test)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    d_f = refit(train)
                g_f = em.geometry(d_f)
                sub = fit.subset(test)
                ok_f, poses_f, res_f = _assembly(g_f, sub)
                if not ok_f.all():
                    bad = np.nonzero(~ok_f)[0]
                    return refuse(
                        f"cross-validation: the geometry of a seed60 fit without fold {f + 1} of "
                        f"{k} does not assemble at {bad.size} of its held-out poses "
                        f"({', '.join(sub.ids[j] for j in bad[:8])}; leg-length residuals up to "
                        f"{np.max(res_f[bad]):.3g} m)")
                r_after[test] = _residuals(poses_f, _row_frames(em, d_f, sub), sub)
        except InputError as err:
            return refuse(f"too few poses to hold any out for the cross-validation ({n} poses, "
                          f"{k} folds: {err}); give held-out measurements (--validation)")
        r_before = r_nom
        record["held_out"] = {"source": f"{k}-fold cross-validation on the {n} fit poses "
                                        "(each fold predicted by a seed60 fit to the others)",
                              "poses": n}
    hc = np.asarray((held_out or fit).components, dtype=bool)
    hb, ha = _indicators(r_before, weights, hc), _indicators(r_after, weights, hc)
    record["held_out"].update({"nominal": hb, "geometry": ha})
    if not _lower(ha, hb):
        return refuse(f"the geometry of the identified δl, δa, δb does not lower the error at "
                      f"held-out poses ({record['held_out']['source']}): {_fmt(ha)} against "
                      f"{_fmt(hb)} uncalibrated")
    record["written"] = True
    record["reason"] = (f"assembles at all {len(checked)} measured poses, fits them better than the "
                        f"nominal robot and lowers the error at held-out poses "
                        f"({record['held_out']['source']}): {_fmt(ha)} against {_fmt(hb)} "
                        "uncalibrated")
    return True, record, r_fit


def _concat(a: Measurements, b: Measurements) -> Measurements:
    return Measurements(readings=np.vstack([a.readings, b.readings]),
                        poses=np.vstack([a.poses, b.poses]), components=a.components,
                        ids=tuple(a.ids) + tuple(f"{b.source}:{i}" for i in b.ids),
                        source=a.source)
