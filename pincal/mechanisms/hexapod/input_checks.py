"""Sanity checks of a hexapod geometry and of poses / readings against it.

These turn physically impossible or dangerous inputs into clear errors (or
warnings) before any computation silently produces a wrong number.
"""

from __future__ import annotations

from collections.abc import Sequence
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
    "home_outside_stroke",
    "check_plausibility",
    "MIN_JOINT_SEPARATION",
]

#: Two joints closer than this are treated as coincident [m].
MIN_JOINT_SEPARATION = 1e-4


def _rows(idx: NDArray[np.int64]) -> list[int]:
    return (np.asarray(idx) + 1).tolist()


# The joint circles of any hexapod built: from a micro-positioner's centimetre to a
# motion simulator's few metres (the seed hexapod's base: 3.7 m).
MIN_PLAUSIBLE_RADIUS = 5e-3
MAX_PLAUSIBLE_RADIUS = 50.0


def validate_geometry(geometry: HexapodGeometry, *, source: str | None = None,
                      home_in_stroke: str = "error") -> None:
    """Raise :class:`InputError` for a geometry no real hexapod can have.

    Checks: joint circles of a plausible size (5 mm to 50 m: a unit mix-up otherwise);
    distinct joints on the base and on the platform; joints not all
    collinear; positive leg lengths at home; the home pose non-singular; the
    home readings inside the stroke; the home pose inside the workspace box.
    ``home_in_stroke="warn"`` makes a home pose that needs a reading outside the
    stroke a warning (a calibrated geometry: its home is a reference pose, and the
    calibration may show the real robot cannot quite reach it).
    """
    src = source or geometry.name
    unit = (geometry.metadata.get("units") or {}).get("length")
    for what, pts in (("platform_joints", geometry.a_platform), ("base_joints", geometry.b_base)):
        radius = float(np.median(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
        if not MIN_PLAUSIBLE_RADIUS <= radius <= MAX_PLAUSIBLE_RADIUS:
            said = f" in the file's unit ({unit})" if unit else ""
            hint = ("millimetres written as metres" if radius > MAX_PLAUSIBLE_RADIUS
                    else "metres written as millimetres")
            raise InputError(
                f"{what}: the joints are {radius:.4g} m from their centre{said}; no hexapod "
                f"joint circle is below {MIN_PLAUSIBLE_RADIUS * 1e3:g} mm or above "
                f"{MAX_PLAUSIBLE_RADIUS:g} m: check units.length ({hint}?)", source=src)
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
    if geometry.stroke is not None:
        lo, hi = geometry.stroke
        message = home_outside_stroke(geometry)
        if message and home_in_stroke == "warn":
            warn(f"{src}: {message}")
        elif message:
            raise InputError(message + " (check leg_offsets, stroke and home_pose)", source=src)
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


def home_outside_stroke(geometry: HexapodGeometry) -> str:
    """Why a leg cannot reach the home pose within the stroke, or ``""``."""
    if geometry.stroke is None:
        return ""
    lo, hi = geometry.stroke
    s_home = geometry.readings_from_lengths(np.linalg.norm(geometry.home_leg_vectors(), axis=1))
    bad = np.where((s_home < lo - 1e-12) | (s_home > hi + 1e-12))[0]
    if not bad.size:
        return ""
    k = bad[0]
    return (f"leg {k + 1} cannot reach the home pose: it needs a reading of "
            f"{format_reading(geometry, s_home[k])}, outside the stroke "
            f"[{format_reading(geometry, lo, False)}, {format_reading(geometry, hi)}]")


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
        span = max(abs(lo), abs(hi), 1e-300)
        factor = float(np.max(np.abs(s))) / span
        hint = ""
        if factor > 20:
            hint = (f"; the readings reach {factor:.3g} times the stroke's limits: they are "
                    "likely in a smaller unit than their columns say (millimetres under _m "
                    "headers: a factor 1000; counts under _rev: the encoder's resolution")
            if geometry.readings_are_lengths:
                hint += ("; motor revolutions or encoder counts under a length header: declare "
                         "'actuators: {reading_unit: rev, gains: [...]}' in the geometry file")
            hint += ")"
        raise InputError(
            f"readings outside the stroke [{format_reading(geometry, lo, False)}, "
            f"{format_reading(geometry, hi)}] in rows "
            f"{rows[:10]}{'...' if len(rows) > 10 else ''} (first: row {r + 1}, leg {leg + 1}: "
            f"{format_reading(geometry, s[r, leg])}){hint}",
            source=source,
            row=int(r + 1),
            column=f"s{leg + 1}",
        )


#: Factors between two units a file is often written in by mistake, and what they mean.
_UNIT_FACTORS = (
    (1000.0, "metres written as millimetres (or mm under _m headers)"),
    (25.4, "inches and millimetres"),
    (180.0 / np.pi, "radians and degrees"),
    (10.0, "centimetres and millimetres"),
)


def _unit_causes(factor: float, what: str, geometry: HexapodGeometry) -> str:
    """The likely causes of ``what`` being ``factor`` times too large (or small)."""
    f = factor if factor >= 1 else 1.0 / factor
    for ref, text in _UNIT_FACTORS:
        if (what == "angles") != (text == "radians and degrees"):
            continue  # an angle is not off by a length ratio, nor a length by 57.3
        if abs(np.log(f / ref)) < np.log(1.15):
            return f"a factor {ref:.4g}: {what} in the wrong unit ({text})?"
    causes = f"a factor {f:.3g}, which is no common unit ratio"
    if what == "readings" and geometry.readings_are_lengths:
        causes += (": are the readings motor revolutions or encoder counts? then declare "
                   "'actuators: {reading_unit: rev, gains: [...]}' in the geometry file")
    elif what == "readings" and geometry.gains is not None:
        causes += ": are the actuator gains right (leg length per reading unit)?"
    return causes + "?"


def _spread(points: NDArray[np.float64]) -> float:
    """Median distance of points (N, 3) from their median: a robust size of a pose set."""
    return float(np.median(np.linalg.norm(points - np.median(points, axis=0), axis=1)))


def _umeyama(p: NDArray[np.float64], m: NDArray[np.float64]
             ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """Similarity fit ``m ≈ s R p + t`` of points (N, 3) (Umeyama): ``(s, R, t)``."""
    mp, mm = p.mean(axis=0), m.mean(axis=0)
    P0, M0 = p - mp, m - mm
    U, D, Vt = np.linalg.svd(M0.T @ P0 / len(p))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / np.mean(np.sum(P0**2, axis=1)))
    return s, R, mm - s * R @ mp


def _length_scale(geometry: HexapodGeometry, M: NDArray[np.float64], P: NDArray[np.float64],
                  target_free: bool
                  ) -> tuple[float | None, NDArray[np.float64] | None, float | None]:
    """The measured lengths per predicted length, and the measured point's offset.

    A similarity fit ``t_M ≈ s R p + t`` of the measured positions onto the measured
    point's predicted ones, ``p = R_P t_T + t_P`` (base frame), with the target offset
    ``t_T`` the geometry's or, with ``target_free``, fitted too (nonlinear least squares
    from the similarity fit at ``t_T = 0`` and, for full poses, from the closed-form
    frames of the measured rotations; the better fit wins). The instrument's placement
    ``R, t`` is free and the measured orientations enter no residual, so ``s``, the
    scale of the motions, is 1 when the position and reading units are right, whatever
    the instrument's placement (where the poses are is :func:`check_plausibility`'s
    offset check). Returns ``(s, output_T_target, rms)``, ``rms`` the fit's residual
    [m]; ``None`` for each when the data do not determine them. At most 2000 rows are
    used.
    """
    from scipy.optimize import least_squares

    from pincal.error_models.frames import initial_frames
    from pincal.rotations import pose_to_transform, so3_exp, so3_log

    T = np.zeros(6) if geometry.output_T_target is None else np.asarray(geometry.output_T_target,
                                                                          float)
    if len(P) > 2000:
        keep = np.linspace(0, len(P) - 1, 2000).astype(int)
        M, P = M[keep], P[keep]
    Rp, tp = pose_to_transform(P)
    tm = M[:, :3]
    try:
        with np.errstate(all="ignore"):
            p = np.einsum("nij,j->ni", Rp, T[:3]) + tp
            s, R, t = _umeyama(p, tm)
            if not target_free:
                rms = float(np.sqrt(np.mean(np.sum((s * p @ R.T + t - tm) ** 2, axis=1))))
                ok = np.isfinite(s) and s > 0
                return (float(s), T, rms) if ok else (None, None, None)

            def residual(x: NDArray[np.float64]) -> NDArray[np.float64]:
                p = np.einsum("nij,j->ni", Rp, x[7:10]) + tp
                return (np.exp(x[0]) * p @ so3_exp(x[1:4]).T + x[4:7] - tm).reshape(-1)

            starts = []
            s0, R0, t0 = _umeyama(tp, tm)
            if np.isfinite(s0) and s0 > 0:
                starts.append(np.r_[np.log(s0), so3_log(R0), t0, np.zeros(3)])
            if M.shape[1] == 6 and np.all(np.isfinite(M[:, 3:])):
                I1, T1 = initial_frames(M, P, instrument=True, target=True)
                R1, t1 = pose_to_transform(I1)
                starts.append(np.r_[0.0, so3_log(R1), t1, T1[:3]])
            best = None
            for x0 in starts:
                fit = least_squares(residual, x0, method="lm", max_nfev=400)
                if best is None or fit.cost < best.cost:
                    best = fit
    except (ValueError, np.linalg.LinAlgError):
        return None, None, None
    if best is None or not np.all(np.isfinite(best.x)):
        return None, None, None
    rms = float(np.sqrt(2 * best.cost / len(P)))
    return float(np.exp(best.x[0])), np.concatenate([best.x[7:10], T[3:]]), rms


def _chordal_mean(Ms: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation nearest (chordally) to the mean of rotations (N, 3, 3)."""
    U, _, Vt = np.linalg.svd(Ms.sum(axis=0))
    return U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def _rotation_fit_angles(R_m: NDArray[np.float64], R_p: NDArray[np.float64]
                         ) -> NDArray[np.float64]:
    """Per pose, the angle [rad] left by the best fit ``R_m ≈ R_I R_p R_T`` of measured
    rotations onto predicted ones, the instrument's and the target's rotations free (an
    initial ``R_I`` from the relative rotations' axes, then alternating chordal means):
    small whatever the frames when the orientation columns mean what they say."""
    from pincal.rotations import so3_log
    a = so3_log(R_p @ np.swapaxes(R_p[:1], 1, 2))
    b = so3_log(R_m @ np.swapaxes(R_m[:1], 1, 2))
    keep = np.linalg.norm(a, axis=1) > 1e-6
    if np.count_nonzero(keep) >= 2:
        U, _, Vt = np.linalg.svd(a[keep].T @ b[keep])
        R_I = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
    else:
        R_I = np.eye(3)
    for _ in range(15):
        R_T = _chordal_mean(np.swapaxes(R_p, 1, 2) @ R_I.T[None] @ R_m)
        R_I = _chordal_mean(R_m @ np.swapaxes(R_p @ R_T[None], 1, 2))
    E = R_I[None] @ R_p @ R_T[None]
    return np.linalg.norm(so3_log(np.swapaxes(E, 1, 2) @ R_m), axis=1)


def _reinterpretations(M_rpy: NDArray[np.float64], fmt: str
                       ) -> dict[str, NDArray[np.float64]]:
    """What orientation columns of format ``fmt`` (read as the rotations ``M_rpy``) could
    have meant instead -- the conventions users confuse: a description per alternative,
    with the rotations it gives (N, 3, 3). Free frames absorb some of them alike (a sign
    flip of roll or of yaw), so several may fit equally well."""
    from scipy.spatial.transform import Rotation

    from pincal.rotations import rpy_to_matrix, so3_exp, so3_log

    R = rpy_to_matrix(M_rpy)
    out = {"the inverse rotations (the instrument in the platform's frame)": np.swapaxes(R, 1, 2)}
    if fmt == "orientation":
        abc = M_rpy
        out["Euler angles about the moving axes (R = Rx(roll) Ry(pitch) Rz(yaw))"] = \
            Rotation.from_euler("XYZ", abc).as_matrix()
        out["the angles in the other order (yaw, pitch, roll)"] = rpy_to_matrix(abc[:, ::-1])
        out["a rotation vector (rx, ry, rz)"] = so3_exp(abc)
        for k, name in enumerate(("roll", "pitch", "yaw")):
            flip = abc.copy()
            flip[:, k] *= -1
            out[f"{name} of the opposite sign"] = rpy_to_matrix(flip)
    elif fmt == "rotation_vector":
        rv = so3_log(R)
        out["roll, pitch, yaw (Euler angles), not a rotation vector"] = rpy_to_matrix(rv)
        out["Euler angles about the moving axes (R = Rx Ry Rz)"] = \
            Rotation.from_euler("XYZ", rv).as_matrix()
    elif fmt == "quaternion":
        q = Rotation.from_matrix(R).as_quat()  # x y z w
        wxyz = np.c_[q[:, 3], q[:, :3]]  # as the columns qw qx qy qz hold them
        # the columns held x y z w (scalar last) under qw qx qy qz headers
        out["quaternions written scalar-last (x, y, z, w) under the qw, qx, qy, qz headers"] = \
            Rotation.from_quat(wxyz).as_matrix()
    return out


def _orientation_columns(units: dict[str, Any]) -> tuple[str, str]:
    """The orientation format of a measurement file and its columns as the user wrote them."""
    fmt = units.get("orientation_format", "orientation")
    if fmt == "orientation":
        return fmt, ", ".join(f"{c}_{units.get('orientation', '<unit>')}"
                              for c in ("roll", "pitch", "yaw"))
    if fmt == "rotation_vector":
        return fmt, ", ".join(f"{c}_{units.get('rotation_vector', '<unit>')}"
                              for c in ("rx", "ry", "rz"))
    if fmt == "quaternion":
        return fmt, "qw, qx, qy, qz"
    return fmt, fmt


# A wrong orientation convention leaves >= 2 deg (median) on the nominal seed hexapod
# with its paper's error tables, instruments anywhere; right conventions leave 0.007-0.04
# deg, 0.65-0.8 deg with 0.5 deg of orientation noise (docs/campaigns.md,
# "Orientation conventions").
# Refused: more than 0.5 deg left and an alternative 5x better, or more than 0.1 deg (a
# rotation vector read as angles at 10 deg tilts: 0.26 deg) and one 20x better. Noise
# alone makes no alternative fit better than the truth.
CONVENTION_TIERS = ((0.5, 5.0), (0.1, 20.0))
CONVENTION_WARN_DEG = 2.0


def _check_orientation_convention(M: NDArray[np.float64], P: NDArray[np.float64],
                                  units: dict[str, Any], src: str | None) -> None:
    """Refuse orientation columns that mean another convention than their headers say.

    The measured rotations are fitted onto the predicted ones with the instrument's and
    the target's rotations free (:func:`_rotation_fit_angles`); a geometric error of a
    few millimetres, noise or any frame leaves a small angle, a wrong convention (Euler
    angles about the moving axes, angles in reverse order, a sign, a rotation vector read
    as angles, a quaternion's scalar last) tenths of a degree to degrees. When the declared
    reading leaves more than 0.5 deg (median) and one of the usual alternatives fits at
    least 5 times better (more than 0.1 deg, 20 times better), the data are refused
    naming it; a poor fit without a better alternative is a warning.
    """
    if len(M) > 2000:
        keep = np.linspace(0, len(M) - 1, 2000).astype(int)
        M, P = M[keep], P[keep]
    from pincal.rotations import rpy_to_matrix

    R_p = rpy_to_matrix(P[:, 3:])
    with np.errstate(all="ignore"):
        declared = float(np.median(_rotation_fit_angles(rpy_to_matrix(M[:, 3:]), R_p)))
    if not np.isfinite(declared) or declared <= np.radians(min(t[0] for t in CONVENTION_TIERS)):
        return
    fmt, cols = _orientation_columns(units)
    alts: dict[str, float] = {}
    with np.errstate(all="ignore"):
        for name, R_alt in _reinterpretations(M[:, 3:], fmt).items():
            alts[name] = float(np.median(_rotation_fit_angles(R_alt, R_p)))
    best = min(alts.values()) if alts else np.inf
    if np.isfinite(best) and any(declared > np.radians(lo) and best * f < declared
                                 for lo, f in CONVENTION_TIERS):
        fits = [k for k, v in alts.items() if v <= 2 * best]
        raise InputError(
            f"implausible orientations: read as their headers say ({cols}), the measured "
            f"rotations fit the forward kinematics of the readings to only "
            f"{np.degrees(declared):.3g} deg (median, the instrument's and target's rotations "
            f"free), but read as {' or as '.join(fits)} they fit to "
            f"{np.degrees(best):.3g} deg: the file's orientation convention is not pincal's "
            "(roll, pitch, yaw about the fixed x, y, z axes: R = Rz(yaw) Ry(pitch) Rx(roll); "
            "quaternions scalar first; the platform's rotation in the instrument's frame). "
            "Convert the orientations, or give positions only", source=src,
            column=cols.split(",")[0].strip())
    if declared > np.radians(CONVENTION_WARN_DEG):
        warn(f"{src or 'measurements'}: the measured rotations fit the forward kinematics of "
             f"the readings to only {np.degrees(declared):.3g} deg (median, whatever the "
             f"instrument's and target's rotations), and no usual convention fits better: "
             f"noisy orientations, or a convention pincal does not know (columns {cols})?")


def check_plausibility(geometry: HexapodGeometry, measurements: Any, *,
                       unknown_frames: Sequence[str] = (), source: str | None = None,
                       tolerance: float = 1.5) -> None:
    """Refuse measurements that cannot be what their readings give on ``geometry``.

    Before any fit, the measured poses are compared with the forward kinematics of the
    readings on the (nominal) geometry through quantities no instrument frame and no
    millimetre-size geometric error can change by much: the spread of the measured
    positions (the median distance from their median) against that of the predicted
    positions of the measured point (through the geometry's target frame, or, when the
    target is unknown, a closed-form estimate of it from the data), and each pose's
    rotation angle relative to a reference pose against the predicted one (invariant to
    the instrument and target frames). A ratio beyond ``tolerance`` (either way) is an
    error naming the file, the columns and the likely cause -- a factor 1000 (m vs mm),
    25.4 (inches), 57.3 (rad vs deg), a missing actuator gain. With known frames, poses
    measured far from where the readings put the target are an error too (measured in
    the instrument's own frame without ``--unknown-frames instrument``?).
    """
    from pincal.error_models.frames import observed_poses
    from pincal.mechanisms.hexapod.kinematics import forward_kinematics
    from pincal.rotations import rpy_to_matrix, so3_log

    src = source or getattr(measurements, "source", None)
    units = dict(getattr(measurements, "units", {}) or {})
    pos_cols = ", ".join(f"{c}_{units.get('position', '<unit>')}" for c in "xyz")
    read_cols = f"s1..s6 ({units.get('readings', geometry.reading_unit_si)})"
    n = len(measurements)
    if n < 4:
        return
    fk = forward_kinematics(geometry, measurements.readings, raise_on_failure=False)
    failed = int(np.count_nonzero(~fk.converged))
    if failed > 0.2 * n:
        raise InputError(
            f"the forward kinematics of the readings ({read_cols}) fails at {failed} of {n} rows "
            "on the nominal geometry: the readings cannot be leg readings of this robot -- in "
            "another unit than their columns say, or of another robot?", source=src)
    ok = fk.converged
    P = fk.poses[ok]
    M = measurements.poses[ok]
    target_free = "target" in unknown_frames
    scale, T, rms = _length_scale(geometry, M, P, target_free)
    if scale is not None and not target_free and (
            not 1.0 / tolerance <= scale <= tolerance or rms > 0.005):
        # A measured point off the platform where the geometry does not say so?
        s2, T2, rms2 = _length_scale(geometry, M, P, True)
        if s2 is not None and 1.0 / tolerance <= s2 <= tolerance and rms2 < 0.1 * rms:
            raise InputError(
                "the measured point is not where the geometry's target frame puts it: the "
                f"measured positions move {scale:.4g} times as far as the readings predict for "
                f"it ({rms * 1e3:.3g} mm RMS off a rigid fit), {s2:.4g} times for a point "
                f"{np.linalg.norm(T2[:3]) * 1e3:.4g} mm from the platform's origin "
                f"({rms2 * 1e3:.3g} mm RMS); identify it with --unknown-frames target (or give "
                "the geometry its output_T_target)", source=src, column=pos_cols.split(",")[0])
    # The measured point's predicted positions (base frame): the spread of a target held
    # off the platform's origin includes the platform's rotations over that lever.
    motion = _spread(P[:, :3] if T is None else observed_poses(P, None, T)[:, :3])
    seen = _spread(M[:, :3])
    workspace = None if geometry.workspace is None else \
        float(np.linalg.norm(geometry.workspace[:3, 1] - geometry.workspace[:3, 0]))
    if motion > 1e-3 or seen > 1e-3:
        ratio = seen / max(motion, 1e-12) if scale is None else scale
        if not 1.0 / tolerance <= ratio <= tolerance:
            # Which side is implausible: compare both with the workspace's size.
            if workspace is not None and seen > 3 * workspace:
                what, cols = "the measured positions", pos_cols
            elif workspace is not None and motion < workspace / 300 and seen > motion:
                what, cols = "the readings", read_cols
            elif workspace is not None and motion > 3 * workspace:
                what, cols = "the readings", read_cols
            else:
                what, cols = "the measured positions or the readings", f"{pos_cols}; {read_cols}"
            if what == "the measured positions or the readings":
                cause = (_unit_causes(ratio, "positions", geometry).rstrip("?")
                         + "; or, for the readings, " + _unit_causes(ratio, "readings", geometry))
            else:
                cause = _unit_causes(ratio, "readings" if what == "the readings" else "positions",
                                     geometry)
            how = ("spread" if scale is None else
                   "are, fitted with the unknown frames free,")
            raise InputError(
                f"implausible measurements: the measured positions {how} {ratio:.4g} times as "
                f"far as the forward kinematics of the readings on the nominal geometry "
                f"predicts (spread {seen * 1e3:.4g} mm vs {motion * 1e3:.4g} mm, median distance "
                f"from the median pose); check {what} (columns {cols}): {cause}",
                source=src, column=cols.split(",")[0].split(";")[0].strip())
    if not measurements.position_only:
        R_m, R_p = rpy_to_matrix(M[:, 3:]), rpy_to_matrix(P[:, 3:])
        k0 = int(np.argmin(np.linalg.norm(P[:, :3] - np.median(P[:, :3], axis=0), axis=1)))
        ang_m = np.linalg.norm(so3_log(R_m @ R_m[k0].T), axis=1)
        ang_p = np.linalg.norm(so3_log(R_p @ R_p[k0].T), axis=1)
        use = ang_p > np.radians(0.5)
        if np.count_nonzero(use) >= 3:
            ratio = float(np.median(ang_m[use]) / np.median(ang_p[use]))
            if not 1.0 / tolerance <= ratio <= tolerance:
                fmt = units.get("orientation_format", "orientation")
                cols = (", ".join(f"{c}_{units.get('orientation', '<unit>')}"
                                  for c in ("roll", "pitch", "yaw"))
                        if fmt == "orientation" else
                        ", ".join(f"{c}_{units.get('rotation_vector', '<unit>')}"
                                  for c in ("rx", "ry", "rz"))
                        if fmt == "rotation_vector" else fmt)
                cause = _unit_causes(ratio, "angles", geometry)
                raw = np.abs(measurements.poses[:, 3:])
                in_rad = units.get("rotation_vector" if fmt == "rotation_vector"
                                   else "orientation") == "rad"
                if in_rad and ratio > tolerance and "57.3" not in cause:
                    cause = (cause.rstrip("?") + "; or degrees written as radians: their angles "
                             "wrap around, so the ratio need not be 57.3?")
                if fmt == "orientation" and in_rad and (
                        np.max(raw[:, 1]) > np.pi / 2 + 1e-6 or np.max(raw) > np.pi + 1e-6):
                    # Degrees under _rad headers wrap around: the ratio is no clean 57.3.
                    cause = (f"angles up to {np.max(raw):.4g} under _rad headers, beyond the "
                             "range of roll, pitch and yaw in radians (pitch within ±1.571): "
                             "degrees written as radians (a factor 57.3)?")
                raise InputError(
                    f"implausible measurements: the measured orientations turn {ratio:.4g} times "
                    "as far (median angle from a central pose) as the forward kinematics of the "
                    f"readings predicts; check the orientation columns ({cols}): " + cause,
                    source=src, column=cols.split(",")[0].strip())
        _check_orientation_convention(M, P, units, src)
    if "instrument" not in unknown_frames and (T is not None or "target" not in unknown_frames):
        pred = observed_poses(P, geometry.instrument_T_base, T)
        off = float(np.median(np.linalg.norm(M[:, :3] - pred[:, :3], axis=1)))
        limit = max(0.05, 0.2 * (workspace or 0.0))
        if off > limit:
            raise InputError(
                f"the measured positions are {off * 1e3:.4g} mm (median) from where the readings "
                "put the target on the nominal geometry, far more than geometric errors can "
                "explain: are they measured in the instrument's own frame? Then identify it "
                "with --unknown-frames instrument (and target, if the measured point is not the "
                "platform's origin)", source=src, column=pos_cols.split(",")[0])


def check_poses_in_workspace(
    geometry: HexapodGeometry,
    poses: ArrayLike,
    *,
    source: str | None = None,
    strict: bool = False,
    tol: float = 1e-9,
    units: tuple[str, str] | None = None,
) -> NDArray[np.bool_]:
    """Flag poses outside the workspace box; warn (or raise if ``strict``). Returns the mask.

    The message gives the offending coordinate relative to the home pose, as the geometry
    file defines the workspace, in ``units`` (length, angle; default the geometry file's).
    """
    from pincal.units import from_si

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
        if units is None:
            u = geometry.metadata.get("units") or {"length": "mm", "angle": "deg"}
            units = (u["length"], u["angle"])
        unit = units[0] if c < 3 else units[1]
        rel = from_si(q[r, c] - geometry.home_pose[c], unit)
        lo, hi = (from_si(v, unit) for v in geometry.workspace[c])
        msg = (
            f"{int(mask.sum())} pose(s) outside the workspace, rows {rows[:10]}"
            f"{'...' if len(rows) > 10 else ''} (first: row {r + 1}, {POSE_NAMES[c]} "
            f"{rel:+.6g} {unit} from home, outside the workspace [{lo:.6g}, {hi:.6g}] {unit} "
            "relative to home)"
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
        if len(dup_groups) > 8:  # say what was left out, not a list that looks complete
            text += f"; and {len(dup_groups) - 8} more group(s) of the same kind"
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
