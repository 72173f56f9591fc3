"""Simulated measurement campaigns on a hexapod.

The controller believes the *nominal* geometry: to reach a desired pose it
commands the readings of the nominal inverse kinematics. The real robot has
the *actual* geometry, so it goes to the forward kinematics of those readings
on the actual geometry. An instrument then measures that true pose with its
own noise, in its own frame when the actual geometry has an
``instrument_T_base`` / ``output_T_target``. The result is a
:class:`~pincal.measurements.Measurements` that ``pincal calibrate`` reads as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pincal._chunks import row_blocks
from pincal.error_models.frames import observed_poses
from pincal.instruments import Instrument, InstrumentReading
from pincal.measurements import Measurements
from pincal.mechanisms.hexapod.geometry import HexapodGeometry
from pincal.mechanisms.hexapod.input_checks import check_readings_in_stroke
from pincal.mechanisms.hexapod.kinematics import forward_kinematics, inverse_kinematics

__all__ = ["Simulation", "simulate_measurements"]

Array = NDArray[np.float64]


@dataclass
class Simulation:
    """A simulated campaign: what was commanded, where the robot went, what was measured."""

    commanded_poses: Array
    readings: Array
    true_poses: Array
    reading: InstrumentReading
    measurements: Measurements


def simulate_measurements(
    nominal: HexapodGeometry,
    actual: HexapodGeometry,
    poses: Array,
    instrument: Instrument,
    rng: np.random.Generator,
    *,
    ids: tuple[str, ...] = (),
    source: str = "<simulation>",
) -> Simulation:
    """Command ``poses`` with the nominal model, move the actual robot, measure it."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    readings = inverse_kinematics(nominal, poses)
    check_readings_in_stroke(nominal, readings, source=source)
    true = forward_kinematics(actual, readings, initial_poses=poses).poses
    # The instrument sees the target in its own frame -- the actual robot's frames, if it
    # has them (a geometry calibrated with --unknown-frames, or one written by hand) -- and
    # so does its starting guess (the distance solver's commanded pose).
    frames = (actual.instrument_T_base, actual.output_T_target)
    seen, commanded = observed_poses(true, *frames), observed_poses(poses, *frames)
    # In row blocks (bounded memory). Each instrument draws its noise row after row, so
    # the blocks draw the same numbers as one call would.
    parts = [instrument.measure(seen[s], rng, commanded=commanded[s])
             for s in row_blocks(len(seen))]
    reading = parts[0] if len(parts) == 1 else InstrumentReading(
        np.concatenate([p.poses for p in parts]), parts[0].components,
        None if parts[0].covariance is None else np.concatenate([p.covariance for p in parts]))
    meas = Measurements(readings, reading.poses, components=reading.components, ids=ids,
                        source=source)
    return Simulation(poses, readings, true, reading, meas)
