"""Command correction for controllers that keep their nominal model.

Many controllers cannot load new kinematic parameters: their inverse
kinematics is fixed in firmware. A calibration is then used by changing what is
*commanded*. For a desired pose ``q_d`` (in the calibrated model's base frame)
the real robot needs the actuator readings ``s = IK_calibrated(q_d)``; the
controller produces ``IK_nominal(q_cmd)``, so the pose to command is

    q_cmd = FK_nominal(IK_calibrated(q_d))

(:func:`compensate`). Both kinematics come from the robot's mechanism
(:class:`~pincal.mechanisms.Mechanism`), so every mechanism pincal knows is
compensated the same way. The result is checked before it is returned: the
controller's own inverse kinematics of each command gives the readings back,
and the calibrated forward kinematics of those readings (from the home pose,
as the robot moves) is the desired pose; a pose that fails either check is an
error naming its row, as is a desired pose whose readings leave the stroke or
whose command leaves the controller's workspace box.

For controllers that take only a correction table, :func:`correction_grid`
samples the correction ``q_cmd - q_d`` (pose coordinates) on a regular grid
over the workspace box and states how far multilinear interpolation between
the nodes can be from the exact correction (see :class:`CorrectionGrid`).

Units: SI (m, rad) in every argument and result.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal.exceptions import (
    ConvergenceError,
    InputError,
    NumericalError,
    SingularityError,
    UsageError,
    warn,
)
from pincal.mechanisms import Mechanism, mechanism, mechanism_of

__all__ = [
    "Compensation",
    "CorrectionGrid",
    "compensate",
    "correction_grid",
    "POSE_COORDINATES",
    "CHECK_TOLERANCE",
    "SLIGHTLY_OUTSIDE",
    "GRID_SAFETY",
]

Array = NDArray[np.float64]

POSE_COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
#: A command is accepted when the calibrated robot, driven by the controller's readings for
#: it, reaches the desired pose within this [m, rad] (a pose on another assembly branch or a
#: failed solve misses by millimetres).
CHECK_TOLERANCE = 1e-8

#: A command outside the controller's workspace box by at most this fraction of the box's
#: width in that coordinate, for a desired pose inside the box, is a warning, not an error:
#: a design puts poses on the box's faces, and any correction moves half of them out.
SLIGHTLY_OUTSIDE = 0.01
#: The sampled range of each second derivative is widened by ``GRID_SAFETY - 1`` times its
#: magnitude on both sides before it enters the grid's error bound (the samples may miss the
#: extremes between them; on the paper's robot with Table 2-5 and random errors they missed
#: them by at most 3.5 % against 30,000 finer stencils; see :class:`CorrectionGrid`).
GRID_SAFETY = 1.25
#: Grids larger than this are refused (each node is a row of the table).
MAX_GRID_NODES = 2_000_000
_CHUNK = 200_000


# --------------------------------------------------------------------------- the models


@dataclass(frozen=True)
class _Models:
    mech: Mechanism
    calibrated: Any
    controller: Any


def _models(calibration: Any, controller: Any) -> _Models:
    """The calibrated robot, the controller's robot and their mechanism."""
    from pincal.calibration import Calibration

    if isinstance(calibration, Calibration):
        mech = mechanism(calibration.mechanism)
        calibrated = calibration.require_geometry("compensate")
        if controller is None:
            controller = calibration.nominal
        if calibration.problems:
            warn("compensating with a calibration that should not be deployed: "
                 + "; ".join(calibration.problems))
    else:
        mech = mechanism_of(calibration)
        calibrated = calibration
        if controller is None:
            raise UsageError("compensate: give controller= (the geometry the controller uses) "
                             "with a bare robot; a Calibration brings its nominal robot")
    if isinstance(controller, (str, os.PathLike)):
        controller = mech.load(controller)
    if mechanism_of(controller) is not mech:
        raise UsageError(f"controller: a {mechanism_of(controller).name} robot cannot command a "
                         f"{mech.name} robot")
    ua = getattr(calibrated, "reading_unit_si", None)
    uc = getattr(controller, "reading_unit_si", None)
    if ua != uc:
        raise UsageError(f"controller {getattr(controller, 'name', '')!r} reads its actuators in "
                         f"{uc!r}, the calibrated robot in {ua!r}: the controller's readings would "
                         "not mean the same motion")
    return _Models(mech, calibrated, controller)


