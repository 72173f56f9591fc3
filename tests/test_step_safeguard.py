"""A trial step whose candidate is no robot is a rejected step, not the data's error."""

from __future__ import annotations

import numpy as np

import pincal
from pincal.identify.calibrate import calibrate
from pincal.mechanisms.hexapod.error_models import PhysicalModel


class _Fragile(PhysicalModel):
    """The physical model, except that candidates far along the way to the truth are no
    robot (as a leg of non-positive length would be): residuals raise InputError there."""

    limit = 0.0
    calls = 0
    raised = 0

    def residuals(self, delta, readings, measured, *, initial=None):  # type: ignore[override]
        type(self).calls += 1
        if np.max(np.abs(delta)) > self.limit:
            type(self).raised += 1
            raise pincal.InputError("legs 3: non-positive length at a candidate geometry")
        return super().residuals(delta, readings, measured, initial=initial)


def test_a_candidate_that_is_no_robot_is_halved_not_raised():
    robot = pincal.load_geometry("seed-hexapod")
    truth = pincal.perturb(robot, errors="table4")
    poses = pincal.plan(robot, 40, design="random", seed=1).poses
    meas = pincal.simulate(robot, truth, poses, instrument="pose", noise=0.0, seed=2)
    exact = calibrate(PhysicalModel(robot), meas, method="ls", rot_weight=1.4)
    em = _Fragile(robot)
    # The full first step (to the truth, the problem being nearly linear) is no robot; half
    # of it is.
    _Fragile.limit = 0.7 * float(np.max(np.abs(exact.delta)))
    res = calibrate(em, meas, method="ls", rot_weight=1.4, max_iter=6)
    assert _Fragile.raised >= 1  # the safeguard did meet a candidate that is no robot
    assert np.max(np.abs(res.delta)) <= _Fragile.limit
    assert res.objective_after < 0.5 * res.objective_before
