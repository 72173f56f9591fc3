"""The abstract surface every error model implements.

Pose errors are ``[δt, δω]``: position change and small rotation, both in the
frame the poses are expressed in (the base frame, or the instrument frame when
measurement frames are modelled), with ``R <- exp([δω]x) R``. A Jacobian has
shape (N, 6, P): ``J[n, :, j]`` is the pose error at pose ``n`` per unit of
parameter ``j`` (in the parameter's SI unit).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pincal.rotations import pose_error

__all__ = ["Parameter", "ErrorModel", "finite_difference_jacobian"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Parameter:
    """A named model parameter.

    Attributes
    ----------
    name:
        Unique name, e.g. ``a3_x`` or ``leg2_u1.tx``.
    unit:
        SI unit of the parameter: ``"m"``, ``"rad"`` or ``"1"`` (dimensionless).
    group:
        What kind of parameter it is (``"a"``, ``"b"``, ``"l0"``, ``"u"``,
        ``"instrument"``, ``"target"``, ``"joint"``, ``"anchor"``, ...).
    description:
        A sentence for reports.
    geometric:
        Whether the parameter has a counterpart in the calibrated model that
        is written out (``False`` for the paper's ``δu``).
    """

    name: str
    unit: str
    group: str
    description: str = ""
    geometric: bool = True


class ErrorModel(ABC):
    """Maps a parameter correction ``delta`` to predicted poses and their Jacobian.

    This is everything :mod:`pincal.identify` and the certificates call on a
    model: the named :attr:`parameters`, :meth:`predict` / :meth:`residuals`,
    :meth:`jacobian`, :meth:`update`, the calibrated object :meth:`geometry`,
    the measurement :meth:`frames`, :meth:`describe` and :attr:`residual_space`.
    Wrappers (measurement frames, actuator gains) implement the same surface;
    nothing is forwarded implicitly.
    """

    #: Short name used on the command line (``physical``, ``seed60``, ``placement``).
    name: str = "model"
    #: What a residual row is: ``"pose"`` -- pose errors (N, 6) [m, rad], orientation
    #: rows weighted by a length per radian; ``"leg"`` -- one length per actuated joint
    #: [m] (N, 6), no rotation weight.
    residual_space: str = "pose"

    @property
    @abstractmethod
    def parameters(self) -> tuple[Parameter, ...]:
        """The model's parameters, in the order of ``delta``."""

    @property
    def n_params(self) -> int:
        return len(self.parameters)

    @property
    def parameter_names(self) -> list[str]:
        return [p.name for p in self.parameters]

    def zero(self) -> Array:
        """The nominal parameter correction (all zeros)."""
        return np.zeros(self.n_params)

    @abstractmethod
    def predict(self, delta: Array, readings: Array, *, initial: Array | None = None) -> Array:
        """Predicted poses (N, 6) [m, rad] at actuator readings (N, k) for correction ``delta``.

        ``initial`` may give starting guesses for an iterative forward kinematics.
        """

    @abstractmethod
    def jacobian(self, delta: Array, readings: Array, poses: Array) -> Array:
        """(N, 6, P) pose error per unit parameter at the predicted ``poses``."""

    def update(self, delta: Array, step: Array) -> Array:
        """The correction after a linearised step (default: ``delta + step``)."""
        return delta + step

    @abstractmethod
    def geometry(self, delta: Array) -> Any:
        """The calibrated model object for correction ``delta`` (a mechanism's geometry, or
        a perturbed closed chain): what a calibration writes out. Parameters without a
        counterpart in it (measurement frames, the paper's ``δu``) are left out."""

    def frames(self, delta: Array) -> tuple[Array | None, Array | None]:
        """``(instrument_T_base, output_T_target)`` poses [m, rad] for ``delta``, or ``None``
        for a frame the model does not carry (the identity)."""
        return None, None

    def residuals(self, delta: Array, readings: Array, measured: Array,
                  *, initial: Array | None = None) -> tuple[Array, Array]:
        """``(pose_error(measured, predicted), predicted)``, shapes (N, 6) each."""
        predicted = self.predict(delta, readings, initial=initial)
        return pose_error(measured, predicted), predicted

    def describe(self, delta: Array) -> dict[str, Any]:
        """Model-specific notes for reports (what a calibrated model leaves out, ...)."""
        return {}

    def base_alignment(self, delta: Array) -> Array | None:
        """Rotation (3, 3) from the model's base frame at ``delta`` to a canonical one that
        does not move with the gauge, or ``None`` when the base frame is canonical.

        With an unknown instrument frame, a rigid motion of the base frame is invisible to
        every measurement (the gauge); residual *components* -- what a component-wise
        maximum or per-axis weights see -- are then expressed in this canonical frame (a
        mechanism defines it from its own geometry, the hexapod by its base joints best
        matching the nominal ones), so that equivalent parametrisations and instrument
        placements give the same L∞ and L1 optimum."""
        return None

    def identification_priority(self) -> Array:
        """Per parameter, how strongly it is preferred in the identifiable (base) set when
        parameters trade off: higher first (default: 1 for the geometric ones, 0 else)."""
        return np.array([1.0 if p.geometric else 0.0 for p in self.parameters])

    def for_rows(self, rows: Any) -> ErrorModel:
        """The model for a subset of the measurement rows it was built for (index or mask):
        itself, unless it holds per-row data such as each row's measurement session."""
        return self

    def index(self, names: Sequence[str]) -> list[int]:
        """Positions of parameters by name."""
        lookup = {p.name: i for i, p in enumerate(self.parameters)}
        missing = [n for n in names if n not in lookup]
        if missing:
            raise KeyError(f"unknown parameter(s) {missing}; valid: {list(lookup)[:12]}...")
        return [lookup[n] for n in names]


def finite_difference_jacobian(model: ErrorModel, delta: Array, readings: Array, *,
                               h: float = 1e-7, poses: Array | None = None) -> Array:
    """(N, 6, P) central differences of ``model.predict`` along ``model.update``.

    The check of a model's analytic :meth:`ErrorModel.jacobian` (``h`` in each
    parameter's SI unit; truncation and rounding leave ~1e-8). ``poses``: the
    predictions at ``delta``, used as starting guesses of the perturbed predictions.
    """
    delta = np.asarray(delta, dtype=float)
    P = model.n_params
    J = np.empty((len(readings), 6, P))
    for j in range(P):
        e = np.zeros(P)
        e[j] = h
        plus = model.predict(model.update(delta, e), readings, initial=poses)
        minus = model.predict(model.update(delta, -e), readings, initial=poses)
        J[:, :, j] = pose_error(plus, minus) / (2 * h)
    return J
