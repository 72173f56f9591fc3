"""The hexapod as a :class:`~pincal.mechanisms.Mechanism`: what the front door calls."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pincal.choices import EXPORTS, SIMULATED_INSTRUMENTS
from pincal.exceptions import UsageError, warn
from pincal.mechanisms import Mechanism
from pincal.mechanisms.hexapod.geometry import HexapodGeometry

if TYPE_CHECKING:
    from pincal.calibration import Calibration
    from pincal.certificate.results import Certificate
    from pincal.design import DesignSpace
    from pincal.error_models.base import ErrorModel
    from pincal.instruments import Instrument
    from pincal.measurements import Measurements

__all__ = ["HexapodMechanism"]



class HexapodMechanism(Mechanism):
    """The 6-UPS Gough-Stewart platform."""

    name = "hexapod"

    # ------------------------------------------------------------ robots and files
    def load(self, spec: str | os.PathLike[str]) -> HexapodGeometry:
        from pincal.mechanisms.hexapod.geometry_file import load_geometry

        return load_geometry(spec)

    def robot_to_dict(self, robot: HexapodGeometry) -> dict[str, Any]:
        from pincal.mechanisms.hexapod.geometry_file import geometry_to_dict

        d = geometry_to_dict(robot, units=("m", "rad"), precise=True)
        d["file_units"] = dict(robot.metadata.get("units") or {"length": "mm", "angle": "deg"})
        return d

    def robot_from_dict(self, data: Mapping[str, Any], *, source: str) -> HexapodGeometry:
        from pincal.mechanisms.hexapod.geometry_file import geometry_from_dict

        d = dict(data)
        units = d.pop("file_units", None)
        g = geometry_from_dict(d, source=source)
        if units:
            g = g.replace(metadata={**g.metadata, "units": dict(units)})
        return g

    def write_robot(self, path: str | os.PathLike[str], robot: HexapodGeometry, *,
                    header: str = "") -> Path:
        from pincal.mechanisms.hexapod.geometry_file import write_geometry

        return write_geometry(path, robot, force=True, header=header or None)

    def write_urdf(self, robot: HexapodGeometry, path: str | os.PathLike[str], *,
                   force: bool) -> list[Path]:
        from pincal.mechanisms.hexapod.urdf import write_urdf

        return list(write_urdf(robot, path, force=force))

    def export(self, robot: HexapodGeometry, outputs: Mapping[str, str | os.PathLike[str]], *,
               force: bool, ros2_node: str = "hexapod_controller",
               controller: HexapodGeometry | None = None, **options: Any) -> list[Path]:
        from pincal import export as ex
        from pincal.io.atomic import check_writable

        unknown = [k for k in outputs if k not in EXPORTS]
        if unknown or options:
            raise UsageError(f"export: unknown output(s) {', '.join(unknown + list(options))}; "
                             f"valid: {', '.join(EXPORTS)}")
        for target in outputs.values():
            check_writable(target, force=force)
        written: list[Path] = []
        if "urdf" in outputs:
            written += list(ex.export_urdf(robot, outputs["urdf"], force=force))
        if "control" in outputs:
            written.append(ex.export_control_json(robot, outputs["control"], force=force))
        if "ros2" in outputs:
            written.append(ex.export_ros2_params(robot, outputs["ros2"], node=ros2_node,
                                                 force=force))
        if "python" in outputs:
            written.append(ex.export_python_module(robot, outputs["python"],
                                                   controller=controller, force=force))
        if "c_header" in outputs:
            written.append(ex.export_c_header(robot, outputs["c_header"], controller=controller,
                                              force=force))
        return written

    def read_measurements(self, path: str | os.PathLike[str],
                          robot: HexapodGeometry) -> Measurements:
        from pincal.io.measurement_file import read_measurements

        return read_measurements(path, geometry=robot)

    def error_model(self, robot: HexapodGeometry, model: str, *,
                    unknown_frames: Sequence[str] = (), gains: bool = False) -> ErrorModel:
        from pincal.mechanisms.hexapod.calibration import make_model

        return make_model(robot, model, tuple(unknown_frames), gains=gains)

    def rot_weight(self, robot: HexapodGeometry) -> float:
        return robot.characteristic_length()

    # ------------------------------------------------------------ kinematics
    def inverse_kinematics(self, robot: HexapodGeometry, poses: np.ndarray) -> np.ndarray:
        from pincal.mechanisms.hexapod.kinematics import inverse_kinematics

        return inverse_kinematics(robot, poses)

    def forward_kinematics(self, robot: HexapodGeometry, readings: np.ndarray) -> np.ndarray:
        from pincal.mechanisms.hexapod.kinematics import forward_kinematics

        return forward_kinematics(robot, readings).poses

    def workspace_box(self, robot: HexapodGeometry) -> np.ndarray | None:
        return None if robot.workspace is None else robot.workspace_absolute()

    def reading_limits(self, robot: HexapodGeometry) -> np.ndarray | None:
        return None if robot.stroke is None else np.tile(np.asarray(robot.stroke, float), (6, 1))

    # ------------------------------------------------------------ the workflow
    def calibrate(self, robot: HexapodGeometry, measurements: Measurements, *,
                  provenance: Mapping[str, Any] | None = None, **options: Any) -> Calibration:
        from pincal.mechanisms.hexapod.calibration import calibrate_hexapod, calibration_record
        from pincal.mechanisms.hexapod.input_checks import (
            check_measurements,
            check_readings_in_stroke,
        )

        check_readings_in_stroke(robot, measurements.readings, source=measurements.source)
        if len(measurements.session_names) > 1 and "instrument" not in options.get(
                "unknown_frames", ()):
            from pincal.mechanisms.hexapod.calibration import make_model

            make_model(robot, "physical", options.get("unknown_frames", ()),
                       session_names=measurements.session_names)  # raises the UsageError
        self.check_plausible(robot, measurements, unknown_frames=options.get("unknown_frames", ()))
        check_measurements(robot, measurements, source=measurements.source)
        result = calibrate_hexapod(robot, measurements, **options)
        from pincal.mechanisms.hexapod.input_checks import home_outside_stroke

        message = "" if result.calibrated is None else home_outside_stroke(result.calibrated)
        if message:
            message = (f"the calibrated geometry: {message}; its home is a reference pose, "
                       "commands near it may need readings outside the stroke")
            warn(message)
            result.warnings.append(message)
        recorded = dict(options)
        held = recorded.pop("held_out", None)
        if held is not None:
            recorded["held_out"] = {"source": held.source, "poses": len(held),
                                    "sha256": held.checksum}
        rot = options.get("rot_weight")
        recorded["rot_weight"] = robot.characteristic_length() if rot is None else float(rot)
        recorded["unknown_frames"] = list(options.get("unknown_frames", ()))
        if recorded.get("axis_weights") is not None:
            recorded["axis_weights"] = [float(v) for v in recorded["axis_weights"]]
        return calibration_record(result, robot, measurements, options=recorded,
                                  provenance=dict(provenance or {}))

    def check_plausible(self, robot: HexapodGeometry, measurements: Measurements, *,
                        unknown_frames: Sequence[str] = ()) -> None:
        """Refuse measurements whose poses cannot come from their readings (wrong units, a
        missing gain, an unknown instrument frame), per measurement session."""
        from pincal.mechanisms.hexapod.input_checks import check_plausibility

        names = measurements.session_names
        for k in range(len(names)):
            part = measurements if len(names) == 1 else measurements.subset(
                measurements.session_index == k)
            check_plausibility(robot, part, unknown_frames=unknown_frames,
                               source=measurements.source if len(names) == 1
                               else f"{measurements.source} (session {names[k]})")

    def observe(self, robot: HexapodGeometry, readings: np.ndarray,
                frames: tuple[np.ndarray | None, np.ndarray | None]) -> np.ndarray:
        from pincal.error_models.frames import observed_poses
        from pincal.mechanisms.hexapod.kinematics import forward_kinematics

        return observed_poses(forward_kinematics(robot, readings).poses, *frames)

    def certify(self, calibration: Calibration, measurements: Measurements, *,
                instrument: str = "points", bound: float | None = None,
                angle_bound: float | None = None, confidence: float | None = 0.95,
                sigma: float | None = None, targets: np.ndarray | None = None,
                samples: int = 600, map_resolution: int = 11,
                max_condition: float | None = None, seed: int = 0, prove: bool = True,
                proof_time: float = 100.0, proof_tolerance: float = 0.2,
                proof_cells: int = 40000, frame: str | None = None) -> Certificate:
        from pincal.certificate import SearchOptions, certify_problem
        from pincal.mechanisms.hexapod.certification import (
            ERROR_FRAMES,
            frame_note,
            instrument_model,
        )

        frame = "instrument" if frame is None else frame
        if frame not in ERROR_FRAMES:
            raise UsageError(f"certify: frame {frame!r}: expected one of "
                             f"{', '.join(ERROR_FRAMES)}")

        kappa = None
        if angle_bound is not None:
            if bound is None:
                raise UsageError("an angle bound needs the length bound it pairs with")
            kappa = float(angle_bound) / float(bound)
        model = instrument_model(instrument, calibration.calibrated, targets_platform=targets,
                                 angle_per_length=kappa)
        problem = self.certification_problem(calibration, measurements,
                                             max_condition=max_condition, error_frame=frame)
        options = SearchOptions(samples=samples, map_resolution=map_resolution, seed=seed,
                                prove=prove, prove_time=proof_time, tolerance=proof_tolerance,
                                prove_cells=proof_cells)
        cert = certify_problem(problem, model, bound=bound, confidence=confidence, sigma=sigma,
                               options=options)
        identified = tuple(calibration.frames.identified)
        if identified:
            cert.error_frame = frame
            cert.frame_note = frame_note(identified, frame, measurements.position_only,
                                         measurements.session_names)
        return cert

    def certification_problem(self, calibration: Calibration, measurements: Measurements, *,
                              max_condition: float | None = None,
                              error_frame: str = "instrument") -> Any:
        """The certificate's linearised problem for ``calibration`` on ``measurements``: its
        rows weighted as in the fit, each session seen through its own instrument frame,
        the identified frames as nuisance parameters."""
        from pincal.mechanisms.hexapod.certification import certification_problem
        from pincal.mechanisms.hexapod.design import DEFAULT_MAX_CONDITION

        aw = calibration.options.get("axis_weights")
        return certification_problem(
            calibration.calibrated, measurements, rot_weight=calibration.rot_weight,
            axis_weights=None if aw is None else np.asarray(aw, dtype=float),
            identified_frames=calibration.frames.identified,
            instrument_by_session=calibration.frames.by_session,
            gains=bool(calibration.options.get("gains")) or any(
                p.name == "k_1" for p in calibration.parameters),
            nominal=calibration.nominal,
            max_condition=DEFAULT_MAX_CONDITION if max_condition is None else max_condition,
            error_frame=error_frame)

    def design_space(self, robot: HexapodGeometry, *, model: str = "physical",
                     components: Sequence[bool] = (True,) * 6,
                     max_condition: float | None = None) -> DesignSpace:
        from pincal.mechanisms.hexapod.design import DEFAULT_MAX_CONDITION, hexapod_design_space

        return hexapod_design_space(robot, model=model, components=tuple(components),
                                    max_condition=DEFAULT_MAX_CONDITION if max_condition is None
                                    else max_condition)

    def instrument(self, kind: str, robot: HexapodGeometry, *, sigma: float,
                   distribution: str = "gaussian", targets: np.ndarray | None = None) -> Instrument:
        from pincal.instruments import DistanceInstrument, target_instrument

        radius = robot.characteristic_length()
        found = target_instrument(kind, target_radius=radius, rot_length=radius, sigma=sigma,
                                  distribution=distribution, targets=targets)
        if found is not None:
            return found
        if kind == "distances":
            inst = DistanceInstrument.default(radius, 0.5 * float(robot.home_pose[2]), sigma)
            inst.distribution = distribution
            return inst
        raise UsageError(f"instrument {kind!r}: valid: {', '.join(SIMULATED_INSTRUMENTS)}")

    def simulate(self, nominal: HexapodGeometry, actual: HexapodGeometry,
                 poses: np.ndarray | None, instrument: Instrument, rng: np.random.Generator, *,
                 ids: Sequence[str] = (), source: str = "<simulation>",
                 readings: np.ndarray | None = None) -> Measurements:
        from pincal.mechanisms.hexapod.kinematics import forward_kinematics
        from pincal.mechanisms.hexapod.simulate import simulate_measurements

        if readings is not None:  # commanded in joint space: the nominal poses there
            poses = forward_kinematics(nominal, readings).poses

        return simulate_measurements(nominal, actual, poses, instrument, rng, ids=tuple(ids),
                                     source=source).measurements

    def perturb(self, nominal: HexapodGeometry, *, errors: str | None = None,
                sigma: float | None = None,
                rng: np.random.Generator | None = None) -> tuple[HexapodGeometry, Any]:
        from pincal.mechanisms.hexapod.error_tables import load_error_set, random_error_set

        if (errors is None) == (sigma is None):
            raise UsageError("perturb: give either errors (a paper table name or an error CSV) "
                             "or sigma (random errors) [m]")
        if errors is not None:
            error_set = load_error_set(errors)
        else:
            if not (sigma is not None and np.isfinite(sigma) and sigma > 0):
                raise UsageError(f"perturb: sigma {sigma}: expected a positive length [m]")
            error_set = random_error_set(float(sigma), rng if rng is not None
                                         else np.random.default_rng(0))
        return error_set.actual(nominal), error_set