def _rows(mask_or_idx: NDArray[Any]) -> list[int]:
    idx = np.asarray(mask_or_idx)
    if idx.dtype == bool:
        idx = np.nonzero(idx)[0]
    return (idx + 1).tolist()


def _rows_text(rows: list[int], limit: int = 10) -> str:
    return f"{rows[:limit]}{'...' if len(rows) > limit else ''}"


def _reading_text(robot: Any, value: float) -> str:
    unit = getattr(robot, "reading_unit_si", "m")
    return f"{value * 1e3:.4f} mm" if unit == "m" else f"{value:.6g} {unit}"


def _pose_text(q: Array, columns: Sequence[str] | None) -> str:
    """One desired pose as the file's columns name it (``x_mm = 12.5, ...``), or in SI."""
    from pincal.units import from_si

    if columns is None:
        return "(" + ", ".join(f"{c} = {v:.9g}" for c, v in zip(POSE_COORDINATES, q)) + ") [m, rad]"
    parts = []
    for name, v in zip(columns, q):
        unit = name.rsplit("_", 1)[1] if "_" in name else ""
        try:
            parts.append(f"{name} = {float(from_si(v, unit)):.9g}")
        except Exception:  # noqa: BLE001 - an odd name: say it in SI
            parts.append(f"{name} = {v:.9g} (SI)")
    return ", ".join(parts)


def _excursion_text(coordinate: int, value: float) -> str:
    return f"{value * 1e3:.4g} mm" if coordinate < 3 else f"{math.degrees(value):.4g} deg"


def _as_poses(poses: ArrayLike, source: str | None) -> Array:
    q = np.asarray(poses, dtype=float)
    if q.ndim == 1:
        q = q[None, :]
    if q.ndim != 2 or q.shape[1] != 6:
        raise InputError(f"poses: expected shape (N, 6) [m, rad], got {np.shape(poses)}",
                         source=source)
    bad = ~np.all(np.isfinite(q), axis=1)
    if np.any(bad):
        raise InputError(f"poses: non-finite values in rows {_rows_text(_rows(bad))}",
                         source=source)
    return q


def _check_readings(models: _Models, readings: Array, source: str | None,
                    q: Array | None = None, columns: Sequence[str] | None = None) -> None:
    """Readings the real robot needs must be within both robots' actuator limits."""
    for who, robot in (("the actuators' stroke", models.calibrated),
                       ("the controller's stroke", models.controller)):
        lim = models.mech.reading_limits(robot)
        if lim is None:
            continue
        out = (readings < lim[:, 0] - 1e-9) | (readings > lim[:, 1] + 1e-9)
        if np.any(out):
            r, leg = (int(v) for v in np.argwhere(out)[0])
            rows = _rows(np.any(out, axis=1))
            pose = "" if q is None else f"desired {_pose_text(q[r], columns)}, "
            raise InputError(
                f"{len(rows)} desired pose(s) need actuator readings outside {who} "
                f"[{_reading_text(robot, lim[leg, 0])}, {_reading_text(robot, lim[leg, 1])}], "
                f"rows {_rows_text(rows)} (first: row {r + 1}, {pose}actuator {leg + 1} "
                f"(s{leg + 1}) at {_reading_text(robot, readings[r, leg])}); the robot cannot "
                "reach them", source=source, row=r + 1)


def _forward(models: _Models, robot: Any, readings: Array, what: str,
             source: str | None, q: Array | None = None,
             columns: Sequence[str] | None = None) -> Array:
    def first(err: Any) -> str:
        rows = list(getattr(err, "rows", None) or [])
        if q is None or not rows or not 1 <= int(rows[0]) <= len(q):
            return ""
        return f"; first: row {int(rows[0])}, desired {_pose_text(q[int(rows[0]) - 1], columns)}"

    try:
        return models.mech.forward_kinematics(robot, readings)
    except SingularityError as err:
        raise SingularityError(f"{source + ': ' if source else ''}{what}: {err}{first(err)}",
                               rows=err.rows, condition=err.condition) from None
    except ConvergenceError as err:
        raise ConvergenceError(f"{source + ': ' if source else ''}{what}: {err}{first(err)}",
                               rows=err.rows) from None


