"""Calibrating a hexapod: choose the error model, run the generic identification,
and turn the result into a calibrated geometry with its provenance."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pincal.error_models.base import ErrorModel
from pincal.error_models.frames import WithMeasurementFrames
from pincal.exceptions import UsageError
from pincal.identify.calibrate import CalibrationResult, calibrate
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.error_models import PhysicalModel, Seed60Model
from pincal.mechanisms.hexapod.geometry import HexapodGeometry

__all__ = ["MODELS", "make_model", "calibrate_hexapod", "FRAME_CHOICES", "write_calibration"]

MODELS = ("physical", "seed60", "placement")
FRAME_CHOICES = ("instrument", "target")


def make_model(nominal: HexapodGeometry, name: str, unknown_frames: Sequence[str] = ()) -> ErrorModel:
    """The error model ``name`` of ``nominal``, with unknown measurement frames if asked."""
    if name == "physical":
        model: ErrorModel = PhysicalModel(nominal)
    elif name == "seed60":
        model = Seed60Model(nominal)
    elif name == "placement":
        from pincal.mechanisms.hexapod.placement import HexapodPlacementModel

        model = HexapodPlacementModel(nominal)
    else:
        raise UsageError(f"model {name!r}: valid models are {', '.join(MODELS)}")
    frames = set(unknown_frames)
    bad = frames - set(FRAME_CHOICES)
    if bad:
        raise UsageError(f"unknown frame(s) {sorted(bad)}; valid: {', '.join(FRAME_CHOICES)}")
    if frames:
        model = WithMeasurementFrames(model, instrument="instrument" in frames, target="target" in frames)
    return model


def calibrate_hexapod(
    nominal: HexapodGeometry,
    measurements: Measurements,
    *,
    model: str = "physical",
    method: str = "linf",
    solver: str = "proxsuite",
    rot_weight: float | None = None,
    unknown_frames: Sequence[str] = (),
    max_iter: int | None = None,
    nominal_spec: str | None = None,
    **options: Any,
) -> CalibrationResult:
    """Calibrate ``nominal`` from ``measurements``; ``result.calibrated`` is the new geometry.

    ``rot_weight`` defaults to the mean distance of the platform joints from
    the platform's z axis [m/rad]. ``max_iter`` defaults to 20 (1 for
    ``seed60``, whose Jacobian is not the derivative of the forward
    kinematics: the paper solves it once).
    """
    em = make_model(nominal, model, unknown_frames)
    L = nominal.characteristic_length() if rot_weight is None else float(rot_weight)
    if max_iter is None:
        max_iter = 1 if model == "seed60" else 20
    result = calibrate(em, measurements, method=method, solver=solver, rot_weight=L,
                       max_iter=max_iter, **options)
    geometry = em.geometry(result.delta)
    meta = dict(nominal.metadata)
    meta.pop("calibration", None)
    block: dict[str, Any] = {
        "model": model,
        "method": method,
        "solver": result.solver,
        "solver_status": result.solver_status,
        "iterations": result.iterations,
        "converged": result.converged,
        "n_poses": len(measurements),
        "rank": result.rank,
        "n_parameters": len(result.parameters),
        "dropped_parameters": result.identifiability.dropped,
        "rot_weight_m_per_rad": L,
        "nominal": nominal.name,
        "nominal_spec": nominal_spec or nominal.name,
        "fit_max_position_mm": result.after.position_max * 1e3,
        "fit_max_orientation_deg": float(np.degrees(result.after.orientation_max)),
    }
    if "left_out" in result.notes:
        block["left_out"] = result.notes["left_out"]
        block["left_out_reason"] = result.notes.get("left_out_reason", "")
    if "measurement_frames" in result.notes:
        block["measurement_frames"] = result.notes["measurement_frames"]
    meta["calibration"] = block
    result.calibrated = geometry.replace(metadata=meta)
    return result


def write_calibration(result: CalibrationResult, out_dir: str | "os.PathLike[str]", *,
                      nominal: HexapodGeometry, provenance: dict[str, Any],
                      header: str = "", force: bool = False) -> dict[str, Any]:
    """Write ``calibrated.yaml``, ``nominal.yaml`` and ``report.json`` into ``out_dir``.

    Existing files are refused unless ``force``; each file is written atomically.
    Returns the report dict.
    """
    import json
    from pathlib import Path

    from pincal.io.atomic import atomic_write, check_writable
    from pincal.io.geometry_file import write_geometry

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        from pincal.exceptions import UsageError

        raise UsageError(f"{out}: exists and is not a folder")
    files = [out / "calibrated.yaml", out / "nominal.yaml", out / "report.json"]
    for f in files:
        check_writable(f, force=force)
    out.mkdir(parents=True, exist_ok=True)
    write_geometry(files[0], result.calibrated, force=True, header=header or None)
    write_geometry(files[1], nominal, force=True,
                   header="The nominal geometry this calibration started from")
    report = result.to_dict()
    report["provenance"] = provenance
    report["calibrated_geometry"] = "calibrated.yaml"
    report["nominal_geometry"] = "nominal.yaml"
    atomic_write(files[2], json.dumps(report, indent=2, default=float) + "\n")
    return report
