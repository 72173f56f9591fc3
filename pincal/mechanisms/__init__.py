"""Mechanisms: each a sibling package that implements :class:`Mechanism`, and their registry.

Generic code (``pincal.model``, ``pincal.error_models``, ``pincal.identify``,
``pincal.certificate``) never imports a mechanism. The front door
(:mod:`pincal.workflow`) and the calibration record (:mod:`pincal.calibration`)
reach a robot's mechanism through :func:`mechanism_of`: every robot object
names its mechanism in a ``mechanism`` class attribute (``"hexapod"``), and
:data:`REGISTRY` says which module implements it. A new mechanism is a new
package here plus one registry line, never an ``if`` in generic code.
"""

from __future__ import annotations

import importlib
import os
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pincal.exceptions import InputError, UsageError

if TYPE_CHECKING:
    import numpy as np

    from pincal.certificate.results import Certificate
    from pincal.design import DesignSpace
    from pincal.error_models.base import ErrorModel
    from pincal.instruments import Instrument
    from pincal.measurements import Measurements

__all__ = ["Mechanism", "REGISTRY", "mechanism", "mechanism_of", "mechanism_for_spec"]

#: Mechanism name -> ``module:Class`` implementing :class:`Mechanism`.
REGISTRY: dict[str, str] = {
    "hexapod": "pincal.mechanisms.hexapod.mechanism:HexapodMechanism",
    "urdf": "pincal.mechanisms.urdf.mechanism:UrdfMechanism",
}


class Mechanism(ABC):
    """What the front door and the calibration record need from a kind of robot.

    A *robot* is the mechanism's own geometry object (for the hexapod a
    :class:`~pincal.mechanisms.hexapod.geometry.HexapodGeometry`), in SI units.
    """

    #: The registry name, also written into every record.
    name: str = ""

    # ------------------------------------------------------------ robots and files
    @abstractmethod
    def load(self, spec: str | os.PathLike[str]) -> Any:
        """A robot from a file path or a preset name (checked: no impossible geometry)."""

    @abstractmethod
    def robot_to_dict(self, robot: Any) -> dict[str, Any]:
        """The robot as an exact JSON-able mapping (SI units, no rounding)."""

    @abstractmethod
    def robot_from_dict(self, data: Mapping[str, Any], *, source: str) -> Any:
        """The robot of :meth:`robot_to_dict`'s mapping."""

    @abstractmethod
    def write_robot(self, path: str | os.PathLike[str], robot: Any, *, header: str = "") -> Path:
        """The robot as the mechanism's human-readable geometry file, atomically."""

    @abstractmethod
    def write_urdf(self, robot: Any, path: str | os.PathLike[str], *, force: bool) -> list[Path]:
        """The robot's URDF and its closure sidecar."""

    @abstractmethod
    def export(self, robot: Any, outputs: Mapping[str, str | os.PathLike[str]], *,
               force: bool, **options: Any) -> list[Path]:
        """The robot for other tools: ``outputs`` maps a kind (``urdf``, ``control``, ``ros2``,
        ``python``, ``c_header``) to a path; the option ``controller`` (a robot: the model a
        controller keeps) adds the command correction for it to the ``python`` and
        ``c_header`` outputs."""

    @abstractmethod
    def read_measurements(self, path: str | os.PathLike[str], robot: Any) -> Measurements:
        """A measurement file, its readings in the robot's actuator unit."""

    @abstractmethod
    def error_model(self, robot: Any, model: str, *, unknown_frames: Sequence[str] = (),
                    gains: bool = False) -> ErrorModel:
        """The error model called ``model`` of ``robot`` (``physical``, ``placement``, ...)."""

    @abstractmethod
    def rot_weight(self, robot: Any) -> float:
        """The default length per radian weighting orientation residuals [m/rad]."""

    # ------------------------------------------------------------ kinematics
    @abstractmethod
    def inverse_kinematics(self, robot: Any, poses: np.ndarray) -> np.ndarray:
        """Actuator readings (N, k) for output poses (N, 6) [m, rad] in the base frame."""

    @abstractmethod
    def forward_kinematics(self, robot: Any, readings: np.ndarray) -> np.ndarray:
        """Output poses (N, 6) [m, rad] in the base frame for actuator readings (N, k)."""

    # ------------------------------------------------------------ limits (optional)
    def workspace_box(self, robot: Any) -> np.ndarray | None:
        """(6, 2) absolute limits ``[lo, hi]`` of the output pose coordinates [m, rad] the
        controller accepts, or ``None`` when the robot states none (the default)."""
        return None

    def reading_limits(self, robot: Any) -> np.ndarray | None:
        """(k, 2) limits ``[lo, hi]`` of each actuator reading (the robot's reading unit,
        lengths in m), or ``None`` when the robot states none (the default)."""
        return None

    # ------------------------------------------------------------ the workflow
    @abstractmethod
    def calibrate(self, robot: Any, measurements: Measurements, **options: Any) -> Any:
        """Identify the robot's errors from ``measurements`` (options as :func:`pincal.calibrate`);
        a :class:`pincal.Calibration` (which reads this registry, so it is not imported here)."""

    @abstractmethod
    def check_plausible(self, robot: Any, measurements: Measurements, *,
                        unknown_frames: Sequence[str] = ()) -> None:
        """Refuse (InputError) measurements whose poses cannot come from their readings on
        ``robot`` -- wrong units, a missing actuator gain, an unknown instrument frame --
        naming the file, the columns and the likely cause."""

    @abstractmethod
    def observe(self, robot: Any, readings: np.ndarray,
                frames: tuple[np.ndarray | None, np.ndarray | None]) -> np.ndarray:
        """What the instrument sees (N, 6) [m, rad] when the robot is at ``readings``:
        ``instrument_T_base . base_T_output(readings) . output_T_target``."""

    @abstractmethod
    def certify(self, calibration: Any, measurements: Measurements,
                **options: Any) -> Certificate:
        """Accuracy certificates of the calibrated robot (a :class:`pincal.Calibration`) over
        its workspace."""

    @abstractmethod
    def design_space(self, robot: Any, *, model: str, components: Sequence[bool],
                     max_condition: float | None) -> DesignSpace:
        """Where measurement poses may be placed and what they tell (for :func:`pincal.plan`)."""

    @abstractmethod
    def instrument(self, kind: str, robot: Any, *, sigma: float, distribution: str,
                   targets: np.ndarray | None) -> Instrument:
        """A simulated instrument sized for the robot."""

    @abstractmethod
    def simulate(self, nominal: Any, actual: Any, poses: np.ndarray | None,
                 instrument: Instrument, rng: np.random.Generator, *, ids: Sequence[str],
                 source: str, readings: np.ndarray | None = None) -> Measurements:
        """Measurements of ``actual`` commanded at ``poses`` with ``nominal`` (or at the
        actuated joints' ``readings`` (N, k), when given instead of poses)."""

    @abstractmethod
    def perturb(self, nominal: Any, *, errors: str | None, sigma: float | None,
                rng: np.random.Generator) -> tuple[Any, Any]:
        """``(actual robot, error set)``: ``nominal`` plus a named error set or random errors."""