def _raw_correction(models: _Models, poses: Array) -> Array:
    """``FK_controller(IK_calibrated(q)) - q`` without the checks (for sampling)."""
    s = models.mech.inverse_kinematics(models.calibrated, poses)
    return models.mech.forward_kinematics(models.controller, s) - poses


# --------------------------------------------------------------------------- single poses


@dataclass(frozen=True, eq=False)
class Compensation:
    """Commands for a nominal controller (:func:`compensate`), SI units.

    Attributes
    ----------
    desired:
        (N, 6) the desired poses ``[x, y, z, roll, pitch, yaw]`` in the calibrated
        model's base frame [m, rad].
    commands:
        (N, 6) the poses to command to the controller [m, rad].
    readings:
        (N, k) the actuator readings both the real robot needs and the controller
        produces for the commands (the robot's reading unit, lengths in m).
    correction:
        (N, 6) ``commands - desired``, coordinate by coordinate [m, rad] (what a
        correction table adds).
    position_correction, rotation_correction:
        (N,) size of each correction: the distance between the commanded and the
        desired platform origin [m], and the angle of ``R_cmd R_desired^T`` [rad].
    outside_workspace:
        (N,) whether the command is outside the controller's workspace box.
    check_error:
        The largest position [m] and rotation [rad] difference between the desired
        poses and the calibrated robot's forward kinematics of the controller's
        readings for the commands (the model's own round trip; ``CHECK_TOLERANCE``
        at most).
    controller, calibrated:
        Names of the controller's robot and of the calibrated robot.
    """

    desired: Array
    commands: Array
    readings: Array
    outside_workspace: NDArray[np.bool_]
    check_error: tuple[float, float]
    controller: str = ""
    calibrated: str = ""

    @property
    def correction(self) -> Array:
        return self.commands - self.desired

    @property
    def position_correction(self) -> Array:
        return np.linalg.norm(self.commands[:, :3] - self.desired[:, :3], axis=1)

    @property
    def rotation_correction(self) -> Array:
        from pincal.rotations import pose_error

        return np.linalg.norm(pose_error(self.commands, self.desired)[:, 3:], axis=1)

    def __len__(self) -> int:
        return len(self.desired)

    def summary(self) -> str:
        """A few lines for a terminal (mm, deg)."""
        p, r = self.position_correction, np.degrees(self.rotation_correction)
        lines = [
            f"{len(self)} command(s) for controller {self.controller!r} (calibrated robot "
            f"{self.calibrated!r})",
            f"correction: position max {p.max(initial=0) * 1e3:.4f} mm, RMS "
            f"{np.sqrt(np.mean(p ** 2)) * 1e3 if len(p) else 0:.4f} mm; rotation max "
            f"{r.max(initial=0):.5f} deg, RMS {np.sqrt(np.mean(r ** 2)) if len(r) else 0:.5f} deg",
            f"check: the calibrated robot reaches the desired poses to "
            f"{self.check_error[0]:.2g} m / {self.check_error[1]:.2g} rad",
        ]
        n_out = int(np.sum(self.outside_workspace))
        if n_out:
            lines.append(f"{n_out} command(s) outside the controller's workspace box")
        return "\n".join(lines)


def compensate(calibration: Any, poses: ArrayLike, *, controller: Any = None,
               outside_workspace: str = "error", source: str | None = None,
               columns: Sequence[str] | None = None) -> Compensation:
    """The poses to command to a controller that keeps its nominal model, so that the real
    robot reaches ``poses``: ``q_cmd = FK_controller(IK_calibrated(q))``.

    Parameters
    ----------
    calibration:
        A :class:`~pincal.calibration.Calibration` (its calibrated robot is the real one,
        its nominal robot the controller's, unless ``controller`` is given), or a robot
        (then ``controller`` is required).
    poses:
        (N, 6) desired poses ``[x, y, z, roll, pitch, yaw]`` [m, rad] in the calibrated
        model's base frame (when the calibration identified the instrument frame, the
        gauge-fixed base frame: the one in which the calibrated base joints best match the
        nominal ones).
    controller:
        The geometry the controller uses (a robot, a geometry file or a preset name).
    outside_workspace:
        What a command outside the controller's workspace box is: ``"error"`` (an
        :class:`~pincal.exceptions.InputError` naming the rows), ``"warn"`` or ``"allow"``.
        With ``"error"``, a command outside by at most :data:`SLIGHTLY_OUTSIDE` of the
        box's width, for a desired pose inside the box (a pose a design put on a face of
        the box, moved out by its correction), is a warning naming the rows and how far.
    source:
        Where the poses come from (named in messages).
    columns:
        The six pose column names of the file, with units (``x_mm``, ..., ``yaw_deg``):
        messages give the desired pose of the first offending row in them.

    Raises
    ------
    InputError
        A desired pose needs readings outside the stroke (of the robot or of the
        controller), a command is outside the workspace box (``outside_workspace="error"``),
        or a desired pose is not reached from home without crossing a singularity.
    SingularityError, ConvergenceError
        The controller's forward kinematics has no trustworthy solution for some rows.
    """
    if outside_workspace not in ("error", "warn", "allow"):
        raise UsageError(f"outside_workspace={outside_workspace!r}: valid: error, warn, allow")
    return _compensate(_models(calibration, controller), _as_poses(poses, source),
                       outside_workspace, source, columns)


