"""The calibration record: everything one calibration produced, typed, with one file form.

A :class:`Calibration` holds the nominal and the calibrated robot, the
identified parameters (names, SI units, identifiability), the measurement
frames, the fit (method, solver, convergence, residuals before and after,
indicators), the options it was run with, its warnings and its provenance --
and the measurements it was fitted to, so that validation, certificates and
reports never need to find the original file again.

On disk a calibration is a folder::

    calibration.json   the record (schema pincal.calibration/1), written last
    calibrated.yaml    the calibrated robot as a geometry file (for fk, ik, export, ...)
    nominal.yaml       the nominal robot it started from

A calibration may carry **no geometry**: the paper's linear 60-parameter model
(``seed60``) predicts pose errors without one, and the geometry of its
geometric parameters is written only when it assembles and improves the robot
(:mod:`pincal.mechanisms.hexapod.seed60_geometry`). Then :attr:`Calibration.calibrated`
is ``None``, no ``calibrated.yaml`` is written, :attr:`Calibration.geometry_gate`
says why, and everything that needs a geometry (validate, certify, export, URDF)
refuses with that reason (:meth:`Calibration.require_geometry`); the record still
holds the identified parameters and the model's pose-error prediction at every
measured pose (:attr:`Calibration.linear_prediction`).

:meth:`Calibration.write` builds the folder beside the target and renames it
into place (the folder appears whole or not at all; an existing one is replaced
only with ``force``). :meth:`Calibration.read` accepts the folder, its
``calibration.json`` or its ``calibrated.yaml``. Every command that takes a
calibration reads it only through :meth:`Calibration.read`.

Frames (one name each, in every file and object): ``instrument_T_base`` is the
pose of the robot's base frame in the instrument's frame; ``output_T_target``
the pose of the measured target in the robot's output frame (the hexapod's
platform). After a calibration with unknown frames they are the gauge-fixed
frames that go with the calibrated geometry (docs/campaigns.md).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pincal.exceptions import InputError, MissingFileError, UsageError
from pincal.identify.calibrate import FitObjective, IterationRecord, ParameterEstimate
from pincal.identify.identifiability import Identifiability
from pincal.io.folders import FolderKind, json_object, pincal_record
from pincal.measurements import Measurements
from pincal.metrics import FitIndicators

if TYPE_CHECKING:
    from pincal.validation import ValidationResult

__all__ = ["Calibration", "Frames", "SCHEMA", "RECORD_FILE"]

Array = NDArray[np.float64]
SCHEMA = "pincal.calibration/1"
RECORD_FILE = "calibration.json"
CALIBRATED_FILE = "calibrated.yaml"
NOMINAL_FILE = "nominal.yaml"
VALIDATION_FILE = "validation.json"
FRAME_NAMES = ("instrument_T_base", "output_T_target")


def _legacy_report(d: Mapping[str, Any]) -> bool:
    """``report.json`` as pincal wrote it before calibration.json existed (git log -S
    report.json): the fit's dict plus the provenance and the geometry file's name."""
    return (isinstance(d["provenance"]["pincal_version"], str) and "parameters" in d
            and d.get("calibrated_geometry") == "calibrated.yaml")


#: What pincal writes into a calibration folder (calibrate; validate -o, certify and report
#: into it; the legacy report.json): ``--force`` replaces a folder holding only these.
CALIBRATION_FOLDER = FolderKind(
    "calibration folder",
    records=((RECORD_FILE, pincal_record("calibration")),
             ("report.json", json_object(_legacy_report))),
    files=(CALIBRATED_FILE, NOMINAL_FILE, VALIDATION_FILE, "certificate.json",
           "certificate_map_*.png", "report.html", "scene.html"),
    pincal_json=("validation", "certificate"),
    folders=(("figures", FolderKind("report figures folder", files=("*.png",))),))


@dataclass(frozen=True, eq=False)
class Frames:
    """The measurement frames of a calibration [m, rad], ``None`` for the identity.

    ``identified`` names the frames that were calibration parameters
    (``"instrument"``, ``"target"``); ``gauge`` says how the base (and platform)
    frame was fixed when they were. With several measurement sessions,
    ``by_session`` holds each session's instrument frame (``instrument_T_base`` is
    the first session's).
    """

    instrument_T_base: Array | None = None
    output_T_target: Array | None = None
    identified: tuple[str, ...] = ()
    gauge: str = ""
    by_session: Mapping[str, Array] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "units": "m, rad",
            "instrument_T_base": None if self.instrument_T_base is None
            else [float(v) for v in self.instrument_T_base],
            "output_T_target": None if self.output_T_target is None
            else [float(v) for v in self.output_T_target],
            "identified": list(self.identified),
            "gauge": self.gauge,
            "instrument_T_base_by_session": {k: [float(x) for x in v]
                                             for k, v in self.by_session.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Frames:
        def pose(v: Any) -> Array | None:
            return None if v is None else np.array(v, dtype=float)

        return cls(pose(d.get("instrument_T_base")), pose(d.get("output_T_target")),
                   tuple(d.get("identified", ())), str(d.get("gauge", "")),
                   {k: np.array(v, dtype=float)
                    for k, v in d.get("instrument_T_base_by_session", {}).items()})

    @property
    def pair(self) -> tuple[Array | None, Array | None]:
        return self.instrument_T_base, self.output_T_target

    def instrument_for(self, session: str) -> Array | None:
        """The instrument frame of a session of the calibration (the first session's for
        an unknown one)."""
        return self.by_session.get(session, self.instrument_T_base)


def _measurements_to_dict(m: Measurements) -> dict[str, Any]:
    return {
        "source": m.source,
        "sha256": m.checksum,
        "units_in_file": dict(m.units),
        "units": "readings in the robot's reading unit (lengths in m), poses in m, rad",
        "components": list(m.components),
        "ids": list(m.ids),
        "sessions": list(m.sessions),
        "readings": m.readings.tolist(),
        "poses": m.poses.tolist(),
        "passthrough": {k: list(v) for k, v in m.passthrough.items()},
    }


def _measurements_from_dict(d: Mapping[str, Any]) -> Measurements:
    return Measurements(
        readings=np.array(d["readings"], dtype=float).reshape(-1, len(d["readings"][0]) if d["readings"] else 6),
        poses=np.array(d["poses"], dtype=float).reshape(-1, 6),
        components=tuple(bool(c) for c in d["components"]),
        ids=tuple(d["ids"]),
        source=str(d.get("source", "<measurements>")),
        passthrough={k: list(v) for k, v in d.get("passthrough", {}).items()},
        units=dict(d.get("units_in_file", {})),
        checksum=d.get("sha256"),
        sessions=tuple(d.get("sessions", ())),
    )


@dataclass(frozen=True, eq=False)
class Calibration(FitObjective, FitIndicators):
    """One calibration's result (see the module docstring).

    Attributes
    ----------
    mechanism:
        The robot's mechanism (``"hexapod"``).
    nominal, calibrated:
        The robot before and after, SI units (the mechanism's geometry object);
        ``calibrated`` is ``None`` when no geometry was written (see
        :attr:`geometry_gate`).
    model, method, solver, solver_status:
        Error model, fit criterion (``linf``, ``ls``, ``l1``), the backend that
        solved the last step and its status.
    converged, iterations:
        Whether the iterated fit converged, and in how many linearisations.
    parameters:
        The identified corrections, each with name, SI unit, group and whether
        it was identifiable (an unidentifiable one stays at nominal, value 0).
    identifiability:
        Rank, singular values, the identifiable set, what absorbs the rest.
    frames:
        The measurement frames after the gauge is fixed.
    measurements:
        Every measurement given to the fit (SI), outliers included;
        :attr:`fit_measurements` is the subset the fit used.
    fit_ids:
        Ids of the measurements the fit used, in order.
    weights:
        The six residual-component weights ``[1, 1, 1, L, L, L] * axis weights``
        (``L`` the length per radian) [m/m, m/rad].
    residuals_before, residuals_after:
        (N, 6) residuals of the fit's measurements before and after [m, rad]
        (leg-space fits: pose residuals through the forward kinematics; without a
        geometry, the linear model's residuals ``δΩ_m - J δp``: see :attr:`after_model`).
    residual_space:
        ``pose`` or ``leg``: what the fit minimised.
    linear_fit_residuals:
        Residuals of the last linearised model (the paper's evaluation), if any.
    linear_prediction:
        (N, 6) pose errors ``J δp`` the linear model (``seed60``, eq. 22) predicts at
        the fit's measurements [m, rad], or ``None``.
    after_model:
        What :attr:`residuals_after` are residuals of: ``"geometry"`` (the calibrated
        robot) or ``"linear model"`` (no geometry written).
    geometry_gate:
        Whether a geometry was written and why (the criteria and their numbers), for
        models whose geometry is checked (``seed60``); ``None`` otherwise.
    history, timings:
        One entry per linearisation; seconds spent in model, solver, total.
    options:
        Every option of the run, SI units.
    outliers:
        Outlier screening report (ids, whether excluded), or ``None``.
    warnings:
        What the run warned about.
    notes:
        Model-specific notes (what a calibrated model leaves out, ...).
    provenance:
        pincal version, inputs and their SHA-256, time, platform.
    """

    mechanism: str
    nominal: Any
    calibrated: Any
    model: str
    method: str
    solver: str
    solver_status: str
    converged: bool
    iterations: int
    parameters: tuple[ParameterEstimate, ...]
    identifiability: Identifiability
    frames: Frames
    measurements: Measurements
    fit_ids: tuple[str, ...]
    weights: Array
    residuals_before: Array
    residuals_after: Array
    residual_space: str = "pose"
    linear_fit_residuals: Array | None = None
    linear_prediction: Array | None = None
    after_model: str = "geometry"
    geometry_gate: Mapping[str, Any] | None = None
    history: tuple[IterationRecord, ...] = ()
    timings: Mapping[str, float] = field(default_factory=dict)
    options: Mapping[str, Any] = field(default_factory=dict)
    outliers: Mapping[str, Any] | None = None
    warnings: tuple[str, ...] = ()
    notes: Mapping[str, Any] = field(default_factory=dict)
    provenance: Mapping[str, Any] = field(default_factory=dict)
    #: The folder it was read from ('' for one made in memory); not part of the record.
    source: str = field(default="", compare=False)

    # ------------------------------------------------------------ what users ask next
    @property
    def components(self) -> tuple[bool, ...]:
        """Which pose components were measured."""
        return self.measurements.components

    @property
    def fit_measurements(self) -> Measurements:
        """The measurements the fit used (outliers left out when they were excluded)."""
        if tuple(self.measurements.ids) == tuple(self.fit_ids):
            return self.measurements
        where = {pid: k for k, pid in enumerate(self.measurements.ids)}
        return self.measurements.subset([where[pid] for pid in self.fit_ids])

    @property
    def has_geometry(self) -> bool:
        """Whether a calibrated geometry was written (``False`` only for a linear model
        whose geometry did not pass its checks, see :attr:`geometry_gate`)."""
        return self.calibrated is not None

    @property
    def no_geometry_reason(self) -> str:
        """Why no geometry was written ('' when there is one)."""
        if self.has_geometry:
            return ""
        return str((self.geometry_gate or {}).get("reason", "")) or "no geometry was written"

    def require_geometry(self, action: str) -> Any:
        """The calibrated geometry, or an :class:`~pincal.exceptions.InputError` saying that
        ``action`` (``"validate"``, ``"export"``, ...) needs one and why there is none."""
        if self.calibrated is not None:
            return self.calibrated
        raise InputError(
            f"{action} needs a calibrated geometry, and this {self.model} calibration has none: "
            f"{self.no_geometry_reason}. Its {len(self.parameters)} identified parameters and the "
            f"pose errors its linear model predicts at every measured pose are in "
            f"{RECORD_FILE} (parameters, residuals.linear_prediction); for a geometry "
            "calibrate with --model physical", source=self.source or None)

    @property
    def rot_weight(self) -> float:
        """Length per radian weighting orientation residuals [m/rad] (before axis weights)."""
        rot = self.options.get("rot_weight")
        if rot is not None:
            return float(rot)
        aw = self.options.get("axis_weights")
        return float(self.weights[3] / (1.0 if aw is None else aw[3] or 1.0))

    @property
    def problems(self) -> list[str]:
        """Why this calibration should not be deployed (empty when nothing is wrong)."""
        out = []
        if not self.converged:
            out.append(f"the {self.method} iteration did not converge")
        if self.objective_after > self.objective_before * (1 + 1e-6) + 1e-11:
            out.append("the calibrated robot fits the measurements worse than the nominal one")
        return out

    @property
    def usable(self) -> bool:
        """Whether nothing in :attr:`problems` speaks against deploying it."""
        return not self.problems

    def parameter(self, name: str) -> ParameterEstimate:
        """The identified parameter called ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"no parameter {name!r}; parameters: "
                       f"{', '.join(p.name for p in self.parameters[:10])} ...")

    def summary(self) -> str:
        """A few lines for a terminal: what was fitted and how well."""
        b, a = self.before, self.after
        lines = [
            f"{self.model} model, {self.method} fit on {len(self.fit_ids)} poses: solver "
            f"{self.solver} ({self.solver_status}), {self.iterations} iteration(s), "
            f"{'converged' if self.converged else 'NOT converged'}",
            f"identifiable parameters: {self.rank} of {len(self.parameters)} (condition number "
            f"{self.condition_number:.3g})",
            f"max position error {b.position_max * 1e3:.4f} mm -> {a.position_max * 1e3:.4f} mm"
            + ("" if self.after_model == "geometry" else f" ({self.after_model})"),
        ]
        if any(self.components[3:]):
            lines.append(f"max orientation error {np.degrees(b.orientation_max):.5f} deg -> "
                         f"{np.degrees(a.orientation_max):.5f} deg")
        if not self.has_geometry:
            lines.append(f"no calibrated geometry: {self.no_geometry_reason}")
        lines += [f"warning: {p}" for p in self.problems]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"Calibration({self.mechanism} "
                f"{getattr(self.calibrated, 'name', '(no geometry)')!r}, "
                f"{self.model}/{self.method}, {len(self.fit_ids)} poses, rank {self.rank}/"
                f"{len(self.parameters)}, max position error "
                f"{self.after.position_max * 1e3:.4g} mm)")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Calibration) and self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------ record form
    def to_dict(self) -> dict[str, Any]:
        """The record's content (SI units; a human summary in mm/deg under ``summary``)."""
        from pincal.mechanisms import mechanism

        mech = mechanism(self.mechanism)
        length, angle = "mm", "deg"
        return {
            "mechanism": self.mechanism,
            "model": self.model,
            "method": self.method,
            "solver": self.solver,
            "solver_status": self.solver_status,
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "residual_space": self.residual_space,
            "after_model": self.after_model,
            "summary": {
                "units": {"position": length, "orientation": angle},
                "rank": self.rank,
                "n_parameters": len(self.parameters),
                "condition_number": float(self.condition_number),
                "fit_before": self.before.to_dict(length, angle),
                "fit_after": self.after.to_dict(length, angle),
                "problems": self.problems,
                "geometry_written": self.has_geometry,
            },
            "nominal": mech.robot_to_dict(self.nominal),
            "calibrated": None if self.calibrated is None else mech.robot_to_dict(self.calibrated),
            "geometry_gate": None if self.geometry_gate is None else dict(self.geometry_gate),
            "parameters": [{"name": p.name, "unit": p.unit, "group": p.group,
                            "value": float(p.value), "identifiable": bool(p.identifiable),
                            "geometric": bool(p.geometric), "description": p.description}
                           for p in self.parameters],
            "identifiability": self.identifiability.to_dict(),
            "frames": self.frames.to_dict(),
            "weights": [float(w) for w in self.weights],
            "measurements": _measurements_to_dict(self.measurements),
            "fit_ids": list(self.fit_ids),
            "residuals": {"units": "m, rad",
                          "before": np.asarray(self.residuals_before).tolist(),
                          "after": np.asarray(self.residuals_after).tolist(),
                          "linear_fit": None if self.linear_fit_residuals is None
                          else np.asarray(self.linear_fit_residuals).tolist(),
                          "linear_prediction": None if self.linear_prediction is None
                          else np.asarray(self.linear_prediction).tolist()},
            "history": [dict(vars(h)) for h in self.history],
            "timings_s": dict(self.timings),
            "options": dict(self.options),
            "outliers": None if self.outliers is None else dict(self.outliers),
            "warnings": list(self.warnings),
            "notes": dict(self.notes),
            "provenance": dict(self.provenance),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, source: str = "<calibration>") -> Calibration:
        """The calibration of a record's content (as :meth:`to_dict` gives it)."""
        from pincal.mechanisms import mechanism

        try:
            mech = mechanism(str(d["mechanism"]))
            params = tuple(ParameterEstimate(p["name"], p["unit"], p["group"], float(p["value"]),
                                             bool(p["identifiable"]), bool(p["geometric"]),
                                             p.get("description", "")) for p in d["parameters"])
            names = [p.name for p in params]
            units = [p.unit for p in params]
            lin = d["residuals"].get("linear_fit")
            pred = d["residuals"].get("linear_prediction")
            calibrated = d["calibrated"]
            return cls(
                mechanism=mech.name,
                nominal=mech.robot_from_dict(d["nominal"], source=f"{source} (nominal)"),
                calibrated=None if calibrated is None
                else mech.robot_from_dict(calibrated, source=f"{source} (calibrated)"),
                model=str(d["model"]), method=str(d["method"]), solver=str(d["solver"]),
                solver_status=str(d["solver_status"]), converged=bool(d["converged"]),
                iterations=int(d["iterations"]), parameters=params,
                identifiability=Identifiability.from_dict(d["identifiability"], names, units),
                frames=Frames.from_dict(d["frames"]),
                measurements=_measurements_from_dict(d["measurements"]),
                fit_ids=tuple(d["fit_ids"]),
                weights=np.array(d["weights"], dtype=float),
                residuals_before=np.array(d["residuals"]["before"], dtype=float).reshape(-1, 6),
                residuals_after=np.array(d["residuals"]["after"], dtype=float).reshape(-1, 6),
                residual_space=str(d.get("residual_space", "pose")),
                linear_fit_residuals=None if lin is None else np.array(lin, dtype=float).reshape(-1, 6),
                linear_prediction=None if pred is None else np.array(pred, dtype=float).reshape(-1, 6),
                after_model=str(d.get("after_model", "geometry")),
                geometry_gate=d.get("geometry_gate"),
                history=tuple(IterationRecord(**h) for h in d.get("history", [])),
                timings=dict(d.get("timings_s", {})),
                options=dict(d.get("options", {})),
                outliers=d.get("outliers"),
                warnings=tuple(d.get("warnings", ())),
                notes=dict(d.get("notes", {})),
                provenance=dict(d.get("provenance", {})),
            )
        except InputError:
            raise
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise InputError(f"not a complete calibration record ({type(err).__name__}: {err}); "
                             "was it written by `pincal calibrate`?", source=source) from None

    # ------------------------------------------------------------ files
    def write(self, folder: str | os.PathLike[str], *, force: bool = False, header: str = "",
              validation: ValidationResult | None = None) -> Path:
        """Write the calibration folder (module docstring); returns its path.

        The folder is built beside ``folder`` and renamed into place, so it appears
        whole or not at all; an existing one is replaced only with ``force`` (and only
        if it is a calibration folder). ``validation`` (of held-out measurements) is
        written into it as ``validation.json``. Without a geometry (:attr:`has_geometry`)
        no ``calibrated.yaml`` is written.
        """
        from pincal.io.folders import folder_being_written
        from pincal.io.records import write_record
        from pincal.mechanisms import mechanism

        mech = mechanism(self.mechanism)
        with folder_being_written(folder, force=force, kind=CALIBRATION_FOLDER) as tmp:
            if self.calibrated is not None:
                mech.write_robot(tmp / CALIBRATED_FILE, self.calibrated,
                                 header=header or f"Calibrated by pincal ({self.model} model, "
                                                    f"{self.method} fit); the record is "
                                                    f"{RECORD_FILE}")
            mech.write_robot(tmp / NOMINAL_FILE, self.nominal,
                             header="The nominal geometry this calibration started from")
            if validation is not None:
                validation.write(tmp / VALIDATION_FILE)
            write_record(tmp / RECORD_FILE, SCHEMA, self.to_dict())
        return Path(folder)

    @classmethod
    def read(cls, path: str | os.PathLike[str]) -> Calibration:
        """The calibration in a folder written by :meth:`write` (or ``pincal calibrate``);
        ``path`` may also be the folder's ``calibration.json`` or ``calibrated.yaml``."""
        from pincal.io.folders import warn_leftovers
        from pincal.io.records import read_record

        record = calibration_record_path(path)
        warn_leftovers(record.parent)  # a previous version, moved aside, never removed
        cal = replace(cls.from_dict(read_record(record, SCHEMA), source=str(record)),
                      source=str(record.parent))
        given = Path(path)
        if given.is_file() and given.name != RECORD_FILE:
            _check_geometry_file_matches(cal, given)
        return cal

    def to_urdf(self, path: str | os.PathLike[str], *, force: bool = False) -> list[Path]:
        """The calibrated robot's URDF (and its closure sidecar) at ``path``."""
        from pincal.mechanisms import mechanism

        robot = self.require_geometry("a URDF")
        return mechanism(self.mechanism).write_urdf(robot, path, force=force)

    def export(self, *, force: bool = False, controller: Any = None,
               **outputs: str | os.PathLike[str]) -> list[Path]:
        """The calibrated robot for other tools: ``urdf=``, ``control=``, ``ros2=``,
        ``python=``, ``c_header=`` paths (``ros2_node=`` names the ROS 2 node). The Python
        module and the C header also hold the command correction for a controller that keeps
        the nominal robot (or ``controller``, a robot)."""
        from pincal.mechanisms import mechanism

        node = outputs.pop("ros2_node", None)
        if not outputs:
            raise UsageError("nothing to export: give at least one of urdf=, control=, ros2=, "
                             "python=, c_header=")
        extra: dict[str, Any] = {} if node is None else {"ros2_node": str(node)}
        extra["controller"] = self.nominal if controller is None else controller
        robot = self.require_geometry("export")
        return mechanism(self.mechanism).export(robot, outputs, force=force, **extra)

    def with_provenance(self, provenance: Mapping[str, Any]) -> Calibration:
        """A copy with ``provenance`` (what produced it: the command, its inputs)."""
        return replace(self, provenance=dict(provenance))


