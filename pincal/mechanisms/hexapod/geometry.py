"""Geometry of a 6-UPS Gough-Stewart platform, in SI units.

Notation (paper Section 2): ``a_i`` is the centre of the spherical joint of
leg ``i`` in the *platform* frame, ``b_i`` the centre of its universal joint in
the *base* frame, ``l0_i`` the leg length at zero actuator reading (eq. 5:
``s_i = l_i - l0_i``). Variable names carry the frame: ``a_platform``,
``b_base``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pincal.exceptions import InputError
from pincal.rotations import rpy_to_matrix

__all__ = ["HexapodGeometry", "POSE_NAMES", "N_LEGS"]

N_LEGS = 6
#: Names of the pose coordinates, in order, with their SI units.
POSE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw")
POSE_UNITS_SI = ("m", "m", "m", "rad", "rad", "rad")


def _frozen(a: ArrayLike, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    arr = np.array(a, dtype=float, copy=True)
    if arr.shape != shape:
        raise InputError(f"{what}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: contains NaN or infinite values")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class HexapodGeometry:
    """A hexapod's kinematic parameters, SI units, read-only arrays.

    Attributes
    ----------
    name:
        A label for the robot.
    a_platform:
        (6, 3) spherical-joint centres ``a_i`` in the platform frame [m].
    b_base:
        (6, 3) universal-joint centres ``b_i`` in the base frame [m].
    home_pose:
        (6,) home pose ``[x, y, z, roll, pitch, yaw]`` of the platform frame
        in the base frame [m, rad].
    leg_offsets:
        (6,) ``l0_i``: leg length when the actuator reads zero [m].
    stroke:
        ``(s_min, s_max)`` actuator reading limits [m], or ``None``.
    workspace:
        (6, 2) limits ``[lo, hi]`` of each pose coordinate *relative to the
        home pose* [m, rad], or ``None``.
    metadata:
        Free-form information carried through files (e.g. a ``calibration``
        block); never used in computations.
    reading_unit:
        Unit of the actuator readings: a length unit (``m``, ``mm``, ``um``:
        readings are lengths, held in metres) or another label (``rev``,
        ``count``: readings are held in that unit).
    gains:
        (6,) actuator gains ``k_i``: leg length ``l_i = l0_i + k_i s_i``, in
        metres per reading unit (dimensionless for length readings), or
        ``None`` for 1. ``stroke`` is in reading units.
    instrument_T_base:
        Pose ``[x, y, z, roll, pitch, yaw]`` [m, rad] of the base frame in the
        measuring instrument's frame, or ``None`` (identity).
    output_T_target:
        Pose of the measured target frame in the platform frame, or ``None``.
    """

    name: str
    a_platform: NDArray[np.float64]
    b_base: NDArray[np.float64]
    home_pose: NDArray[np.float64]
    leg_offsets: NDArray[np.float64]
    stroke: tuple[float, float] | None = None
    workspace: NDArray[np.float64] | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    reading_unit: str = "m"
    gains: NDArray[np.float64] | None = None
    instrument_T_base: NDArray[np.float64] | None = None
    output_T_target: NDArray[np.float64] | None = None
    #: The mechanism this robot belongs to (:func:`pincal.mechanisms.mechanism_of`).
    mechanism: ClassVar[str] = "hexapod"

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "a_platform", _frozen(self.a_platform, (N_LEGS, 3), "platform_joints"))
        set_(self, "b_base", _frozen(self.b_base, (N_LEGS, 3), "base_joints"))
        set_(self, "home_pose", _frozen(self.home_pose, (6,), "home_pose"))
        set_(self, "leg_offsets", _frozen(self.leg_offsets, (N_LEGS,), "leg_offsets"))
        if self.stroke is not None:
            s = tuple(float(v) for v in self.stroke)
            if len(s) != 2 or not s[0] < s[1] or not all(np.isfinite(s)):
                raise InputError(f"stroke: expected [s_min, s_max] with s_min < s_max, got {s}")
            set_(self, "stroke", s)
        if self.workspace is not None:
            w = _frozen(self.workspace, (6, 2), "workspace")
            bad = [POSE_NAMES[i] for i in range(6) if not w[i, 0] <= w[i, 1]]
            if bad:
                raise InputError(f"workspace: lower limit above upper limit for {', '.join(bad)}")
            set_(self, "workspace", w)
        set_(self, "metadata", dict(self.metadata))
        if self.gains is not None:
            k = _frozen(self.gains, (N_LEGS,), "actuators.gains")
            if np.any(k == 0):
                raise InputError("actuators.gains: a gain of zero makes the leg unactuated")
            set_(self, "gains", k)
        for key in ("instrument_T_base", "output_T_target"):
            if getattr(self, key) is not None:
                set_(self, key, _frozen(getattr(self, key), (6,), f"measurement_frames.{key}"))
        if not isinstance(self.reading_unit, str) or not self.reading_unit:
            raise InputError(f"actuators.reading_unit: expected a unit name, got {self.reading_unit!r}")

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_arrays(
        cls,
        name: str,
        a_platform: ArrayLike,
        b_base: ArrayLike,
        home_pose: ArrayLike,
        leg_offsets: ArrayLike | None = None,
        **kwargs: Any,
    ) -> HexapodGeometry:
        """Build a geometry; ``leg_offsets`` default to the leg lengths at home."""
        a = np.asarray(a_platform, dtype=float)
        b = np.asarray(b_base, dtype=float)
        hp = np.asarray(home_pose, dtype=float)
        if leg_offsets is None:
            leg_offsets = home_leg_lengths(a, b, hp)
        return cls(name, a, b, hp, np.asarray(leg_offsets, dtype=float), **kwargs)

    def replace(self, **changes: Any) -> HexapodGeometry:
        """A copy with some fields changed (arrays are copied and re-validated)."""
        return dataclasses.replace(self, **changes)

    def perturbed(
        self,
        delta_a_platform: ArrayLike | None = None,
        delta_b_base: ArrayLike | None = None,
        delta_leg_offsets: ArrayLike | None = None,
        name: str | None = None,
        delta_gains: ArrayLike | None = None,
    ) -> HexapodGeometry:
        """This geometry plus errors ``δa_i`` [m], ``δb_i`` [m], ``δl0_i`` [m], ``δk_i``."""
        extra: dict[str, Any] = {}
        if delta_gains is not None:
            extra["gains"] = self.gain_values + np.asarray(delta_gains, dtype=float)
        return self.replace(
            **extra,
            name=name or self.name,
            a_platform=self.a_platform + (0 if delta_a_platform is None else np.asarray(delta_a_platform)),
            b_base=self.b_base + (0 if delta_b_base is None else np.asarray(delta_b_base)),
            leg_offsets=self.leg_offsets
            + (0 if delta_leg_offsets is None else np.asarray(delta_leg_offsets)),
        )

    # ------------------------------------------------------------------ derived
    def home_leg_vectors(self) -> NDArray[np.float64]:
        """(6, 3) leg vectors ``R a_i + t - b_i`` at the home pose, base frame [m]."""
        R = rpy_to_matrix(self.home_pose[3:])
        return self.a_platform @ R.T + self.home_pose[:3] - self.b_base

    def home_leg_directions(self) -> NDArray[np.float64]:
        """(6, 3) unit leg directions at home, base frame."""
        v = self.home_leg_vectors()
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    @property
    def readings_are_lengths(self) -> bool:
        """Whether readings are lengths (held in metres) rather than revolutions, counts, ..."""
        from pincal.units import LENGTH_UNITS

        return self.reading_unit in LENGTH_UNITS

    @property
    def reading_unit_si(self) -> str:
        """The unit readings are held in: ``m`` for length readings, else ``reading_unit``."""
        return "m" if self.readings_are_lengths else self.reading_unit

    @property
    def gain_values(self) -> NDArray[np.float64]:
        """(6,) gains ``k_i`` (ones when none are set)."""
        return np.ones(N_LEGS) if self.gains is None else self.gains

    def lengths_from_readings(self, readings: ArrayLike) -> NDArray[np.float64]:
        """Leg lengths ``l_i = l0_i + k_i s_i`` [m] for readings (..., 6) (eq. 5 with a gain)."""
        s = np.asarray(readings, dtype=float)
        return self.leg_offsets + (s if self.gains is None else self.gains * s)

    def readings_from_lengths(self, lengths: ArrayLike) -> NDArray[np.float64]:
        """Readings ``s_i = (l_i - l0_i) / k_i`` for leg lengths (..., 6) [m] (eq. 5)."""
        d = np.asarray(lengths, dtype=float) - self.leg_offsets
        return d if self.gains is None else d / self.gains

    def characteristic_length(self) -> float:
        """Mean distance of the platform joints from the platform z axis [m].

        Used as the default length-per-radian weight of orientation residuals.
        """
        return float(np.mean(np.hypot(self.a_platform[:, 0], self.a_platform[:, 1])))

    def workspace_absolute(self) -> NDArray[np.float64]:
        """(6, 2) workspace limits as absolute poses (home + relative limits)."""
        if self.workspace is None:
            raise InputError(f"geometry {self.name!r} has no workspace; add a 'workspace:' block")
        return self.workspace + self.home_pose[:, None]

    def equals(self, other: HexapodGeometry, *, atol: float = 0.0) -> bool:
        """Whether the kinematic parameters agree within ``atol`` [m, rad]."""
        pairs = [
            (self.a_platform, other.a_platform),
            (self.b_base, other.b_base),
            (self.home_pose, other.home_pose),
            (self.leg_offsets, other.leg_offsets),
            (self.gain_values, other.gain_values),
        ]
        return all(np.allclose(x, y, rtol=0.0, atol=atol) for x, y in pairs)


def home_leg_lengths(a_platform: ArrayLike, b_base: ArrayLike, home_pose: ArrayLike) -> NDArray[np.float64]:
    """Leg lengths at ``home_pose`` [m]."""
    a = np.asarray(a_platform, dtype=float)
    b = np.asarray(b_base, dtype=float)
    hp = np.asarray(home_pose, dtype=float)
    R = rpy_to_matrix(hp[3:])
    return np.linalg.norm(a @ R.T + hp[:3] - b, axis=1)