def _compensate(models: _Models, q: Array, outside_workspace: str,
                source: str | None, columns: Sequence[str] | None = None) -> Compensation:
    mech = models.mech
    s = mech.inverse_kinematics(models.calibrated, q)
    _check_readings(models, s, source, q, columns)
    cmd = _forward(models, models.controller, s, "the controller's forward kinematics of the "
                   "readings the desired poses need", source, q, columns)
    # Checks: the controller turns each command back into the same readings, and the real
    # (calibrated) robot, moving from home, arrives at the desired pose with them.
    s_back = mech.inverse_kinematics(models.controller, cmd)
    reached = _forward(models, models.calibrated, s_back, "the calibrated robot at the "
                       "controller's readings", source, q, columns)
    from pincal.rotations import pose_error

    e = pose_error(reached, q)
    ep, er = np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e[:, 3:], axis=1)
    bad = ~((ep <= CHECK_TOLERANCE) & (er <= CHECK_TOLERANCE))
    if np.any(bad):
        rows = _rows(bad)
        k = rows[0] - 1
        raise InputError(
            f"{len(rows)} desired pose(s) are not reached from the home pose without crossing a "
            f"singularity (or lie too near one), rows {_rows_text(rows)} (first: row {k + 1}, "
            f"desired {_pose_text(q[k], columns)}: the robot would arrive "
            f"{ep[k] * 1e3:.4g} mm / {np.degrees(er[k]):.4g} deg away); "
            "give poses on the robot's working branch", source=source, row=k + 1)
    outside = np.zeros(len(q), dtype=bool)
    box = mech.workspace_box(models.controller)
    if box is not None:
        # How far each command is beyond the box, per coordinate (0 inside) [m, rad].
        beyond = np.maximum(box[:, 0] - cmd, cmd - box[:, 1])
        out = beyond > 1e-9
        outside = np.any(out, axis=1)
        if np.any(outside) and outside_workspace != "allow":
            desired_out = np.any((q < box[:, 0] - 1e-9) | (q > box[:, 1] + 1e-9), axis=1)
            slack = SLIGHTLY_OUTSIDE * (box[:, 1] - box[:, 0])
            far = outside & (desired_out | np.any(beyond > slack + 1e-12, axis=1))
            slight = outside & ~far
            name = (lambda c: POSE_COORDINATES[c] if columns is None else columns[c])  # noqa: E731
            if np.any(slight):
                rows = _rows(slight)
                worst = np.where(out & slight[:, None], beyond, 0.0).max(axis=0)
                how = ", ".join(f"{name(c)} by up to {_excursion_text(c, worst[c])}"
                                for c in range(6) if worst[c] > 0)
                msg = (f"{len(rows)} command(s) slightly outside the controller's workspace "
                       f"box, rows {_rows_text(rows)}: {how} (at most {SLIGHTLY_OUTSIDE:.0%} "
                       "of the box's width; their desired poses are inside it and the "
                       "correction moves them out). The readings are within the stroke; a "
                       "controller that enforces the box itself will refuse these rows")
                warn(f"{source}: {msg}" if source else msg)
            if np.any(far):
                r, c = (int(v) for v in np.argwhere(out & far[:, None])[0])
                rows = _rows(far)
                n_d = int(np.sum(desired_out & far))
                msg = (f"{len(rows)} command(s) outside the controller's workspace box, rows "
                       f"{_rows_text(rows)} (first: row {r + 1}, {name(c)}: the command is "
                       f"{_excursion_text(c, beyond[r, c])} beyond the box, desired "
                       f"{_pose_text(q[r], columns)})"
                       + (f"; {n_d} of them are desired poses outside the box already" if n_d
                          else f"; the correction moves them out by more than "
                          f"{SLIGHTLY_OUTSIDE:.0%} of the box's width: give poses further "
                          "inside, or widen the controller's workspace if the robot allows it"))
                if outside_workspace == "error":
                    raise InputError(msg, source=source, row=r + 1, column=name(c))
                warn(f"{source}: {msg}" if source else msg)
    return Compensation(
        desired=q, commands=cmd, readings=s, outside_workspace=outside,
        check_error=(float(ep.max(initial=0.0)), float(er.max(initial=0.0))),
        controller=str(getattr(models.controller, "name", "")),
        calibrated=str(getattr(models.calibrated, "name", "")))


