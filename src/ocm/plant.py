"""The one interface a controller talks to, whatever is behind it (digital twin, emulated
serial device, real rig), and the pressure limits every backend enforces again.

A controller only ever calls :class:`Plant` methods: it sends pressures, reads the latest
measurement, asks the plant's clock, and waits for the next tick. Time is the plant's:
the twin advances its simulation in ``wait_until``; a rig sleeps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ocm.errors import DesignError, SafetyError


@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one instant (SI). Fields a backend lacks are None.

    ``hall_V``: raw Hall-sensor voltages, one per actuator column (V); the controller maps
    them to lengths with its own calibration. ``quat_wxyz``: IMU orientation of each
    segment's tip plate in the base frame, shape (n_imu, 4), scalar first.
    ``pressure_Pa``: regulator monitor readings. ``seq`` increases by one per new sample.
    """

    t: float
    seq: int
    hall_V: np.ndarray | None = None
    quat_wxyz: np.ndarray | None = None
    pressure_Pa: np.ndarray | None = None


@dataclass(frozen=True)
class PressureLimits:
    """Configured command limits (Pa, Pa/s). ``hardware_max_Pa`` is the regulator's range;
    the safety maximum must lie inside it."""

    min_Pa: float = 0.0
    max_Pa: float = 40e3
    rate_Pa_per_s: float = 200e3
    hardware_max_Pa: float = 0.5e6

    def __post_init__(self):
        if not (0.0 <= self.min_Pa < self.max_Pa):
            raise DesignError(f"pressure limits: need 0 <= min_Pa < max_Pa, got {self.min_Pa} and {self.max_Pa}")
        if self.max_Pa > self.hardware_max_Pa:
            raise DesignError(
                f"pressure limits: max_Pa = {self.max_Pa:g} Pa exceeds the regulator range "
                f"0..{self.hardware_max_Pa:g} Pa"
            )
        if not self.rate_Pa_per_s > 0:
            raise DesignError(f"pressure limits: rate_Pa_per_s must be > 0, got {self.rate_Pa_per_s}")


class Limiter:
    """Clamps pressure commands to the limits and to the rate limit; NaN components hold the
    last command. One implementation for both lines of defence: controllers call
    :meth:`step` with their fixed period, plant backends call the limiter with their clock.
    Pure Python over a few channels, fast enough for a 50 us control step.

    ``start``: the plant's actual pressures to start from (default every channel at 0 Pa:
    vented); ``t0``: the plant time it holds from (None: the first call's time, so the first
    call is held at ``start``: the very first command is rate limited too).

    Below ``min_Pa`` (a vented plant, before its first commands) the output ramps up to
    ``min_Pa`` at the rate limit, whatever is commanded, never jumps to it: ``min_Pa`` is a
    floor the commands reach at the rate limit and then never leave (docs/hardware.md,
    "Pressure limits").
    """

    def __init__(self, limits: PressureLimits, n: int, start=None, t0: float | None = None):
        self.limits, self.n = limits, n
        self.clipped = 0  # number of commands changed by the limits
        self.last_clip: tuple[tuple, tuple] | None = None  # (commanded, limited) of the latest
        self.reset(start, t0)

    def reset(self, start=None, t: float | None = None) -> None:
        """Restart from the plant's pressures ``start`` (default 0 Pa; clamped to 0..max_Pa,
        not up to ``min_Pa``: the ramp to it is rate limited too) at plant time ``t``."""
        hi = self.limits.max_Pa
        self.last = [0.0] * self.n if start is None else [min(max(float(p), 0.0), hi) for p in start]
        self.last_t = t

    def step(self, p, dt_s: float) -> tuple[tuple, bool]:
        """Limit one command ``p`` (n values, Pa) issued ``dt_s`` after the previous one.
        Returns (limited command, whether anything was changed)."""
        if len(p) != self.n:
            raise SafetyError(f"pressure command has {len(p)} channels, the plant has {self.n}")
        lo0, hi0 = self.limits.min_Pa, self.limits.max_Pa
        rate_step = self.limits.rate_Pa_per_s * max(dt_s, 0.0)
        out, clipped = [], False
        for x, prev in zip(p, self.last):
            y = x if x == x else prev
            lo, hi = min(max(lo0, prev - rate_step), prev + rate_step), min(hi0, prev + rate_step)
            y = lo if y < lo else (hi if y > hi else y)
            clipped |= y != x
            out.append(y)
        self.last = out
        if clipped:
            self.clipped += 1
            self.last_clip = (tuple(p), tuple(out))
        return tuple(out), clipped

    def __call__(self, p_Pa, t: float) -> np.ndarray:
        """Plant side: the command ``p_Pa`` arriving at plant time ``t``; the applied pressures."""
        dt = 0.0 if self.last_t is None else t - self.last_t
        self.last_t = t
        out, _ = self.step(np.asarray(p_Pa, dtype=float).reshape(-1).tolist(), dt)
        return np.array(out)


@runtime_checkable
class Plant(Protocol):
    """The plant interface. Every backend enforces ``limits`` itself (a second line of
    defence behind the controller's own limiter) and vents on ``vent`` / ``close``."""

    n_channels: int
    limits: PressureLimits

    def time(self) -> float:
        """The plant clock (s)."""

    def send_pressures(self, p_Pa: np.ndarray) -> np.ndarray:
        """Command gauge pressures (Pa), one per channel; returns what was applied after limits."""

    def read(self) -> Measurement:
        """The latest measurement. Raises SafetyError (after venting) if the device is lost."""

    def wait_until(self, t: float) -> None:
        """Block (rig) or simulate (twin) until plant time ``t``."""

    def vent(self) -> None:
        """Command zero gauge pressure on every channel now."""

    def close(self) -> None:
        """Vent and release the device."""
