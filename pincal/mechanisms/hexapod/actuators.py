"""Actuator gains as calibration parameters: ``l_i = l0_i + k_i s_i``.

An actuator that reports motor revolutions or encoder counts (or a linear
scale with a gain error) has a gain ``k_i`` -- leg length per reading unit --
that calibration can identify together with the geometry. At a fixed reading,
``δl_i = s_i δk_i``, so a gain perturbation moves the platform by
``J_leg^-1 e_i s_i`` (the same leg Jacobian as the physical model's length
offsets). Gains trade off with the length offsets only if a leg's readings do
not vary over the pose set; the identifiability analysis says so when they do.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.error_models.base import ErrorModel, Parameter
from pincal.mechanisms.hexapod.error_models import HexapodErrorModel
from pincal.mechanisms.hexapod.geometry import N_LEGS, HexapodGeometry
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, leg_jacobian

__all__ = ["WithGains", "gain_parameters"]

Array = NDArray[np.float64]


def gain_parameters(geometry: HexapodGeometry) -> tuple[Parameter, ...]:
    unit = "1" if geometry.readings_are_lengths else f"m/{geometry.reading_unit}"
    return tuple(Parameter(f"k_{i}", unit, "gain", f"leg {i} actuator gain (leg length per reading)")
                 for i in range(1, N_LEGS + 1))


class WithGains(ErrorModel):
    """A hexapod error model plus the six actuator gains."""

    def __init__(self, inner: HexapodErrorModel) -> None:
        self.inner = inner
        self.name = inner.name
        self.nominal: HexapodGeometry = inner.nominal
        self._params = tuple(inner.parameters) + gain_parameters(self.nominal)
        self._n = inner.n_params

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        return self._params

    def split(self, delta: Array) -> tuple[Array, Array]:
        d = np.asarray(delta, dtype=float)
        return d[: self._n], d[self._n :]

    def geometry(self, delta: Array) -> HexapodGeometry:
        inner, dk = self.split(delta)
        g = self.inner.geometry(inner)
        return g.replace(gains=self.nominal.gain_values + dk)

    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        return forward_kinematics(self.geometry(delta), readings, initial_poses=initial).poses

    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        inner, _ = self.split(delta)
        J_in = self.inner.jacobian(inner, readings, poses)
        g = self.geometry(delta)
        J_leg = leg_jacobian(g, poses)
        s = np.atleast_2d(readings)
        D = np.zeros((s.shape[0], N_LEGS, N_LEGS))
        D[:, np.arange(N_LEGS), np.arange(N_LEGS)] = s
        return np.concatenate([J_in, np.linalg.solve(J_leg, D)], axis=2)

    def update(self, delta: Array, step: Array) -> Array:
        inner, dk = self.split(delta)
        s_in, s_k = self.split(step)
        return np.concatenate([self.inner.update(inner, s_in), dk + s_k])

    def describe(self, delta: Array) -> dict[str, Any]:
        inner, _ = self.split(delta)
        return self.inner.describe(inner)

    def base_alignment(self, delta: Array) -> Array:
        inner, _ = self.split(delta)
        return self.inner.base_alignment(inner)