# --------------------------------------------------------------------------- correction grid


@dataclass(frozen=True, eq=False)
class CorrectionGrid:
    """The correction ``q_cmd - q_d`` sampled on a regular grid over the workspace box.

    A controller that accepts a correction table commands
    ``q_d + interpolate(q_d)``, interpolating each of the six coordinates
    multilinearly between the 2^6 nodes of the cell holding ``q_d``.

    The error of that interpolation is *bounded*, not only sampled.
    Multilinear interpolation is a product of one-dimensional linear
    interpolations, each an average of node values, so the error of every
    correction component ``c`` at a pose in a cell is

        f_c - I f_c = - sum_k t_k (1 - t_k) h_k^2 / 2 * (an average of d^2 f_c / d q_k^2
                                                         over the cell)

    (``h_k`` the spacing along coordinate ``k``, ``t_k`` in [0, 1] the position
    in the cell), and so lies in ``[-sum_k h_k^2/8 max(0, M_k),
    sum_k h_k^2/8 max(0, -m_k)]`` for ``m_k <= d^2 f_c / d q_k^2 <= M_k``: the
    classical ``sum_k h_k^2/8 max |d^2 f_c / d q_k^2|``, but crediting second
    derivatives of opposite signs along different axes. The second derivatives'
    ranges are estimated from second differences (each equal to the second
    derivative at some point of its stencil): along every axis of the grid
    itself, and at the corners, edges, faces and centre of the box (a 3^6
    factorial) and at random poses with stencils of half a spacing. Each
    sampled range is widened on both sides by ``GRID_SAFETY - 1`` times its
    magnitude (the samples may miss the extremes between them); the bound is
    rigorous for second derivatives inside the widened ranges. ``error_bound``
    is this bound, raised to the largest error measured at ``n_test`` random
    poses should that ever be larger.

    Attributes
    ----------
    axes:
        The six node coordinates ``x, y, z`` [m] and ``roll, pitch, yaw`` [rad].
    corrections:
        (n_x, ..., n_yaw, 6) the correction at each node [m, rad].
    error_bound:
        (6,) the bound on the interpolation error of each correction component [m, rad].
    error_measured:
        (6,) the largest interpolation error found at ``n_test`` random poses.
    robot_error_measured:
        The largest position [m] and rotation [rad] error of the calibrated robot
        commanded with the interpolated corrections at those poses.
    second_derivatives:
        (2, 6, 6) the sampled smallest and largest ``d^2 f_c / d q_k^2`` (row ``k``,
        column ``c``) before the widening [m/m^2, ...: the correction's unit per unit of
        the coordinate squared].
    outside_workspace:
        Number of nodes whose command is outside the controller's workspace box.
    """

    axes: tuple[Array, ...]
    corrections: Array
    error_bound: Array
    error_measured: Array
    robot_error_measured: tuple[float, float]
    second_derivatives: Array
    n_test: int
    outside_workspace: int = 0
    controller: str = ""
    calibrated: str = ""
    seed: int = 0
    safety: float = GRID_SAFETY
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def spacing(self) -> Array:
        """(6,) node spacing along each coordinate [m, rad] (0 for a single node)."""
        return np.array([(a[-1] - a[0]) / (len(a) - 1) if len(a) > 1 else 0.0 for a in self.axes])

    @property
    def n_nodes(self) -> int:
        return int(np.prod(self.shape))

    @property
    def nodes(self) -> Array:
        """(n_nodes, 6) node poses in C order (``yaw`` varies fastest, ``x`` slowest)."""
        return _grid_nodes(self.axes)

    @property
    def position_bound(self) -> float:
        """Bound on the distance between interpolated and exact command positions [m]."""
        return float(np.linalg.norm(self.error_bound[:3]))

    @property
    def rotation_bound(self) -> float:
        """Bound on the angle between interpolated and exact command orientations [rad], to
        first order (each roll, pitch, yaw error turns about a unit axis)."""
        return float(np.sum(self.error_bound[3:]))

    def interpolate(self, poses: ArrayLike) -> Array:
        """(N, 6) multilinearly interpolated corrections at poses (N, 6) inside the grid."""
        q = _as_poses(poses, None)
        lo = np.array([a[0] for a in self.axes])
        hi = np.array([a[-1] for a in self.axes])
        tol = 1e-12 * np.maximum(1.0, np.abs(hi))
        out = np.any((q < lo - tol) | (q > hi + tol), axis=1)
        if np.any(out):
            raise InputError(f"poses outside the correction grid in rows {_rows_text(_rows(out))}")
        return _interpolate(self.axes, self.corrections, q)

    def commands(self, poses: ArrayLike) -> Array:
        """(N, 6) the commands a correction-table controller sends for desired ``poses``."""
        q = _as_poses(poses, None)
        return q + self.interpolate(q)

    def summary(self) -> str:
        """A few lines for a terminal (mm, deg)."""
        h = self.spacing
        b, m = self.error_bound, self.error_measured
        lines = [
            f"correction grid {' x '.join(map(str, self.shape))} = {self.n_nodes} nodes, spacing "
            f"{', '.join(f'{v * 1e3:.4g} mm' for v in h[:3])}, "
            f"{', '.join(f'{np.degrees(v):.4g} deg' for v in h[3:])}",
            "multilinear interpolation error bound (x, y, z; roll, pitch, yaw): "
            + ", ".join(f"{v * 1e3:.3g}" for v in b[:3]) + " mm; "
            + ", ".join(f"{np.degrees(v):.3g}" for v in b[3:]) + " deg",
            f"  measured at {self.n_test} random poses: "
            + ", ".join(f"{v * 1e3:.3g}" for v in m[:3]) + " mm; "
            + ", ".join(f"{np.degrees(v):.3g}" for v in m[3:]) + " deg",
            f"  the robot commanded with the interpolated table: position error at most "
            f"{self.robot_error_measured[0] * 1e3:.3g} mm, rotation "
            f"{np.degrees(self.robot_error_measured[1]):.3g} deg at those poses (bound "
            f"{self.position_bound * 1e3:.3g} mm, {np.degrees(self.rotation_bound):.3g} deg)",
        ]
        if self.outside_workspace:
            lines.append(f"{self.outside_workspace} node(s) command a pose outside the "
                         "controller's workspace box (the correction moves them out)")
        lines += list(self.notes)
        return "\n".join(lines)


