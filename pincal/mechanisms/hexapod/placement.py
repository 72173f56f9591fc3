"""The generic ``placement`` model on the hexapod's URDF, and back to a geometry.

The hexapod's closure sidecar lists, under ``calibration_parameters``, the
placement components that correspond to the physical parameters: the
translation of each ``legi_u1`` joint (``b_i``, base frame), the ``tz`` of each
``legi_prismatic`` joint (``l0_i``, along the leg) and the side-2 anchor of
each ``legi_spherical`` closure (``a_i``, platform frame). On these the generic
model equals ``physical`` (tests check 1e-9). Any other placement component can
be added; only these map back to a :class:`HexapodGeometry`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.placement import PlacementModel, PlacementParameter, parameters_from_spec
from pincal.mechanisms.hexapod.closed_chain import HexapodClosedChain
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.mechanisms.hexapod.urdf import PHYSICAL_NAME_OF, physical_equivalent_parameters

__all__ = ["HexapodPlacementModel"]

Array = NDArray[np.float64]


class HexapodPlacementModel(PlacementModel):
    """:class:`PlacementModel` of a hexapod geometry, mapping back to a geometry."""

    def __init__(self, nominal: HexapodGeometry, select: list[PlacementParameter] | None = None,
                 chain: HexapodClosedChain | None = None, *, estimate_gains: bool = False) -> None:
        self.nominal = nominal
        self.hexapod = chain or HexapodClosedChain(nominal)
        if select is None:
            entries = self.hexapod.chain.spec.extra.get("calibration_parameters",
                                                          physical_equivalent_parameters())
            select = parameters_from_spec(entries)
        unit = "1" if nominal.readings_are_lengths else f"m/{nominal.reading_unit}"
        super().__init__(self.hexapod.chain, select, gains=nominal.gain_values,
                         estimate_gains=estimate_gains, gain_unit=unit)

    def geometry(self, delta: Array) -> HexapodGeometry:
        """The geometry of the parameters that have a hexapod counterpart (others are dropped)."""
        da = np.zeros((N_LEGS, 3))
        db = np.zeros((N_LEGS, 3))
        dl0 = np.zeros(N_LEGS)
        for p, d in zip(self.select, np.asarray(delta, dtype=float)[: self._n_place]):
            phys = PHYSICAL_NAME_OF.get(p.name)
            if phys is None:
                continue
            if phys.startswith("l0_"):
                dl0[int(phys[3:]) - 1] += d
            else:
                leg, axis = int(phys[1]) - 1, "xyz".index(phys[-1])
                (da if phys[0] == "a" else db)[leg, axis] += d
        g = self.nominal.perturbed(da, db, dl0)
        if self.estimate_gains:
            g = g.replace(gains=self.gain_values(delta))
        return g

    def base_alignment(self, delta: Array) -> Array:
        from pincal.mechanisms.hexapod.error_models import base_alignment

        return base_alignment(self.geometry(delta), self.nominal)

    def describe(self, delta: Array) -> dict[str, Any]:
        left = {p.name: float(d) for p, d in zip(self.select, delta[: self._n_place])
                if p.name not in PHYSICAL_NAME_OF}
        if not left:
            return {}
        return {"left_out": left,
                "left_out_reason": "placement components with no hexapod-geometry counterpart"}
