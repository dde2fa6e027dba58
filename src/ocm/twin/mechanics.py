"""Mechanics of the digital twin: the column lengths relax toward the static equilibrium.

The manipulator model gives the static equilibrium lengths ``l_eq(P, load)`` (eqs. 27-35);
the twin lets the actual lengths follow them as a damped second-order system per column::

    l'' = omega_n^2 (l_eq - l) - 2 zeta omega_n l'

(natural frequency ``omega_n = 2 pi f_n``, damping ratio ``zeta``), which gives rise and
settling times a meaning. Over one step of ``dt`` the equilibrium is held, and the step is
the exact solution of the linear system (matrix exponential), so any step size is stable.
Loads at the tool point (payload and an external force) may change in time:
:class:`LoadSchedule` interpolates them piecewise linearly. SI units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from ocm.errors import DesignError


@dataclass(frozen=True)
class MechanicsParams:
    """Second-order relaxation: natural frequency ``f_n_Hz`` (Hz) and damping ratio ``zeta``."""

    f_n_Hz: float = 2.0
    zeta: float = 0.45

    def __post_init__(self):
        if not (math.isfinite(self.f_n_Hz) and self.f_n_Hz > 0):
            raise DesignError(f"mechanics: f_n_Hz = {self.f_n_Hz!r} must be a finite number > 0")
        if not (math.isfinite(self.zeta) and self.zeta > 0):
            raise DesignError(f"mechanics: zeta = {self.zeta!r} must be a finite number > 0")

    def transition(self, dt_s: float) -> tuple[float, float, float, float]:
        """Exact transition matrix ``(a, b, c, d)`` = [[a, b], [c, d]] of (l - l_eq, l') over ``dt_s`` (s)."""
        w = 2.0 * math.pi * self.f_n_Hz
        A = np.array([[0.0, 1.0], [-w * w, -2.0 * self.zeta * w]])
        a, b, c, d = (float(x) for x in expm(A * dt_s).ravel())
        return a, b, c, d


def relax_step(l: float, v: float, l_eq: float, phi) -> tuple[float, float]:
    """Length (m) and rate (m/s) one step later, toward ``l_eq`` (m) held over the step.

    ``phi``: the transition matrix ``(a, b, c, d)`` of :meth:`MechanicsParams.transition`.
    """
    a, b, c, d = phi
    x = l - l_eq
    return l_eq + a * x + b * v, c * x + d * v


@dataclass(frozen=True)
class LoadSchedule:
    """Loads at the tool point against time, piecewise linear between breakpoints, held outside.

    ``t_s`` (K,) increasing breakpoints (s); ``payload_kg`` (K,) mass hanging at the tool point;
    ``force_N`` (K, 3) external force at the tool point in the world frame (N).
    """

    t_s: tuple = (0.0,)
    payload_kg: tuple = (0.0,)
    force_N: tuple = ((0.0, 0.0, 0.0),)
    arrays: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        t = np.asarray(self.t_s, dtype=float).reshape(-1)
        m = np.asarray(self.payload_kg, dtype=float).reshape(-1)
        f = np.asarray(self.force_N, dtype=float).reshape(-1, 3)
        if not (t.size == m.size == f.shape[0] >= 1):
            raise DesignError(f"load schedule: t_s ({t.size}), payload_kg ({m.size}) and force_N "
                              f"({f.shape[0]}) need the same number (>= 1) of breakpoints")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(m)) and np.all(np.isfinite(f))):
            raise DesignError("load schedule: every breakpoint must be finite")
        if np.any(np.diff(t) <= 0):
            raise DesignError("load schedule: t_s must be strictly increasing")
        if np.any(m < 0):
            raise DesignError(f"load schedule: payload_kg must be >= 0, got {m.min()!r}")
        object.__setattr__(self, "arrays", (t, m, f))

    @classmethod
    def constant(cls, payload_kg: float = 0.0, force_N=(0.0, 0.0, 0.0)) -> "LoadSchedule":
        return cls((0.0,), (payload_kg,), (tuple(force_N),))

    @classmethod
    def vertical_ramp(cls, t0_s: float, t1_s: float, f0_N: float, f1_N: float, payload_kg: float = 0.0,
                      gravity=(0.0, 0.0, -9.81)) -> "LoadSchedule":
        """A tip force along gravity rising linearly from ``f0_N`` at ``t0_s`` to ``f1_N`` at ``t1_s``."""
        g = np.asarray(gravity, dtype=float)
        down = g / np.linalg.norm(g)
        return cls((t0_s, t1_s), (payload_kg, payload_kg), (tuple(f0_N * down), tuple(f1_N * down)))

    def along_gravity(self, gravity) -> tuple[list, list]:
        """Breakpoints (times s, tool loads along ``gravity`` N: payload weight plus the force's
        component) for a simulator of vertical loads; DesignError if a force has a lateral part."""
        t, m, f = self.arrays
        g = np.asarray(gravity, dtype=float)
        down = g / np.linalg.norm(g)
        lateral = f - (f @ down)[:, None] * down
        if np.abs(lateral).max(initial=0.0) > 1e-9:
            raise DesignError("the twin supports tool loads along gravity only (payload and vertical forces); "
                              f"the schedule has a lateral force component of {np.abs(lateral).max():.3g} N")
        return t.tolist(), (m * np.linalg.norm(g) + f @ down).tolist()
