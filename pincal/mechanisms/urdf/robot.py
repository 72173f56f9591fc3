"""A robot described by a URDF and its sidecar, with calibrated corrections on top.

A :class:`UrdfRobot` is the description (URDF text + :class:`ClosureSpec`) of
any mechanism -- a serial arm, a hexapod, a Delta, a five-bar, a Gepetto model --
plus what a calibration changed, kept exactly: the absolute placements of the
joints and closure anchors it moved (``jMi``, 3x4 matrices), each actuated
joint's transmission (joint value = gain x reading + offset) and the
measurement frames. Readings are the actuated joints' values before the
transmission, in SI (rad for revolute joints, m for prismatic ones).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from pincal.exceptions import InputError
from pincal.model.closed_chain import ClosedChainModel
from pincal.model.closures import ClosureSpec

__all__ = ["UrdfRobot", "se3_to_list", "se3_from_list"]

Array = NDArray[np.float64]


def se3_to_list(M: pin.SE3) -> list[float]:
    """A placement as 12 numbers: the rotation row by row, then the translation."""
    return [float(v) for v in np.concatenate([M.rotation.ravel(), M.translation])]


def se3_from_list(v: Any, *, what: str = "placement") -> pin.SE3:
    a = np.asarray(v, dtype=float)
    if a.shape != (12,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected 12 numbers (rotation row by row, translation)")
    R = a[:9].reshape(3, 3)
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
        raise InputError(f"{what}: the rotation is not a rotation matrix")
    return pin.SE3(R, a[9:].copy())


@dataclass(frozen=True, eq=False)
class UrdfRobot:
    """A mechanism from its description, SI units (see the module docstring).

    Attributes
    ----------
    name:
        The robot's name.
    urdf_xml, spec:
        The nominal description: URDF text and the sidecar's content.
    joint_placements:
        Joint name -> ``jMi`` (placement in its parent joint's frame) where it differs
        from the URDF's.
    anchor_placements:
        ``"<closure>:<side>"`` -> the anchor's placement in its joint's frame, where it
        differs from the URDF's.
    gains, offsets:
        Per actuated joint: joint value = gain x reading + offset [1; rad or m].
    instrument_T_base, output_T_target:
        Measurement frames [m, rad] (``None``: the identity).
    source:
        Where the description came from (for messages).
    metadata:
        Free-form notes (the calibration's summary).
    """

    mechanism = "urdf"

    name: str
    urdf_xml: str
    spec: ClosureSpec
    joint_placements: Mapping[str, pin.SE3] = field(default_factory=dict)
    anchor_placements: Mapping[str, pin.SE3] = field(default_factory=dict)
    gains: Array | None = None
    offsets: Array | None = None
    instrument_T_base: Array | None = None
    output_T_target: Array | None = None
    source: str = "<urdf>"
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        k = len(self.spec.actuated_joints)
        for key, default in (("gains", 1.0), ("offsets", 0.0)):
            v = getattr(self, key)
            a = np.full(k, default) if v is None else np.array(v, dtype=float).reshape(-1)
            if a.shape != (k,) or not np.all(np.isfinite(a)):
                raise InputError(f"{key}: expected {k} numbers, one per actuated joint",
                                 source=self.source)
            a.flags.writeable = False
            object.__setattr__(self, key, a)
        for key in ("instrument_T_base", "output_T_target"):
            v = getattr(self, key)
            if v is not None:
                a = np.array(v, dtype=float)
                if a.shape != (6,):
                    raise InputError(f"{key}: expected a pose [x, y, z, roll, pitch, yaw]",
                                     source=self.source)
                object.__setattr__(self, key, a)

    # ------------------------------------------------------------ the model
    @cached_property
    def nominal_chain(self) -> ClosedChainModel:
        """The description's mechanism, without the corrections."""
        return ClosedChainModel.from_xml(self.urdf_xml, self.spec, source=self.source)

    @cached_property
    def chain(self) -> ClosedChainModel:
        """The mechanism with the corrected placements."""
        base = self.nominal_chain
        if not self.joint_placements and not self.anchor_placements:
            return base
        names = list(base.model.names)
        closures = [c.name for c in self.spec.closures]
        joints = {}
        for n, M in self.joint_placements.items():
            if n not in names:
                raise InputError(f"joint_placements: no joint {n!r}", source=self.source)
            joints[names.index(n)] = M
        anchors = {}
        for key, M in self.anchor_placements.items():
            c, _, side = key.rpartition(":")
            if c not in closures or side not in ("1", "2"):
                raise InputError(f"anchor_placements: {key!r}: expected <closure>:1 or :2",
                                 source=self.source)
            anchors[(closures.index(c), int(side))] = M
        return base.with_placements(joints, anchors)

    @property
    def actuated_joints(self) -> tuple[str, ...]:
        return self.spec.actuated_joints

    @property
    def joint_units(self) -> tuple[str, ...]:
        """The SI unit of each actuated joint's reading: ``rad`` or ``m``."""
        return tuple("m" if k == "prismatic" else "rad" for k in self.nominal_chain.actuated_kinds)

    @property
    def reading_unit_si(self) -> str:
        """For tools written for one reading unit: ``m`` or ``rad`` when all agree."""
        units = set(self.joint_units)
        return units.pop() if len(units) == 1 else "mixed"

    @property
    def readings_are_lengths(self) -> bool:
        return self.reading_unit_si == "m"

    def joint_values(self, readings: Array) -> Array:
        """Actuated joint values (N, k) [rad, m] of readings (N, k)."""
        return np.atleast_2d(readings) * self.gains + self.offsets

    def readings_of(self, joint_values: Array) -> Array:
        """Readings (N, k) of actuated joint values (N, k)."""
        return (np.atleast_2d(joint_values) - self.offsets) / self.gains

    @cached_property
    def home_readings(self) -> Array:
        """The readings at home (the sidecar's joint-space home, assembled)."""
        q = self.nominal_chain.home_configuration()
        return self.readings_of(self.nominal_chain.actuated(q)[None])[0]

    def joint_limits(self, *, urdf: bool = False) -> Array:
        """(k, 2) limits of each actuated joint's reading: the sidecar's workspace, else (or
        with ``urdf``) the URDF's limits (a continuous joint's: one turn about home)."""
        chain = self.nominal_chain
        m = chain.model
        out = np.empty((chain.n_actuated, 2))
        for i, (name, j) in enumerate(zip(self.actuated_joints, chain.actuated_joint_ids)):
            if name in self.spec.workspace_joints and not urdf:
                lo, hi = self.spec.workspace_joints[name]
            else:
                jm = m.joints[j]
                lo, hi = m.lowerPositionLimit[jm.idx_q], m.upperPositionLimit[jm.idx_q]
                if jm.nq != 1 or not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo > 1e6 \
                        or hi <= lo:  # none, or unset (a URDF's limit 0..0): a turn about home
                    h = self.home_readings[i]
                    lo, hi = h - np.pi, h + np.pi
            g, o = self.gains[i], self.offsets[i]
            out[i] = sorted(((lo - o) / g, (hi - o) / g))
        return out

    def characteristic_length(self) -> float:
        """A length per radian for orientation residuals [m/rad]: the sidecar's
        ``rot_weight``, else the measured frame's distance from the base origin at home
        (at least 0.1 m)."""
        rw = self.spec.extra.get("rot_weight")
        if rw is not None:
            return float(rw)
        q = self.nominal_chain.home_configuration()
        d = float(np.linalg.norm(self.nominal_chain.output_placement(q).translation))
        return max(d, 0.1)

    # ------------------------------------------------------------ copies
    def replace(self, **changes: Any) -> UrdfRobot:
        return replace(self, **changes)

    def with_chain(self, chain: ClosedChainModel, *, gains: Array | None = None,
                   offsets: Array | None = None, **changes: Any) -> UrdfRobot:
        """A copy whose placements are those of ``chain`` (a perturbed copy of this robot's
        mechanism): only the placements that differ from the URDF's are kept."""
        base = self.nominal_chain
        joints = {}
        for j in range(1, base.model.njoints):
            M, M0 = chain.model.jointPlacements[j], base.model.jointPlacements[j]
            if not np.array_equal(M.homogeneous, M0.homogeneous):
                joints[base.model.names[j]] = pin.SE3(M)
        anchors = {}
        for k, (cm, cm0) in enumerate(zip(chain.constraint_models, base.constraint_models)):
            for side, (p, p0) in ((1, (cm.joint1_placement, cm0.joint1_placement)),
                                  (2, (cm.joint2_placement, cm0.joint2_placement))):
                if not np.array_equal(p.homogeneous, p0.homogeneous):
                    anchors[f"{self.spec.closures[k].name}:{side}"] = pin.SE3(p)
        return replace(self, joint_placements=joints, anchor_placements=anchors,
                       gains=self.gains if gains is None else gains,
                       offsets=self.offsets if offsets is None else offsets, **changes)

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d.pop("chain", None)
        d.pop("nominal_chain", None)
        return d

    def __repr__(self) -> str:
        c = self.spec
        return (f"UrdfRobot({self.name!r}, {len(c.actuated_joints)} actuated joints, "
                f"{len(c.closures)} closures, measured frame {c.output_frame!r})")
