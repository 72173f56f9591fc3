"""The 6-UPS Gough-Stewart platform: geometry, analytic kinematics, URDF, error models."""

from pincal.mechanisms.hexapod.geometry import POSE_NAMES, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import (
    FKResult,
    forward_kinematics,
    inverse_kinematics,
    leg_jacobian,
    leg_lengths,
)

__all__ = [
    "HexapodGeometry",
    "POSE_NAMES",
    "FKResult",
    "forward_kinematics",
    "inverse_kinematics",
    "leg_jacobian",
    "leg_lengths",
]
