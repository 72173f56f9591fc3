"""pincal: kinematic calibration of parallel (closed-chain) robots on Pinocchio.

The front door::

    import pincal
    robot = pincal.load_geometry("seed-hexapod")            # or a geometry file
    meas = pincal.read_measurements("meas.csv", robot)
    cal = pincal.calibrate(robot, meas, method="linf")       # a pincal.Calibration
    cal.write("cal-linf")                                    # calibration.json + calibrated.yaml
    print(pincal.validate(cal, pincal.read_measurements("check.csv", robot)).after)
    cert = pincal.certify(cal, instrument_bound=1e-5)        # SI: metres

Every name is imported on first use, so ``import pincal`` stays fast.

Conventions used throughout the package
---------------------------------------
* **Units**: SI inside (metres, radians), in every Python argument and result.
  Files carry their units explicitly (a ``units:`` block in YAML, a ``_mm`` /
  ``_deg`` suffix on CSV columns); conversion happens only at the file boundary.
* **Poses**: ``q = [x, y, z, roll, pitch, yaw]``, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
  (paper eq. 2). ``R`` maps platform coordinates to base coordinates; ``t`` is
  the platform origin in the base frame.
* **Frames in names**: a vector's name ends with the frame it is expressed in
  (``a_platform``, ``b_base``); a transform is ``A_T_B`` (maps B coordinates to
  A coordinates): ``instrument_T_base``, ``output_T_target``; Pinocchio objects
  keep Pinocchio's ``oMi`` style.
* **Pose errors**: ``[t_a - t_b, log(R_a R_b^T)]`` -- position error and
  rotation vector, both in the base frame (the paper's eq. 9 ``δω``).
"""

from __future__ import annotations

import importlib
from typing import Any

from pincal.exceptions import (  # noqa: E402 - light, and needed to catch errors
    ConvergenceError,
    InputError,
    NumericalError,
    PincalError,
    PincalWarning,
    SingularityError,
    SolverError,
    UsageError,
)

#: Public name -> the module that defines it (imported on first use).
_LAZY: dict[str, str] = {
    # the workflow
    "load_geometry": "pincal.workflow",
    "read_measurements": "pincal.workflow",
    "write_measurements": "pincal.workflow",
    "plan": "pincal.workflow",
    "simulate": "pincal.workflow",
    "perturb": "pincal.workflow",
    "calibrate": "pincal.workflow",
    "validate": "pincal.workflow",
    "certify": "pincal.workflow",
    "write_certificate": "pincal.workflow",
    "read_certificate": "pincal.workflow",
    "forward_kinematics": "pincal.workflow",
    "inverse_kinematics": "pincal.workflow",
    "run_demo": "pincal.demo",
    "compensate": "pincal.compensation",
    "correction_grid": "pincal.compensation",
    # results
    "Calibration": "pincal.calibration",
    "Frames": "pincal.calibration",
    "ValidationResult": "pincal.validation",
    "Certificate": "pincal.certificate.results",
    "Design": "pincal.design",
    "Measurements": "pincal.measurements",
    "Indicators": "pincal.metrics",
    "Identifiability": "pincal.identify.identifiability",
    "Compensation": "pincal.compensation",
    "CorrectionGrid": "pincal.compensation",
    "identifiability": "pincal.workflow",
    "design_space": "pincal.workflow",
    # building blocks for notebooks and studies
    "analyse_identifiability": "pincal.identify.identifiability",
    "pose_error": "pincal.rotations",
    "indicators": "pincal.metrics",
    "finite_difference_jacobian": "pincal.error_models.base",
}

__all__ = [
    "__version__",
    "PincalError",
    "InputError",
    "UsageError",
    "NumericalError",
    "ConvergenceError",
    "SingularityError",
    "SolverError",
    "PincalWarning",
    *_LAZY,
]


def _version() -> str:
    # importlib.metadata costs ~50 ms: looked up on first use, not by every command.
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pincal")
    except PackageNotFoundError:  # running from a source tree without installation
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        globals()[name] = value = _version()
        return value
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'pincal' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