def _grid_nodes(axes: Sequence[Array]) -> Array:
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def _interpolate(axes: Sequence[Array], values: Array, q: Array) -> Array:
    """Multilinear interpolation of ``values`` (n_1, ..., n_6, c) at poses ``q`` (N, 6)."""
    shape = values.shape[:-1]
    flat = values.reshape(-1, values.shape[-1])
    strides = np.array([int(np.prod(shape[k + 1:])) for k in range(len(shape))])
    base = np.zeros(len(q), dtype=np.int64)
    frac = np.zeros((len(q), len(shape)))
    active = []
    for k, a in enumerate(axes):
        if len(a) == 1:
            continue
        i = np.clip(np.searchsorted(a, q[:, k], side="right") - 1, 0, len(a) - 2)
        frac[:, k] = (q[:, k] - a[i]) / (a[i + 1] - a[i])
        base += i * strides[k]
        active.append(k)
    out = np.zeros((len(q), flat.shape[1]))
    for corner in itertools.product((0, 1), repeat=len(active)):
        w = np.ones(len(q))
        offset = 0
        for k, c in zip(active, corner, strict=True):
            w *= frac[:, k] if c else 1.0 - frac[:, k]
            offset += c * strides[k]
        out += w[:, None] * flat[base + offset]
    return out


