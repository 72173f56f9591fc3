"""Sanity checks of a hexapod geometry and of poses / readings against it.

These turn physically impossible or dangerous inputs into clear errors (or
warnings) before any computation silently produces a wrong number.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal import _chunks
from pincal._chunks import map_rows
from pincal.exceptions import InputError, warn
from pincal.mechanisms.hexapod.geometry import POSE_NAMES, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import (
    SINGULAR_CONDITION,
    condition_at_most,
    jacobian_condition,
    leg_jacobian,
    leg_jacobian_fast,
)

__all__ = [
    "validate_geometry",
    "check_readings_in_stroke",
    "check_poses_in_workspace",
    "check_measurements",
    "same_branch_as_home",
    "MIN_JOINT_SEPARATION",
]

#: Two joints closer than this are treated as coincident [m].
MIN_JOINT_SEPARATION = 1e-4


def _rows(idx: NDArray[np.int64]) -> list[int]:
    return (np.asarray(idx) + 1).tolist()


def validate_geometry(geometry: HexapodGeometry, *, source: str | None = None) -> None:
    """Raise :class:`InputError` for a geometry no real hexapod can have.

    Checks: distinct joints on the base and on the platform; joints not all
    collinear; positive leg lengths at home; the home pose non-singular; the
    home readings inside the stroke; the home pose inside the workspace box.
    """
    src = source or geometry.name
    for what, pts in (("platform_joints", geometry.a_platform), ("base_joints", geometry.b_base)):
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        i, j = np.where(np.triu(d < MIN_JOINT_SEPARATION, k=1))
        if i.size:
            raise InputError(
                f"{what}: rows {i[0] + 1} and {j[0] + 1} coincide (distance "
                f"{d[i[0], j[0]]:.3g} m); every joint needs its own position",
                source=src,
            )
        centred = pts - pts.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] < 1e-6 * max(sv[0], 1e-12):
            raise InputError(
                f"{what}: all six joints are collinear; a hexapod needs them spread in a plane",
                source=src,
            )
    v = geometry.home_leg_vectors()
    lengths = np.linalg.norm(v, axis=1)
    if np.any(lengths < MIN_JOINT_SEPARATION):
        legs = _rows(np.where(lengths < MIN_JOINT_SEPARATION)[0])
        raise InputError(f"legs {legs} have zero length at the home pose", source=src)
    cond = float(jacobian_condition(geometry, leg_jacobian(geometry, geometry.home_pose))[0])
    if not np.isfinite(cond) or cond > SINGULAR_CONDITION:
        raise InputError(
            f"the home pose is singular (leg Jacobian condition number {cond:.3g}); "
            "the platform cannot be controlled there",
            source=src,
        )
    s_home = geometry.readings_from_lengths(lengths)
    if geometry.stroke is not None:
        lo, hi = geometry.stroke
        bad = np.where((s_home < lo - 1e-12) | (s_home > hi + 1e-12))[0]
        if bad.size:
            k = bad[0]
            raise InputError(
                f"leg {k + 1} cannot reach the home pose: it needs a reading of "
                f"{format_reading(geometry, s_home[k])}, outside the stroke "
                f"[{format_reading(geometry, lo, False)}, {format_reading(geometry, hi)}] "
                "(check leg_offsets, stroke and home_pose)",
                source=src,
            )
        # Even the full stroke cannot span the distance between a_i and b_i: the platform
        # is larger than the legs allow.
        ends = geometry.lengths_from_readings(np.array([[lo] * 6, [hi] * 6]))
        reach_min, reach_max = ends.min(axis=0), ends.max(axis=0)
        if np.any(reach_max <= 0):
            raise InputError("stroke and leg_offsets give a non-positive maximum leg length",
                             source=src)
        if np.any(reach_min <= 0):
            legs = _rows(np.where(reach_min <= 0)[0])
            raise InputError(
                f"legs {legs}: leg_offsets + stroke minimum is not a positive length", source=src
            )


def format_reading(geometry: HexapodGeometry, value: float, unit: bool = True) -> str:
    """A reading in its natural unit: mm for length readings, else the actuator unit."""
    if geometry.readings_are_lengths:
        return f"{value * 1e3:.3f}" + (" mm" if unit else "")
    return f"{value:.6g}" + (f" {geometry.reading_unit}" if unit else "")


def check_readings_in_stroke(
    geometry: HexapodGeometry, readings: ArrayLike, *, source: str | None = None, tol: float = 1e-9
) -> None:
    """Raise :class:`InputError` naming the rows whose readings leave the stroke."""
    if geometry.stroke is None:
        return
    s = np.atleast_2d(np.asarray(readings, dtype=float))
    lo, hi = geometry.stroke
    bad_rows, bad_legs = np.where((s < lo - tol) | (s > hi + tol))
    if bad_rows.size:
        r, leg = bad_rows[0], bad_legs[0]
        rows = sorted(set(_rows(bad_rows)))
        raise InputError(
            f"readings outside the stroke [{format_reading(geometry, lo, False)}, "
            f"{format_reading(geometry, hi)}] in rows "
            f"{rows[:10]}{'...' if len(rows) > 10 else ''} (first: row {r + 1}, leg {leg + 1}: "
            f"{format_reading(geometry, s[r, leg])})",
            source=source,
            row=int(r + 1),
            column=f"s{leg + 1}",
        )


def check_poses_in_workspace(
    geometry: HexapodGeometry,
    poses: ArrayLike,
    *,
    source: str | None = None,
    strict: bool = False,
    tol: float = 1e-9,
) -> NDArray[np.bool_]:
    """Flag poses outside the workspace box; warn (or raise if ``strict``). Returns the mask."""
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    if geometry.workspace is None:
        return np.zeros(q.shape[0], dtype=bool)
    lim = geometry.workspace_absolute()
    out = (q < lim[:, 0] - tol) | (q > lim[:, 1] + tol)
    mask = np.any(out, axis=1)
    if np.any(mask):
        r = int(np.where(mask)[0][0])
        c = int(np.where(out[r])[0][0])
        rows = _rows(np.where(mask)[0])
        msg = (
            f"{int(mask.sum())} pose(s) outside the workspace, rows {rows[:10]}"
            f"{'...' if len(rows) > 10 else ''} (first: row {r + 1}, {POSE_NAMES[c]} = "
            f"{q[r, c]:.6g} outside [{lim[c, 0]:.6g}, {lim[c, 1]:.6g}] in SI units)"
        )
        if strict:
            raise InputError(msg, source=source, row=r + 1, column=POSE_NAMES[c])
        warn(f"{source}: {msg}" if source else msg)
    return mask


def same_branch_as_home(geometry: HexapodGeometry, poses: ArrayLike, *, samples: int = 16,
                        max_condition: float = 1e4) -> NDArray[np.bool_]:
    """Whether each pose is reached from home without crossing a singularity.

    Along the straight line in pose space from the home pose, the leg
    Jacobian's determinant must keep its sign (a sign change means a singular
    surface was crossed) and its condition number stay below ``max_condition``.
    A pose on another branch has valid inverse kinematics, but the robot
    cannot get there without losing control, and forward kinematics started
    from home finds a different pose with the same leg lengths.
    """
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    t = np.linspace(0.0, 1.0, samples + 1)[1:]

    def block(qb: NDArray[np.float64]) -> NDArray[np.bool_]:
        path = geometry.home_pose + t[None, :, None] * (qb - geometry.home_pose)[:, None, :]
        J = leg_jacobian_fast(geometry, path.reshape(-1, 6))
        # Exact answers; the SVD and determinant only where a certified bound cannot tell.
        ok, same_sign = condition_at_most(geometry, J, max_condition)
        return np.all((ok & same_sign).reshape(len(qb), samples), axis=1)

    # ``samples`` Jacobians per pose: in blocks, so that memory does not grow with N.
    return map_rows(block, q, size=max(_chunks.CHUNK_ROWS // samples, 1))


def check_measurements(geometry: HexapodGeometry, measurements: Any, *, source: str | None = None,
                       max_condition: float = 50.0) -> list[str]:
    """Warnings about a measurement set; returns the messages it warned.

    * duplicated poses (identical readings rows): they add no information and
      bias the fit towards that pose;
    * poses near a singularity (scaled leg-Jacobian condition number above
      ``max_condition``): their forward kinematics amplifies noise;
    * poses outside the workspace box (when the measurements are in the base frame).
    """
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics

    src = source or getattr(measurements, "source", None)
    msgs: list[str] = []
    s = np.asarray(measurements.readings)
    ids = list(measurements.ids)
    _, first, inverse, counts = np.unique(np.round(s, 12), axis=0, return_index=True,
                                          return_inverse=True, return_counts=True)
    dup_groups = [np.nonzero(inverse.ravel() == g)[0] for g in np.nonzero(counts > 1)[0]]
    if dup_groups:
        text = "; ".join(" = ".join(ids[k] for k in grp) for grp in dup_groups[:8])
        msgs.append(f"{sum(len(g) for g in dup_groups)} poses repeat the same readings ({text}): "
                    "they add no information and weigh that pose more; remove the copies or "
                    "measure other poses")
    fk = forward_kinematics(geometry, s, raise_on_failure=False)
    bad = np.nonzero(fk.condition > max_condition)[0]
    if bad.size:
        msgs.append(f"{bad.size} pose(s) near a singularity (leg Jacobian condition number above "
                    f"{max_condition:g}): {', '.join(ids[k] for k in bad[:10])}; their errors are "
                    "amplified, consider replacing them")
    if geometry.workspace is not None and geometry.instrument_T_base is None \
            and geometry.output_T_target is None:
        lim = geometry.workspace_absolute()
        out = np.any((fk.poses < lim[:, 0] - 1e-9) | (fk.poses > lim[:, 1] + 1e-9), axis=1)
        if np.any(out):
            rows = np.nonzero(out)[0]
            msgs.append(f"{rows.size} pose(s) outside the workspace box: "
                        f"{', '.join(ids[k] for k in rows[:10])}{' ...' if rows.size > 10 else ''}")
    for m in msgs:
        warn(f"{src}: {m}" if src else m)
    return msgs