_INSTANCES: dict[str, Mechanism] = {}


def mechanism(name: str) -> Mechanism:
    """The mechanism registered as ``name``."""
    if name not in REGISTRY:
        raise UsageError(f"unknown mechanism {name!r}; known: {', '.join(sorted(REGISTRY))}")
    if name not in _INSTANCES:
        module, cls = REGISTRY[name].split(":")
        _INSTANCES[name] = getattr(importlib.import_module(module), cls)()
    return _INSTANCES[name]


def mechanism_of(robot: Any) -> Mechanism:
    """The mechanism of a robot object (its ``mechanism`` attribute names it)."""
    name = getattr(robot, "mechanism", None)
    if not isinstance(name, str):
        raise UsageError(f"{type(robot).__name__} is not a robot pincal knows: load one with "
                         "pincal.load_geometry(...)")
    return mechanism(name)


def mechanism_for_spec(spec: str | os.PathLike[str]) -> Mechanism:
    """The mechanism that reads a robot file or preset name: a URDF, a closure sidecar, a
    robot file (``pincal.robot/1``), a Gepetto model's folder or ``robot.yaml`` or a URDF
    preset (``delta``, ``ur5``) is a ``urdf`` robot; anything else the hexapod's."""
    from pincal.io.yaml_safe import load_yaml_file
    from pincal.mechanisms.urdf.presets import preset_path

    p = Path(spec)
    if not p.exists() and preset_path(str(spec)) is None:
        from pincal.mechanisms.hexapod.geometry_file import preset_names
        from pincal.mechanisms.urdf.presets import urdf_preset_names

        names = preset_names() + [n for n in urdf_preset_names() if n not in preset_names()]
        if p.suffix == "" and "/" not in str(spec) and str(spec) not in preset_names():
            raise InputError(f"no robot file or preset named {str(spec)!r}; presets: "
                             f"{', '.join(names)} (and seed-hexapod.urdf, the hexapod as any "
                             "mechanism)")
    if p.is_dir() and (p / "calibrated.yaml").is_file():
        p = p / "calibrated.yaml"  # a calibration folder: its calibrated robot
    elif preset_path(str(spec)) is not None or p.is_dir() or p.suffix.lower() == ".urdf":
        return mechanism("urdf")
    if p.is_file() and p.suffix.lower() in (".yaml", ".yml"):
        data = load_yaml_file(p)
        if isinstance(data, Mapping) and (
                str(data.get("schema", "")).startswith(("pincal.closures/", "pincal.robot/"))
                or ("closed_loop" in data and "schema" not in data)):
            return mechanism("urdf")
    return mechanism("hexapod")
