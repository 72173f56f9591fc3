"""pincal: kinematic calibration of parallel (closed-chain) robots on Pinocchio.

Conventions used throughout the package
---------------------------------------
* **Units**: SI inside (metres, radians). Files carry their units explicitly
  (a ``units:`` block in YAML, a ``_mm`` / ``_deg`` suffix on CSV columns);
  conversion happens only at the file boundary.
* **Poses**: ``q = [x, y, z, roll, pitch, yaw]``, ``R = Rz(yaw) Ry(pitch) Rx(roll)``
  (paper eq. 2). ``R`` maps platform coordinates to base coordinates; ``t`` is
  the platform origin in the base frame.
* **Frames in names**: a vector's name ends with the frame it is expressed in
  (``a_platform``, ``b_base``); a transform is ``A_T_B`` (maps B coordinates to
  A coordinates); Pinocchio objects keep Pinocchio's ``oMi`` style.
* **Pose errors**: ``[t_a - t_b, log(R_a R_b^T)]`` -- position error and
  rotation vector, both in the base frame (the paper's eq. 9 ``δω``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("pincal")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from pincal.exceptions import (  # noqa: E402
    ConvergenceError,
    InputError,
    NumericalError,
    PincalError,
    PincalWarning,
    SingularityError,
    SolverError,
    UsageError,
)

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
]