def _grid_axes(box: Array, nodes: int | Sequence[int] | None,
               step: Sequence[float] | None) -> tuple[Array, ...]:
    if (nodes is None) == (step is None):
        raise UsageError("correction grid: give either nodes (per coordinate) or step "
                         "(spacing per coordinate [m, rad])")
    width = box[:, 1] - box[:, 0]
    if nodes is not None:
        n = np.broadcast_to(np.asarray(nodes), (6,)) if np.ndim(nodes) == 0 else np.asarray(nodes)
        if n.shape != (6,) or not all(float(v).is_integer() for v in n):
            raise UsageError(f"grid nodes {nodes!r}: one whole number, or six (x, y, z, roll, "
                             "pitch, yaw)")
        counts = n.astype(int)
    else:
        st = np.broadcast_to(np.asarray(step, dtype=float), (6,)) if np.ndim(step) == 0 \
            else np.asarray(step, dtype=float)
        if st.shape != (6,) or not np.all(np.isfinite(st) & (st > 0)):
            raise UsageError(f"grid step {step!r}: six positive spacings [m, rad] (x, y, z, roll, "
                             "pitch, yaw)")
        counts = np.array([int(math.ceil(w / s - 1e-9)) + 1 if w > 0 else 1
                           for w, s in zip(width, st, strict=True)])
    for k, c in enumerate(counts):
        if c < 1 or (c < 2 and width[k] > 0):
            raise UsageError(f"grid: {POSE_COORDINATES[k]} needs at least 2 nodes across its "
                             f"workspace range (got {c})")
    total = int(np.prod(counts.astype(float)))
    if total > MAX_GRID_NODES:
        raise UsageError(f"grid of {' x '.join(map(str, counts))} = {total} nodes: more than "
                         f"{MAX_GRID_NODES}; use fewer nodes (the interpolation error falls with "
                         "the square of the spacing)")
    return tuple(np.linspace(box[k, 0], box[k, 1], int(counts[k])) if width[k] > 0
                 else np.array([box[k, 0]]) for k in range(6))


def correction_grid(calibration: Any, nodes: int | Sequence[int] | None = None, *,
                    step: float | Sequence[float] | None = None, controller: Any = None,
                    n_test: int = 10_000, curvature_samples: int = 2_000,
                    seed: int = 0) -> CorrectionGrid:
    """The correction sampled on a regular grid over the calibrated robot's workspace box,
    with a bound on the error of multilinear interpolation between the nodes.

    Parameters
    ----------
    calibration, controller:
        As for :func:`compensate`.
    nodes:
        Nodes per coordinate: one number for all six, or six (x, y, z, roll, pitch, yaw).
    step:
        Instead of ``nodes``: the largest spacing per coordinate [m, rad] (one number or
        six); each range gets the fewest equal intervals no wider than that.
    n_test:
        Random poses inside the grid at which the interpolation error is measured.
    curvature_samples:
        Random poses at which second derivatives are sampled for the bound.
    seed:
        Seed of those random poses.
    """
    models = _models(calibration, controller)
    mech = models.mech
    box = mech.workspace_box(models.calibrated)
    if box is None:
        raise InputError(f"robot {getattr(models.calibrated, 'name', '')!r} has no workspace box: "
                         "a correction grid needs one (add a 'workspace:' block to the geometry)")
    axes = _grid_axes(np.asarray(box, dtype=float), nodes, step)
    shape = tuple(len(a) for a in axes)
    nodes_q = _grid_nodes(axes)
    corr = np.empty_like(nodes_q)
    outside = 0
    for start in range(0, len(nodes_q), _CHUNK):
        part = _compensate(models, nodes_q[start:start + _CHUNK], "allow", "correction grid")
        corr[start:start + _CHUNK] = part.correction
        outside += int(np.sum(part.outside_workspace))
    del nodes_q
    V = corr.reshape(shape + (6,))
    h = np.array([(a[-1] - a[0]) / (len(a) - 1) if len(a) > 1 else 0.0 for a in axes])
    rng = np.random.default_rng(seed)
    lo_d, hi_d = _second_derivatives(models, V, axes, h, rng, curvature_samples)
    bound = _error_bound(h, lo_d, hi_d, GRID_SAFETY)
    # Measured: the interpolation error and the robot's error at random poses in the grid.
    lo, hi = np.array([a[0] for a in axes]), np.array([a[-1] for a in axes])
    test = rng.uniform(lo, hi, size=(int(n_test), 6))
    measured = np.zeros(6)
    robot_err = (0.0, 0.0)
    if n_test:
        from pincal.rotations import pose_error

        exact = _raw_correction(models, test)
        approx = _interpolate(axes, V, test)
        measured = np.max(np.abs(approx - exact), axis=0)
        s = mech.inverse_kinematics(models.controller, test + approx)
        e = pose_error(mech.forward_kinematics(models.calibrated, s), test)
        robot_err = (float(np.max(np.linalg.norm(e[:, :3], axis=1))),
                     float(np.max(np.linalg.norm(e[:, 3:], axis=1))))
    notes: list[str] = []
    if np.any(measured > bound):
        notes.append("the bound from second derivatives was below an error measured at a random "
                     "pose; the error bound is raised to the measured error")
    return CorrectionGrid(
        axes=axes, corrections=V, error_bound=np.maximum(bound, measured),
        error_measured=measured, robot_error_measured=robot_err,
        second_derivatives=np.stack([lo_d, hi_d]),
        n_test=int(n_test), outside_workspace=outside,
        controller=str(getattr(models.controller, "name", "")),
        calibrated=str(getattr(models.calibrated, "name", "")), seed=int(seed),
        notes=tuple(notes))


