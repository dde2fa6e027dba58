"""Open-loop control: the pressures of the inverse model (eqs. 35-36) along the reference.

No feedback: at tick ``k`` the command is ``ref.pressures[k]``, the exact inverse model
(:meth:`ocm.robot.segment.RobotModel.pressures_for`) evaluated when the reference was built,
``lead_s`` ahead, under the load the reference assumes. The sensors are still read and
estimated (when an estimator is given) so that open and closed loop are logged alike.
"""

from __future__ import annotations

from ocm.control.pd import Command
from ocm.plant import Limiter


class OpenLoopController:
    """Feed-forward only. ``limits``: the plant's PressureLimits; ``dt_s``: the control period."""

    name = "open_loop"
    closed_loop = False

    def __init__(self, limits, dt_s: float, estimator=None):
        self.limits, self.dt, self.estimator = limits, dt_s, estimator
        self.reset()

    def reset(self, start_pressures=None) -> None:
        self.limiter = Limiter(self.limits, 3, start_pressures)

    def step(self, k: int, m, ref) -> Command:
        est = None if self.estimator is None else self.estimator.update(m)
        p, clipped = self.limiter.step(ref.rows["pressures"][k], self.dt)
        return Command(p, est, clipped)
