"""Any robot described by a URDF and its sidecar, as a :class:`~pincal.mechanisms.Mechanism`.

Serial arms (no closures), closed chains with a floating platform (the
hexapod's URDF), closed chains whose output is a frame of a leg (a Delta, a
five-bar) and Gepetto's example-parallel-robots models all go through the same
code: :class:`~pincal.model.closed_chain.ClosedChainModel` for the kinematics,
the generic :class:`~pincal.error_models.placement.PlacementModel` (every joint
placement, joint offset and closure anchor, reduced to a base set by the
identification) and the measurement frames. Readings are the actuated joints'
values (rad for revolute joints, m for prismatic ones); measurement files name
one column per actuated joint with its unit (``shoulder_pan_joint_deg``,
``leg1_prismatic_mm``). Workspaces are in joint space: the sidecar's
``workspace: {joints: ...}`` or the URDF's joint limits.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from pincal.choices import SIMULATED_INSTRUMENTS
from pincal.exceptions import ConvergenceError, InputError, UsageError
from pincal.mechanisms import Mechanism
from pincal.mechanisms.urdf.robot import UrdfRobot

if TYPE_CHECKING:
    from pincal.calibration import Calibration
    from pincal.certificate.results import Certificate
    from pincal.design import DesignSpace
    from pincal.error_models.base import ErrorModel
    from pincal.instruments import Instrument
    from pincal.measurements import Measurements

__all__ = ["UrdfMechanism", "robot_from_description"]


def robot_from_description(urdf_xml: str, spec: Any, *, source: str) -> UrdfRobot:
    """A robot of a description; gains and measurement frames a pincal-written sidecar holds
    (``transmissions``, ``measurement_frames``) are read back."""
    extra = dict(spec.extra)
    gains = None
    tr = extra.get("transmissions")
    if isinstance(tr, Mapping):
        try:
            gains = [float(dict(tr.get(n) or {}).get("gain", 1.0)) for n in spec.actuated_joints]
        except (TypeError, ValueError):
            raise InputError("transmissions: expected {joint: {gain: number}}",
                             source=source) from None
    mf = extra.get("measurement_frames") or {}
    robot = UrdfRobot(name=spec.robot or Path(source).stem, urdf_xml=urdf_xml, spec=spec,
                      gains=gains, instrument_T_base=mf.get("instrument_T_base"),
                      output_T_target=mf.get("output_T_target"), source=source)
    robot.chain.home_configuration()  # the mechanism must assemble at home: refuse it now
    return robot


class UrdfMechanism(Mechanism):
    """Any mechanism from a URDF and its closure sidecar (module docstring)."""

    name = "urdf"

    # ------------------------------------------------------------ robots and files
    def load(self, spec: str | os.PathLike[str]) -> UrdfRobot:
        from pincal.io.closures_file import read_description
        from pincal.io.yaml_safe import load_yaml_file
        from pincal.mechanisms.urdf.presets import preset_path
        from pincal.mechanisms.urdf.robot_file import is_robot_file_dict, robot_from_dict

        p = preset_path(str(spec)) or Path(spec)
        if p.is_dir() and (p / "calibrated.yaml").is_file():
            p = p / "calibrated.yaml"  # a calibration folder: the calibrated robot
        if p.is_file() and p.suffix.lower() in (".yaml", ".yml"):
            data = load_yaml_file(p)
            if is_robot_file_dict(data):
                return robot_from_dict(data, source=str(p))
        d = read_description(p)
        return robot_from_description(d.urdf_xml, d.spec, source=d.urdf_path)

    def robot_to_dict(self, robot: UrdfRobot) -> dict[str, Any]:
        from pincal.mechanisms.urdf.robot_file import robot_to_dict

        return robot_to_dict(robot)

    def robot_from_dict(self, data: Mapping[str, Any], *, source: str) -> UrdfRobot:
        from pincal.mechanisms.urdf.robot_file import robot_from_dict

        return robot_from_dict(data, source=source)

    def write_robot(self, path: str | os.PathLike[str], robot: UrdfRobot, *,
                    header: str = "") -> Path:
        from pincal.mechanisms.urdf.robot_file import write_robot_file

        if Path(path).suffix.lower() in (".urdf", ".xacro", ".xml"):
            # The robot file is YAML (schema pincal.robot/1, naming its URDF): a .urdf name
            # would hold YAML that no URDF reader, pincal's included, takes for a URDF.
            raise UsageError(f"{path}: a robot file is YAML (pincal.robot/1), not a URDF; "
                             "name it .yaml (every command reads it as the robot), and write a "
                             f"URDF of it with `pincal export {Path(path).with_suffix('.yaml')} "
                             f"--urdf {path}`")
        return write_robot_file(path, robot, header=header)

    def write_urdf(self, robot: UrdfRobot, path: str | os.PathLike[str], *,
                   force: bool) -> list[Path]:
        from pincal.mechanisms.urdf.robot_file import write_calibrated_urdf

        return write_calibrated_urdf(robot, path, force=force)

    def export(self, robot: UrdfRobot, outputs: Mapping[str, str | os.PathLike[str]], *,
               force: bool, controller: Any = None, **options: Any) -> list[Path]:
        unknown = [k for k in outputs if k != "urdf"]
        if unknown:
            raise UsageError(f"export: a {self.name} robot exports --urdf (the calibrated URDF "
                             f"and its sidecar); the --{', --'.join(u.replace('_', '-') for u in unknown)} "
                             f"export{'s exist' if len(unknown) > 1 else ' exists'} for the "
                             "hexapod only")
        return self.write_urdf(robot, outputs["urdf"], force=force)

    def read_measurements(self, path: str | os.PathLike[str], robot: UrdfRobot) -> Measurements:
        from pincal.io.measurement_file import read_measurements

        return read_measurements(path, joints=list(zip(robot.actuated_joints, robot.joint_units)))

    def error_model(self, robot: UrdfRobot, model: str = "placement", *,
                    unknown_frames: Sequence[str] = (), gains: bool = False, **kw: Any
                    ) -> ErrorModel:
        from pincal.mechanisms.urdf.calibration import make_model

        return make_model(robot, model, tuple(unknown_frames), gains=gains, **kw)

    def rot_weight(self, robot: UrdfRobot) -> float:
        return robot.characteristic_length()

    # ------------------------------------------------------------ kinematics
    def inverse_kinematics(self, robot: UrdfRobot, poses: np.ndarray, *,
                           position_only: bool | None = None) -> np.ndarray:
        """Readings for poses of the measured frame (numerical, from home; a serial arm's
        solution is the one Newton reaches from home, a redundant arm's the nearest). A
        mechanism with fewer than 6 actuated joints (a Delta, a five-bar) is commanded by
        the position only: its orientation follows (``position_only`` overrides)."""
        from pincal.rotations import rpy_to_matrix

        chain = robot.chain
        if position_only is None:
            position_only = chain.n_actuated < 6
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        out = np.empty((len(poses), chain.n_actuated))
        bad = []
        for k, row in enumerate(poses):
            oM = pin.SE3(rpy_to_matrix(row[3:]), row[:3].copy())
            sol = chain.inverse(oM, position_only=position_only)
            if not sol.converged:
                bad.append(k + 1)
            out[k] = chain.actuated(sol.q)
        if bad:
            raise ConvergenceError(f"{robot.name}: inverse kinematics did not converge for rows "
                                   f"{bad[:10]} (pose outside the reachable workspace, or far "
                                   "from home on another branch)", rows=bad)
        return robot.readings_of(out)

    def forward_kinematics(self, robot: UrdfRobot, readings: np.ndarray) -> np.ndarray:
        from pincal.mechanisms.urdf.kinematics import forward_poses

        return forward_poses(robot, readings)

    def reading_limits(self, robot: UrdfRobot) -> np.ndarray | None:
        return robot.joint_limits()

    # ------------------------------------------------------------ the workflow
    def calibrate(self, robot: UrdfRobot, measurements: Measurements, *,
                  provenance: Mapping[str, Any] | None = None, **options: Any) -> Calibration:
        from pincal.mechanisms.urdf.calibration import calibrate_robot

        self.check_plausible(robot, measurements, unknown_frames=options.get("unknown_frames", ()))
        return calibrate_robot(robot, measurements, provenance=dict(provenance or {}), **options)

    def check_plausible(self, robot: UrdfRobot, measurements: Measurements, *,
                        unknown_frames: Sequence[str] = ()) -> None:
        from pincal.mechanisms.urdf.calibration import check_plausibility

        check_plausibility(robot, measurements)

    def observe(self, robot: UrdfRobot, readings: np.ndarray,
                frames: tuple[np.ndarray | None, np.ndarray | None]) -> np.ndarray:
        from pincal.error_models.frames import observed_poses

        return observed_poses(self.forward_kinematics(robot, readings), *frames)

    def certify(self, calibration: Calibration, measurements: Measurements, *,
                instrument: str = "points", bound: float | None = None,
                angle_bound: float | None = None, confidence: float | None = 0.95,
                sigma: float | None = None, targets: np.ndarray | None = None,
                samples: int = 600, map_resolution: int = 11,
                max_condition: float | None = None, seed: int = 0, prove: bool = True,
                proof_time: float = 100.0, proof_tolerance: float = 0.2,
                proof_cells: int = 40000, frame: str | None = None) -> Certificate:
        """The hexapod's certificates for a URDF robot, in joint space, with a Hessian
        estimate of the remainder and no branch and bound (``prove`` and the proof budgets
        are accepted and have no effect; the certificate says so):
        :mod:`pincal.mechanisms.urdf.certification`. With the instrument frame identified
        the pose error is bounded in calibrate's base frame only (``frame="base"``)."""
        from pincal.certificate import SearchOptions
        from pincal.mechanisms.urdf.certification import certify_urdf

        identified = "instrument" in calibration.frames.identified
        if frame not in (None, "base", "instrument"):
            raise UsageError(f"certify: frame {frame!r}: expected instrument or base")
        if frame == "instrument" and identified:
            raise UsageError("certify: frame 'instrument' is not available for URDF robots: "
                             "their certificate bounds the pose error in calibrate's base frame "
                             "(frame 'base')")

        if angle_bound is not None and bound is None:
            raise UsageError("an angle bound needs the length bound it pairs with")
        aw = calibration.options.get("axis_weights")
        options = SearchOptions(samples=samples, map_resolution=map_resolution, seed=seed,
                                prove=False)
        cert = certify_urdf(
            calibration.calibrated, measurements, instrument=instrument, bound=bound,
            angle_bound=angle_bound, confidence=confidence, sigma=sigma, targets=targets,
            rot_weight=calibration.rot_weight,
            axis_weights=None if aw is None else np.asarray(aw, dtype=float),
            identified_frames=calibration.frames.identified,
            instrument_by_session=calibration.frames.by_session,
            gains=bool(calibration.options.get("gains")),
            base_parameters=[p.name for p in calibration.parameters if p.identifiable],
            nominal=calibration.nominal,
            max_condition=100.0 if max_condition is None else float(max_condition),
            options=options)
        if calibration.frames.identified:
            cert.error_frame = "base"
            cert.frame_note = ("the pose error in calibrate's frames (the robot keeps its "
                               "calibrated base and tool placements)")
        return cert

    def design_space(self, robot: UrdfRobot, *, model: str = "physical",
                     components: Sequence[bool] = (True,) * 6,
                     max_condition: float | None = None) -> DesignSpace:
        from pincal.mechanisms.urdf.calibration import joint_design_space

        return joint_design_space(robot, model=model, components=tuple(components))

    def instrument(self, kind: str, robot: UrdfRobot, *, sigma: float,
                   distribution: str = "gaussian", targets: np.ndarray | None = None) -> Instrument:
        from pincal.instruments import target_instrument

        found = target_instrument(kind, target_radius=0.1,
                                  rot_length=robot.characteristic_length(), sigma=sigma,
                                  distribution=distribution, targets=targets)
        if found is not None:
            return found
        raise UsageError(f"instrument {kind!r}: valid for a {self.name} robot: points, position, "
                         f"pose (of {', '.join(SIMULATED_INSTRUMENTS)})")

    def simulate(self, nominal: UrdfRobot, actual: UrdfRobot, poses: np.ndarray | None,
                 instrument: Instrument, rng: np.random.Generator, *, ids: Sequence[str] = (),
                 source: str = "<simulation>", readings: np.ndarray | None = None
                 ) -> Measurements:
        """Measurements of ``actual`` at ``readings`` (joint space), or commanded at ``poses``
        by a controller that believes ``nominal`` (its inverse kinematics)."""
        from pincal.error_models.frames import observed_poses
        from pincal.measurements import Measurements

        if readings is None:
            if poses is None:
                raise UsageError("simulate: give the poses to command or the joint readings")
            readings = self.inverse_kinematics(nominal, poses)
        readings = np.atleast_2d(np.asarray(readings, dtype=float))
        if readings.shape[1] != nominal.chain.n_actuated:
            raise UsageError(f"simulate: {readings.shape[1]} readings per row for "
                             f"{nominal.chain.n_actuated} actuated joints")
        commanded = self.forward_kinematics(nominal, readings)
        true = self.forward_kinematics(actual, readings)
        frames = (actual.instrument_T_base, actual.output_T_target)
        reading = instrument.measure(observed_poses(true, *frames), rng,
                                     commanded=observed_poses(commanded, *frames))
        return Measurements(readings, reading.poses, components=reading.components,
                            ids=tuple(ids), source=source)

    def perturb(self, nominal: UrdfRobot, *, errors: str | None = None,
                sigma: float | None = None,
                rng: np.random.Generator | None = None) -> tuple[UrdfRobot, Any]:
        from pincal.mechanisms.urdf.calibration import random_errors

        if errors is not None:
            raise UsageError(f"perturb: named error sets exist for the hexapod only; give a "
                             f"{self.name} robot random errors with sigma [m]")
        if not (sigma is not None and np.isfinite(sigma) and sigma > 0):
            raise UsageError(f"perturb: sigma {sigma}: expected a positive length [m]")
        return random_errors(nominal, float(sigma),
                             rng if rng is not None else np.random.default_rng(0))