def _second_derivatives(models: _Models, V: Array, axes: Sequence[Array], h: Array,
                        rng: np.random.Generator, n_random: int) -> tuple[Array, Array]:
    """(6, 6) estimated smallest and largest ``d^2 f_c / d q_k^2`` over the grid (row k,
    column c)."""
    lo_d, hi_d = np.full((6, 6), np.inf), np.full((6, 6), -np.inf)
    for k in range(6):
        if len(axes[k]) >= 3:  # the grid's own second differences along axis k
            d2 = np.diff(V, n=2, axis=k).reshape(-1, 6) / h[k] ** 2
            lo_d[k] = np.minimum(lo_d[k], d2.min(axis=0))
            hi_d[k] = np.maximum(hi_d[k], d2.max(axis=0))
    # Stencils of half a spacing at the 3^6 factorial of the box and at random poses.
    lo, hi = np.array([a[0] for a in axes]), np.array([a[-1] for a in axes])
    levels = [np.unique([lo[k], 0.5 * (lo[k] + hi[k]), hi[k]]) for k in range(6)]
    centres = np.concatenate([_grid_nodes(levels), rng.uniform(lo, hi, size=(int(n_random), 6))])
    f0 = _raw_correction(models, centres)
    for k in range(6):
        if h[k] == 0:
            continue
        d = np.zeros(6)
        d[k] = 0.5 * h[k]
        fp = _raw_correction(models, centres + d)
        fm = _raw_correction(models, centres - d)
        d2 = (fp - 2.0 * f0 + fm) / d[k] ** 2
        lo_d[k] = np.minimum(lo_d[k], d2.min(axis=0))
        hi_d[k] = np.maximum(hi_d[k], d2.max(axis=0))
    lo_d[h == 0], hi_d[h == 0] = 0.0, 0.0
    if not (np.all(np.isfinite(lo_d)) and np.all(np.isfinite(hi_d))):
        raise NumericalError("correction grid: the correction's second derivatives are not "
                             "finite (a singularity inside the workspace?)")
    return lo_d, hi_d


def _error_bound(h: Array, lo_d: Array, hi_d: Array, safety: float) -> Array:
    """(6,) bound on each component's multilinear interpolation error.

    Along axis ``k`` the error term is ``-t_k (1 - t_k) h_k^2 / 2`` times an average of
    ``d^2 f / d q_k^2`` over the cell (``t_k`` the position in the cell), so the error lies in
    ``[-sum_k h_k^2/8 max(0, M_k), sum_k h_k^2/8 max(0, -m_k)]`` with ``m_k, M_k`` the smallest
    and largest second derivative; the sampled range is widened on both sides by
    ``safety - 1`` times its magnitude first.
    """
    margin = (safety - 1.0) * np.maximum(np.abs(lo_d), np.abs(hi_d))
    M, m = hi_d + margin, lo_d - margin
    w = (h ** 2 / 8.0)[:, None]
    return np.maximum(np.sum(w * np.maximum(0.0, M), axis=0),
                      np.sum(w * np.maximum(0.0, -m), axis=0))
