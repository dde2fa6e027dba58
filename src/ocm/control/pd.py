"""Closed-loop control (paper Fig. 4D): PD on the configuration error, feed-forward from the
inverse model, saturation and anti-windup.

At every tick, with the estimate ``su_hat`` (:mod:`ocm.control.estimator`) and the reference
(:mod:`ocm.control.reference`), per axis of ``su = (S, ux, uy)``::

    su_m = su_m + dt / (tau_r + dt) (su_ff - su_m)        expected response to the feed-forward
    e   = su_m - su_hat                                   (m, rad, rad)
    c   = kp e + I + kd d                                 d: filtered -d(su_hat)/dt
    c   = clip(c, -max_correction, +max_correction)       saturation
    su* = su_ff + c                                       feed-forward lead_s ahead
    P   = InverseTable(su*, w)                            eq. 36, tool force w along gravity
    P   = clamp to the plant's limits and rate limit      :class:`ocm.plant.Limiter`

Two degrees of freedom: the feed-forward moves the robot, and the feedback acts on its deviation
from the response the nominal plant would give, ``su_m``, a first-order lag of
``response_tau_s`` (regulators and mechanics) behind the feed-forward. So a step of the target
does not kick the proportional and integral terms (no overshoot from the feedback), while on
a trajectory, where the feed-forward leads by about that lag, ``su_m`` follows the reference.
``I`` integrates ``ki e`` (the paper's PD has ``ki = 0``; a small integral removes the static
error that model mismatch leaves, which the paper's 10 s windows let its PD average out). Anti-
windup by conditional integration: while the correction or the pressures saturate, ``I`` only
moves back toward zero, and it is bounded by ``integral_limit``. Derivative on the measurement
(no kick on reference steps) through a first-order filter of ``derivative_tau_s``. The
controller itself never produces a pressure outside the limits (:class:`ocm.plant.Limiter`); the
plant clamps again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocm.errors import DesignError
from ocm.plant import Limiter


@dataclass(frozen=True)
class Gains:
    """PD(+I) gains per configuration axis (S, ux, uy): ``kp`` (1), ``ki`` (1/s), ``kd`` (s);
    ``feedback`` switches an axis' feedback off (feed-forward only).

    The defaults leave a gain margin of 3.0 (phase margin 66 deg) on the loop through the 80 ms
    regulators, the twin's 2 Hz / 0.45 mechanics and 12.5 ms of delay; the earlier (0.8, 6, 0.1)
    left 1.7 and rang at 2.7 Hz after large steps (benchmarks/gain_margins.py; docs/model.md
    section 11, "Default gains").
    """

    kp: tuple = (0.4, 0.4, 0.4)
    ki: tuple = (6.0, 6.0, 6.0)
    kd: tuple = (0.05, 0.05, 0.05)
    derivative_tau_s: float = 0.05
    response_tau_s: float = 0.2
    max_correction: tuple = (0.03, 0.4, 0.4)
    integral_limit: tuple = (0.03, 0.4, 0.4)
    feedback: tuple = (True, True, True)

    def __post_init__(self):
        for name in ("kp", "ki", "kd", "max_correction", "integral_limit", "feedback"):
            v = getattr(self, name)
            if len(v) != 3:
                raise DesignError(f"gains: {name} needs 3 values (S, ux, uy), got {v!r}")
            if name != "feedback" and not all(math.isfinite(x) and x >= 0 for x in v):
                raise DesignError(f"gains: {name} = {v!r} must be finite and >= 0")
        for name in ("derivative_tau_s", "response_tau_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise DesignError(f"gains: {name} = {getattr(self, name)!r} must be finite and >= 0")

    def to_json(self) -> dict:
        """The gains as a metrics JSON object, each key with its unit: per-axis values as
        lists (S, ux, uy) where the unit is the same on every axis, else as {axis_unit: value}."""
        axes = ("S_m", "ux_rad", "uy_rad")
        return {"kp": list(self.kp), "ki_per_s": list(self.ki), "kd_s": list(self.kd),
                "derivative_tau_s": self.derivative_tau_s, "response_tau_s": self.response_tau_s,
                "max_correction": dict(zip(axes, self.max_correction)),
                "integral_limit": dict(zip(axes, self.integral_limit)),
                "feedback": dict(zip(("S", "ux", "uy"), self.feedback))}


@dataclass(frozen=True)
class Command:
    """One controller output: pressures (Pa), the estimate used (or None), whether something
    saturated."""

    pressures: tuple
    estimate: object
    saturated: bool


class PDController:
    """Closed-loop controller (see the module docstring).

    ``estimator``: :class:`ocm.control.estimator.Estimator`; ``inverse``:
    :class:`ocm.control.inverse.InverseTable`; ``limits``: the plant's
    :class:`ocm.plant.PressureLimits`; ``dt_s``: the control period; ``force_estimator``: an
    optional :class:`ocm.control.force_estimation.ForceEstimator` whose tool-force estimate
    replaces the reference's assumed load in the feed-forward.
    """

    name = "closed_loop"
    closed_loop = True

    def __init__(self, estimator, inverse, gains: Gains, limits, dt_s: float, force_estimator=None):
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise DesignError(f"controller: dt_s = {dt_s!r} must be > 0")
        self.estimator, self.inverse, self.gains, self.limits, self.dt = estimator, inverse, gains, limits, dt_s
        self.force_estimator = force_estimator
        self.reset()

    def reset(self, start_pressures=None) -> None:
        self.integral = [0.0, 0.0, 0.0]
        self.deriv = [0.0, 0.0, 0.0]
        self.prev: list | None = None
        self.expected: list | None = None
        self.limiter = Limiter(self.limits, 3, start_pressures)
        if self.force_estimator is not None:
            self.force_estimator.reset()

    def step(self, k: int, m, ref) -> Command:
        """Command for tick ``k`` of ``ref`` from measurement ``m``."""
        g, dt = self.gains, self.dt
        est = self.estimator.update(m)
        rows = ref.rows
        su_hat, su_ff = est.su, rows["su_ff"][k]
        alpha = dt / (g.derivative_tau_s + dt)
        beta = dt / (g.response_tau_s + dt)
        prev = self.prev if self.prev is not None else su_hat
        expected = self.expected if self.expected is not None else list(su_hat)
        corr, trial, clip = [], [], []
        for a in range(3):
            on = g.feedback[a]
            expected[a] += beta * (su_ff[a] - expected[a])
            e = expected[a] - su_hat[a] if on else 0.0
            self.deriv[a] += alpha * (-(su_hat[a] - prev[a]) / dt - self.deriv[a])
            i_new = self.integral[a] + g.ki[a] * e * dt
            lim = g.integral_limit[a]
            i_new = -lim if i_new < -lim else (lim if i_new > lim else i_new)
            c = g.kp[a] * e + i_new + (g.kd[a] * self.deriv[a] if on else 0.0)
            cmax = g.max_correction[a]
            trial.append(i_new)
            clip.append(not -cmax <= c <= cmax)
            corr.append(-cmax if c < -cmax else (cmax if c > cmax else c))
        self.prev, self.expected = su_hat, expected
        w = rows["tool_force_N"][k] if self.force_estimator is None else self.force_estimator.update(m, est)
        p, sat_table = self.inverse(su_ff[0] + corr[0], su_ff[1] + corr[1], su_ff[2] + corr[2], w)
        p, clipped = self.limiter.step(p, self.dt)
        saturated = sat_table or clipped
        for a in range(3):
            if not ((saturated or clip[a]) and abs(trial[a]) > abs(self.integral[a])):
                self.integral[a] = trial[a]
        return Command(p, est, saturated)