def calibration_record_path(path: str | os.PathLike[str]) -> Path:
    """The ``calibration.json`` of a calibration folder, of its ``calibrated.yaml`` or itself."""
    p = Path(path)
    if p.is_dir():
        record = p / RECORD_FILE
        if not record.is_file():
            raise InputError(f"no {RECORD_FILE} here: expected a calibration folder written by "
                             "`pincal calibrate` (calibration.json, calibrated.yaml)", source=str(p))
        return record
    if not p.exists() and p.name == CALIBRATED_FILE and p.with_name(RECORD_FILE).is_file():
        return p.with_name(RECORD_FILE)  # a calibration that wrote no geometry: the record says why
    if not p.exists():
        raise MissingFileError("calibration not found: give the folder `pincal calibrate -o DIR` "
                         "wrote, or its calibrated.yaml", source=str(p))
    if p.name == RECORD_FILE:
        return p
    record = p.with_name(RECORD_FILE)
    if not record.is_file():
        raise InputError(f"no {RECORD_FILE} beside it: this is a geometry file, not a calibration "
                         f"folder (commands that take a calibration need the folder `pincal "
                         f"calibrate` wrote; for a plain geometry give --nominal)", source=str(p))
    return record


def _check_geometry_file_matches(cal: Calibration, path: Path) -> None:
    """Refuse a ``calibrated.yaml`` / ``nominal.yaml`` that differs from the record
    (edited or replaced by hand: which one is meant would be a guess)."""
    from pincal.mechanisms import mechanism

    mech = mechanism(cal.mechanism)
    which = {CALIBRATED_FILE: cal.calibrated, NOMINAL_FILE: cal.nominal}.get(path.name)
    if which is None and path.name == CALIBRATED_FILE:
        raise InputError(f"{RECORD_FILE} beside it says this calibration wrote no geometry "
                         f"({cal.no_geometry_reason}), so {CALIBRATED_FILE} is not its own: "
                         "remove it, or recalibrate", source=str(path))
    if which is None:
        return
    on_disk = mech.load(path)
    a, b = mech.robot_to_dict(on_disk), mech.robot_to_dict(which)
    if not _close(a, b):
        raise InputError(f"{path.name} differs from {RECORD_FILE} beside it (edited by hand?): "
                         "recalibrate, or restore the file `pincal calibrate` wrote",
                         source=str(path))


def _close(a: Any, b: Any, rel: float = 1e-12) -> bool:
    """Whether two JSON-like values agree, numbers to ``rel`` (files print 15 digits)."""
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, Sequence) and isinstance(b, Sequence) and not isinstance(a, str):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) \
            and not isinstance(a, bool) and not isinstance(b, bool):
        return abs(a - b) <= rel * max(abs(a), abs(b), 1.0)
    return a == b
