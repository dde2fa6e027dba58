"""The one interface a controller talks to, whatever is behind it (digital twin, emulated
serial device, real rig), and the pressure limits every backend enforces again.

A controller only ever calls :class:`Plant` methods: it sends pressures, reads the latest
measurement, asks the plant's clock, and waits for the next tick. Time is the plant's:
the twin advances its simulation in ``wait_until``; a rig sleeps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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


@dataclass
class Limiter:
    """Clamps commands to the limits and the rate limit; NaN commands become a hold of the
    last safe command. Stateful (remembers the last command and its time)."""

    limits: PressureLimits
    n: int
    last: np.ndarray = field(default=None)
    last_t: float | None = None
    clipped: int = 0

    def __post_init__(self):
        if self.last is None:
            self.last = np.full(self.n, self.limits.min_Pa)

    def __call__(self, p_Pa, t: float) -> np.ndarray:
        p = np.asarray(p_Pa, dtype=float).reshape(-1)
        if p.shape != (self.n,):
            raise SafetyError(f"pressure command has {p.size} channels, the plant has {self.n}")
        p = np.where(np.isfinite(p), p, self.last)
        out = np.clip(p, self.limits.min_Pa, self.limits.max_Pa)
        if self.last_t is not None:
            step = self.limits.rate_Pa_per_s * max(t - self.last_t, 0.0)
            out = np.clip(out, self.last - step, self.last + step)
        self.clipped += int(np.any(out != p))
        self.last, self.last_t = out, t
        return out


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
