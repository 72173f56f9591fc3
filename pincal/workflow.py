"""The front door's verbs: load, read, plan, simulate, perturb, calibrate, validate, certify.

Each verb takes SI arguments (m, rad) -- only files and the command line carry
other units -- and dispatches to the robot's mechanism
(:func:`pincal.mechanisms.mechanism_of`), so the same calls serve every
mechanism pincal knows. ``import pincal`` exposes them all (``pincal.calibrate``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from pincal.exceptions import InputError, UsageError
from pincal.mechanisms import mechanism, mechanism_of

if TYPE_CHECKING:
    from pincal.calibration import Calibration
    from pincal.certificate.results import Certificate
    from pincal.design import Design, DesignSpace
    from pincal.identify.identifiability import Identifiability
    from pincal.measurements import Measurements
    from pincal.validation import ValidationResult

__all__ = [
    "load_geometry",
    "read_measurements",
    "write_measurements",
    "plan",
    "simulate",
    "perturb",
    "calibrate",
    "validate",
    "certify",
    "write_certificate",
    "read_certificate",
    "forward_kinematics",
    "inverse_kinematics",
    "identifiability",
    "design_space",
    "CERTIFICATE_FILE",
]

#: The certificate record inside a calibration folder.
CERTIFICATE_FILE = "certificate.json"


def load_geometry(spec: str | os.PathLike[str]) -> Any:
    """A robot from a file or a preset name.

    A hexapod geometry file or preset (``"seed-hexapod"``, the paper's robot); or any
    mechanism from its URDF and closure sidecar (``robot.urdf`` with
    ``robot.closures.yaml`` beside it, or the sidecar itself), a Gepetto
    example-parallel-robots model (its folder or ``robot.yaml``), a robot file a
    calibration wrote, or a shipped URDF preset (``"delta"``, ``"five-bar"``, ``"6-rus"``,
    ``"6-pus"``, ``"ur5"``, ``"panda"``, ``"seed-hexapod.urdf"``). The file is checked as
    the command line checks it: impossible geometries are refused with the key that is
    wrong, and a mechanism must assemble at its home.
    """
    from pincal.mechanisms import mechanism_for_spec

    return mechanism_for_spec(spec).load(spec)


def read_measurements(path: str | os.PathLike[str], robot: Any) -> Measurements:
    """A measurement CSV (readings and measured poses, units in the column names), in SI."""
    return mechanism_of(robot).read_measurements(path, robot)


def write_measurements(path: str | os.PathLike[str], measurements: Measurements, robot: Any, *,
                       units: tuple[str, str] = ("mm", "deg"), force: bool = False,
                       comments: Sequence[str] = ()) -> Path:
    """Write measurements as :func:`read_measurements` reads them: poses in ``units``
    (length, angle), readings in the robot's actuator unit (lengths in ``units[0]``)."""
    from pincal.io.measurement_file import write_measurements as write

    joints = None
    if hasattr(robot, "joint_units"):  # one column per actuated joint, with its unit
        joints = list(zip(robot.actuated_joints, robot.joint_units))
    return write(path, measurements, length_unit=units[0], angle_unit=units[1],
                 reading_unit=getattr(robot, "reading_unit_si", None), force=force,
                 comments=tuple(comments), joints=joints)


def forward_kinematics(robot: Any, readings: ArrayLike) -> np.ndarray:
    """Output poses (N, 6) ``[x, y, z, roll, pitch, yaw]`` [m, rad] for readings (N, k)."""
    return mechanism_of(robot).forward_kinematics(robot, np.atleast_2d(np.asarray(readings, float)))


def inverse_kinematics(robot: Any, poses: ArrayLike) -> np.ndarray:
    """Actuator readings (N, k) for output poses (N, 6) [m, rad] in the base frame."""
    return mechanism_of(robot).inverse_kinematics(robot, np.atleast_2d(np.asarray(poses, float)))


def identifiability(robot: Any, poses: ArrayLike, *, model: str = "physical",
                    unknown_frames: Sequence[str] = (), gains: bool = False,
                    components: Sequence[bool] = (True,) * 6,
                    rot_weight: float | None = None) -> Identifiability:
    """What measuring the robot at ``poses`` [m, rad] could identify, before measuring: rank,
    singular values, the identifiable parameters and what absorbs the others (the
    identification Jacobian at the nominal robot, orientation rows weighted by
    ``rot_weight`` [m/rad])."""
    from pincal.identify.identifiability import analyse_identifiability
    from pincal.identify.problem import build_problem, row_weights

    mech = mechanism_of(robot)
    q = np.atleast_2d(np.asarray(poses, dtype=float))
    em = mech.error_model(robot, model, unknown_frames=unknown_frames, gains=gains)
    readings = mech.inverse_kinematics(robot, q)
    J = em.jacobian(em.zero(), readings, q)
    w = row_weights(mech.rot_weight(robot) if rot_weight is None else float(rot_weight))
    prob = build_problem(np.zeros((len(q), 6)), J, components=tuple(components), weights=w,
                         parameter_names=em.parameter_names)
    return analyse_identifiability(prob.A, em.parameter_names, [p.unit for p in em.parameters],
                                   prefer=em.identification_priority())


def design_space(robot: Any, *, model: str = "physical", position_only: bool = False,
                 max_condition: float | None = None) -> DesignSpace:
    """Where measurement poses may go (the workspace box, the stroke, a margin from
    singularities) and what each tells about ``model``'s parameters: the space
    :func:`plan` designs in, for comparing designs (:func:`pincal.design.criterion_value`)."""
    comps = (True, True, True, False, False, False) if position_only else (True,) * 6
    return mechanism_of(robot).design_space(robot, model=model, components=comps,
                                            max_condition=max_condition)


def plan(robot: Any, n: int, *, design: str = "coordinate-exchange", criterion: str = "d",
         model: str = "physical", seed: int | np.random.Generator = 0,
         max_condition: float | None = None, position_only: bool = False) -> Design:
    """``n`` measurement poses inside the robot's workspace, within the stroke and away from
    singularities: ``design`` ``random``, ``factorial`` or ``coordinate-exchange`` (on the
    criterion ``d``, ``cond`` or ``bound``); ``design.poses`` is (n, 6) [m, rad]. A robot
    whose workspace is in joint space (a URDF robot) is planned there: ``design.readings``
    (n, k) are the joint readings to command, ``design.poses`` the nominal poses there."""
    from dataclasses import replace

    from pincal.design import make_design

    comps = (True, True, True, False, False, False) if position_only else (True,) * 6
    mech = mechanism_of(robot)
    space = mech.design_space(robot, model=model, components=comps,
                              max_condition=max_condition)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    out = make_design(space, design, n, rng, criterion)
    if space.coordinates == "joints":
        # A joint-space design: the readings to command, and where the nominal robot goes.
        out = replace(out, readings=out.poses, poses=mech.forward_kinematics(robot, out.poses))
    return out


def simulate(nominal: Any, actual: Any, poses: ArrayLike | None = None, *,
             readings: ArrayLike | None = None, instrument: str = "points",
             noise: float = 0.0, distribution: str = "gaussian", targets: ArrayLike | None = None,
             seed: int | np.random.Generator = 0, ids: Sequence[str] = ()) -> Measurements:
    """Measurements of the robot ``actual`` commanded at ``poses`` [m, rad] by a controller
    that believes ``nominal`` -- or at joint ``readings`` (N, k) [rad, m], as a joint-space
    design gives them -- seen by ``instrument`` (``points``: a CMM or tracker fitting
    targets; ``pose``; ``position``; ``distances``) with ``noise`` [m] per coordinate."""
    if not (np.isfinite(noise) and noise >= 0):
        raise UsageError(f"simulate: noise {noise}: expected a non-negative length [m]")
    mech = mechanism_of(nominal)
    inst = mech.instrument(instrument, nominal, sigma=float(noise), distribution=distribution,
                           targets=None if targets is None else np.asarray(targets, float))
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if (poses is None) == (readings is None):
        raise UsageError("simulate: give either poses (commanded through the nominal inverse "
                         "kinematics) or readings (joint space)")
    if readings is not None:
        r = np.atleast_2d(np.asarray(readings, float))
        return mech.simulate(nominal, actual, None, inst, rng, ids=tuple(ids), readings=r)
    return mech.simulate(nominal, actual, np.atleast_2d(np.asarray(poses, float)), inst, rng,
                         ids=tuple(ids))


def perturb(nominal: Any, *, errors: str | None = None, sigma: float | None = None,
            seed: int | np.random.Generator = 0) -> Any:
    """An "actual" robot: ``nominal`` plus the paper's errors (``errors="table2"`` ...
    ``"table5"``, or an error CSV) or random errors of standard deviation ``sigma`` [m]."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    actual, _ = mechanism_of(nominal).perturb(nominal, errors=errors, sigma=sigma, rng=rng)
    return actual


def calibrate(robot: Any, measurements: Measurements | Sequence[Measurements], *,
              method: str = "linf",
              model: str = "physical", solver: str = "auto", rot_weight: float | None = None,
              axis_weights: ArrayLike | None = None, unknown_frames: Sequence[str] = (),
              gains: bool = False, residual: str = "pose", outliers: str = "detect",
              outlier_threshold: float | None = None, max_iter: int | None = None,
              regularization: float = 0.0, rcond: float | None = None, strategy: str = "auto",
              held_out: Measurements | None = None,
              provenance: dict[str, Any] | None = None) -> Calibration:
    """Identify the robot's geometric errors from ``measurements``; a
    :class:`~pincal.calibration.Calibration`.

    Parameters
    ----------
    measurements:
        One set, or several (a list): each then a measurement session named after its
        file (unless its rows carry ``session`` labels), with its own instrument frame
        (identify it: ``unknown_frames=("instrument", ...)``).
    method:
        ``linf`` minimises the largest weighted residual (the paper's LP),
        ``ls`` least squares, ``l1`` least absolute deviations.
    model:
        ``physical`` (per leg ``l0``, ``a``, ``b``), ``seed60`` (the paper's
        60-parameter model), ``placement`` (generic Pinocchio placements).
    solver:
        LP backend: ``auto`` (HiGHS for ``l1``, proxsuite for ``linf``), ``proxsuite`` or
        ``highs`` (the other is tried on failure).
    rot_weight:
        Length per radian weighting orientation residuals [m/rad] (default:
        the mean platform-joint radius).
    axis_weights:
        Extra weights of the six residual components.
    unknown_frames:
        ``"instrument"`` and/or ``"target"``: identify those frames too.
    gains:
        Identify the actuator gains.
    residual:
        ``pose`` (the paper's) or ``leg`` (leg lengths from the measured poses).
    outliers:
        ``detect`` (warn, naming them), ``exclude`` (also leave them out), ``off``.
    held_out:
        Measurements not used in the fit. ``seed60`` writes the geometry of its
        ``δl, δa, δb`` only if it lowers the error there (without them: in a
        cross-validation on the fit's poses); the result then has no geometry
        (``calibration.has_geometry``) and says why. Other models ignore it.
    provenance:
        What produced the inputs (the command line passes its arguments).
    """
    from pincal.measurements import Measurements as _Measurements
    from pincal.provenance import provenance as make_provenance

    parts = [measurements] if isinstance(measurements, _Measurements) else list(measurements)
    if len(parts) == 1:
        measurements = parts[0]
    else:
        from pincal.measurements import combine_sessions, session_names_for

        measurements = combine_sessions(parts, session_names_for(
            Path(m.source).stem if m.source and not m.source.startswith("<") else f"s{k + 1}"
            for k, m in enumerate(parts)))
    if rcond is not None:
        extra: dict[str, Any] = {"rcond": float(rcond)}
    else:
        extra = {}
    if held_out is not None and model == "seed60":
        extra["held_out"] = held_out
    options = dict(method=method, model=model, solver=solver, rot_weight=rot_weight,
                   axis_weights=None if axis_weights is None else np.asarray(axis_weights, float),
                   unknown_frames=tuple(unknown_frames), gains=bool(gains), residual=residual,
                   outliers=outliers, outlier_threshold=outlier_threshold, max_iter=max_iter,
                   regularization=float(regularization), strategy=strategy, **extra)
    prov = provenance if provenance is not None else make_provenance(
        {("measurements" if k == 0 else f"measurements_{k + 1}"):
         {"path": m.source, "sha256": m.checksum} for k, m in enumerate(parts)},
        command="pincal.calibrate", robot=getattr(robot, "name", None),
        **{k: (v.tolist() if isinstance(v, np.ndarray) else list(v) if isinstance(v, tuple) else v)
           for k, v in options.items() if k != "held_out"},
        **({} if held_out is None else {"held_out": held_out.source}))
    return mechanism_of(robot).calibrate(robot, measurements, provenance=prov, **options)


def validate(calibration: Calibration, measurements: Measurements, *,
             register: str | None = None) -> ValidationResult:
    """The paper's four indicators before and after ``calibration`` on measurements not
    used in the fit (:mod:`pincal.validation`).

    ``register="instrument"``: the instrument was moved since the calibration (a new
    measurement session), so re-fit its frame to these measurements -- 6 parameters, the
    robot's geometry held -- and report the indicators both raw and registered, with how
    far the instrument moved. Rows whose ``session`` the calibration knows are seen
    through that session's identified frame.
    """
    from pincal.validation import validate_calibration

    calibration.require_geometry("validate")
    mech = mechanism(calibration.mechanism)
    if measurements.readings.shape[1] != calibration.measurements.readings.shape[1]:
        raise InputError(f"{measurements.readings.shape[1]} reading columns, but the calibration "
                         f"has {calibration.measurements.readings.shape[1]} actuators",
                         source=measurements.source)
    # The same plausibility checks as calibrate's (units, gains, orientation conventions,
    # where the instrument stands): a validation of implausible data is a confident wrong
    # verdict. A moved instrument is what --register is for.
    several = len(calibration.measurements.session_names) > 1
    unknown = ("instrument",) if register or several else ()
    try:
        mech.check_plausible(calibration.calibrated, measurements, unknown_frames=unknown)
    except InputError as err:
        detail = err.detail.replace("--unknown-frames instrument", "--register instrument")
        raise InputError(detail, source=err.source, row=err.row, column=err.column) from None
    return validate_calibration(
        calibration.nominal, calibration.calibrated, calibration.frames.pair, measurements,
        observe=mech.observe,
        calibration={"model": calibration.model, "method": calibration.method,
                     "robot": getattr(calibration.calibrated, "name", "")},
        by_session=calibration.frames.by_session, register=register,
        rot_weight=calibration.rot_weight, sessions=calibration.measurements.session_names)


def default_instrument(measurements: Measurements) -> str:
    """The instrument a certificate assumes when none is named, from what was measured:
    ``pose`` for full poses (orientation measured), ``position`` for positions only. (The
    ``points`` instrument -- a pose fitted to measured targets, as ``simulate``'s default --
    is an assumption about how a pose was obtained that the data cannot show: name it.)"""
    return "position" if measurements.position_only else "pose"


def certify(calibration: Calibration, instrument_bound: float | None = None, *,
            instrument: str | None = None, angle_bound: float | None = None,
            confidence: float | None = 0.95, sigma: float | None = None,
            targets: ArrayLike | None = None, samples: int = 600, map_resolution: int = 11,
            max_condition: float | None = None, seed: int = 0,
            measurements: Measurements | None = None, prove: bool = True,
            proof_time: float = 100.0, proof_tolerance: float = 0.2,
            proof_cells: int = 40000, frame: str | None = None) -> Certificate:
    """Bounds on the calibrated robot's pose error anywhere in its workspace.

    ``instrument_bound`` [m]: every measured coordinate is in error by at most
    this (guaranteed certificate; omit it for the statistical one only);
    ``instrument``: ``points``, ``pose`` or ``position`` (default ``None``: from the
    measurements, :func:`default_instrument`: ``pose`` for full poses, ``position`` for
    positions only);
    ``angle_bound`` [rad] for a pose instrument's rotation components.
    ``confidence``: of the statistical (Scheffé) band, ``None`` for none;
    ``sigma`` [m] the Gaussian noise (default: estimated from the residuals).
    The certificate is computed from the measurements the calibration was
    fitted to (kept in the record; ``measurements`` overrides them, and must be
    the same poses). ``prove``: prove the guaranteed bound over the whole
    workspace box by branch and bound, until it is within ``1 + proof_tolerance``
    of the largest bound attained at a pose or ``proof_time`` [s] or ``proof_cells``
    are spent (the bound is valid either way, its gap is reported; a budget too
    small to bound every cell leaves the search's bound, marked not proven).
    ``frame``: when the calibration identified measurement frames, the frames the pose
    error is bounded in: ``"instrument"`` (the hexapod's default: the robot as the
    instrument sees it, at the calibrated ``instrument_T_base`` of the first session and
    ``output_T_target``; with positions only the platform frame stays calibrate's) or
    ``"base"`` (calibrate's frames, fixed by the joints' best fits to the nominal ones,
    whose own uncertainty the bound then includes; the URDF mechanisms' only one).
    """
    calibration.require_geometry("certify")
    for name, v in (("instrument_bound", instrument_bound), ("angle_bound", angle_bound),
                    ("sigma", sigma)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise UsageError(f"certify: {name} {v}: expected a positive number (SI units)")
    meas = calibration.fit_measurements if measurements is None else measurements
    if measurements is not None and tuple(measurements.ids) != tuple(calibration.fit_ids):
        raise InputError(f"{len(measurements)} measurements ({', '.join(measurements.ids[:3])} "
                         f"...) are not the {len(calibration.fit_ids)} the calibration was fitted "
                         "to; certify with those", source=measurements.source)
    if instrument is None:
        instrument = default_instrument(meas)
    mech = mechanism(calibration.mechanism)
    cert = mech.certify(calibration, meas, instrument=instrument, bound=instrument_bound,
                        angle_bound=angle_bound, confidence=confidence, sigma=sigma,
                        targets=None if targets is None else np.asarray(targets, float),
                        samples=samples, map_resolution=map_resolution,
                        max_condition=max_condition, seed=seed, prove=prove,
                        proof_time=proof_time, proof_tolerance=proof_tolerance,
                        proof_cells=proof_cells,
                        **({} if frame is None else {"frame": frame}))
    cert.inputs = {"measurements": meas.source, "measurements_sha256": meas.checksum,
                   "n_measurements": len(meas), "calibration_model": calibration.model,
                   "calibration_method": calibration.method}
    cert.options = {"instrument": instrument, "instrument_bound_m": instrument_bound,
                    "angle_bound_rad": angle_bound, "confidence": confidence, "sigma_m": sigma,
                    "samples": samples, "seed": seed, "map_resolution": map_resolution,
                    "max_condition": max_condition, "prove": prove,
                    "proof_time_s": proof_time, "proof_tolerance": proof_tolerance,
                    "proof_cells": proof_cells, "frame": cert.error_frame,
                    "targets_m": None if targets is None else np.asarray(targets, float).tolist()}
    if cert.guaranteed is not None:
        from pincal.exceptions import warn

        for w in cert.guaranteed.warnings:
            warn(w)
    return cert


def write_certificate(certificate: Certificate, folder: str | os.PathLike[str], *,
                      force: bool = False) -> list[Path]:
    """Write ``certificate.json`` and the PNG maps of the bounds into a calibration folder;
    the maps first, the record last (each atomically). Returns the files written.

    A certificate whose guaranteed part is inconsistent (no parameters explain the
    measurements within the instrument bound) is refused: it certifies nothing, and a
    file holding it could be taken for a certificate."""
    from pincal.certificate.results import SCHEMA
    from pincal.io.atomic import check_writable
    from pincal.io.records import write_record
    from pincal.report.certificate_maps import plot_certificate_maps

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("not a folder: give the calibration folder", source=str(folder))
    g = certificate.guaranteed
    if g is not None and g.status == "inconsistent":
        raise InputError(f"not written: the instrument bound is inconsistent with the "
                         f"measurements, so this certifies nothing ({g.message})",
                         source=str(folder / CERTIFICATE_FILE))
    target = check_writable(folder / CERTIFICATE_FILE, force=force)
    d = certificate.to_dict("mm", "deg")
    pngs = plot_certificate_maps(d, folder) if any(
        (d.get(k) or {}).get("maps") for k in ("guaranteed", "statistical")) else []
    certificate.maps_png = [p.name for p in pngs]
    d["maps_png"] = list(certificate.maps_png)
    d.pop("schema", None)
    write_record(target, SCHEMA, d)
    return [*pngs, target]


def read_certificate(path: str | os.PathLike[str]) -> Certificate:
    """The certificate in ``certificate.json`` (or in a calibration folder)."""
    from pincal.certificate.results import SCHEMA, Certificate
    from pincal.io.records import read_record

    p = Path(path)
    if p.is_dir():
        p = p / CERTIFICATE_FILE
    return Certificate.from_dict(read_record(p, SCHEMA))
