"""Direct reference plants: a device model, or any plant, without the serial path.

:class:`ModelPlant` runs a :class:`~ocm.hardware.devices.DeviceModel` as a
:class:`ocm.plant.Plant` in simulated time, with the rig's limits and the model's
regulator scaling; :class:`SensorDelay` delays another plant's measurements. Together they
are the reference a run through the emulator is compared with (docs/hardware.md,
"Emulator comparison"). :func:`pi_pressure_loop` is the small pressure controller both
paths run in that comparison.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ocm.errors import DesignError
from ocm.hardware.devices import DeviceModel
from ocm.plant import Limiter, Measurement, PressureLimits

__all__ = ["ModelPlant", "SensorDelay", "pi_pressure_loop"]


class ModelPlant:
    """A :class:`DeviceModel` run directly as a :class:`ocm.plant.Plant` in simulated time.

    The same limits and scaling (the model's ``regulator``) as a
    :class:`~ocm.hardware.rig.SerialRig`, sensors
    sampled every ``1 / sample_rate_Hz``, no wire: the reference a run through the
    emulator is compared with. ``read`` at time ``t`` returns the newest sample taken
    at or before ``t - sensor_delay_s``; the serial path's samples are between 0 and one
    sample period old (the board samples asynchronously to the controller), so runs with
    ``sensor_delay_s = 0`` and ``= 1 / sample_rate_Hz`` bracket it.
    """

    def __init__(
        self,
        model: DeviceModel,
        limits: PressureLimits | None = None,
        *,
        sample_rate_Hz: float = 100.0,
        sensor_delay_s: float = 0.0,
    ) -> None:
        if not sensor_delay_s >= 0:
            raise DesignError(f"sensor_delay_s = {sensor_delay_s!r} must be >= 0")
        self.model = model
        self.n_channels = model.n_pressure
        self.regulator = model.regulator
        self.limits = limits or PressureLimits(hardware_max_Pa=self.regulator.p_max_Pa)
        if self.limits.max_Pa > self.regulator.p_max_Pa:
            raise DesignError(
                f"ModelPlant: limits.max_Pa = {self.limits.max_Pa:g} Pa is above the model's regulator "
                f"range 0..{self.regulator.p_max_Pa:g} Pa"
            )
        self._period = 1.0 / sample_rate_Hz
        self._delay = sensor_delay_s
        self._t = 0.0
        self._limiter = Limiter(self.limits, self.n_channels, t0=0.0)
        self._k = 0  # samples taken
        self._samples: deque[Measurement] = deque()
        self._sample()

    def _sample(self) -> None:
        self._k += 1
        mon = self.model.monitor_V()
        q = self.model.imu_quat()
        self._samples.append(Measurement(
            t=self._t,
            seq=self._k,
            hall_V=self.model.hall_V(),
            quat_wxyz=q if q.size else None,
            pressure_Pa=self.regulator.pressure_Pa(mon),
        ))
        while len(self._samples) > 1 and self._samples[1].t <= self._t - self._delay + 1e-12:
            self._samples.popleft()

    def time(self) -> float:
        return self._t

    def send_pressures(self, p_Pa) -> np.ndarray:
        applied = self._limiter(p_Pa, self._t)
        self.model.apply_command_V(self.regulator.command_V(applied))
        return applied.copy()

    def read(self) -> Measurement:
        return self._samples[0]

    def wait_until(self, t: float) -> None:
        next_sample = self._k * self._period  # sample k + 1 is taken at k * period
        while next_sample <= t + 1e-12:
            self.model.step(next_sample - self._t)
            self._t = next_sample
            self._sample()
            next_sample = self._k * self._period
        if t > self._t:
            self.model.step(t - self._t)
            self._t = t
            while len(self._samples) > 1 and self._samples[1].t <= self._t - self._delay + 1e-12:
                self._samples.popleft()

    def vent(self) -> None:
        self.model.apply_command_V(np.zeros(self.n_channels))
        self._limiter.reset([0.0] * self.n_channels, self._t)

    def close(self) -> None:
        self.vent()


class SensorDelay:
    """A plant whose measurements arrive ``delay_s`` late: ``read`` at time ``t`` returns
    the newest measurement the inner plant produced at or before ``t - delay_s``.

    For simulated plants (the twin): ``wait_until`` advances the inner plant in steps of at
    most ``step_s`` and records every new measurement. Everything else, including a
    ``truth`` channel, passes through. Used to bracket the serial path's sample age in
    the emulator comparison.
    """

    def __init__(self, plant, delay_s: float, step_s: float = 0.005) -> None:
        if not (delay_s >= 0 and step_s > 0):
            raise DesignError(f"SensorDelay: delay_s = {delay_s!r} must be >= 0, step_s = {step_s!r} > 0")
        self.plant = plant
        self.delay_s, self.step_s = delay_s, step_s
        self.n_channels = plant.n_channels
        self.limits = plant.limits
        self._buf: deque[Measurement] = deque([plant.read()])

    def __getattr__(self, name):  # truth, hall_calibration_data, ... of the inner plant
        return getattr(self.plant, name)

    def _record(self) -> None:
        m = self.plant.read()
        if m.seq != self._buf[-1].seq:
            self._buf.append(m)
        horizon = self.plant.time() - self.delay_s + 1e-9
        while len(self._buf) > 1 and self._buf[1].t <= horizon:
            self._buf.popleft()

    def time(self) -> float:
        return self.plant.time()

    def send_pressures(self, p_Pa) -> np.ndarray:
        return self.plant.send_pressures(p_Pa)

    def read(self) -> Measurement:
        return self._buf[0]

    def wait_until(self, t: float) -> None:
        while self.plant.time() < t - 1e-12:
            self.plant.wait_until(min(t, self.plant.time() + self.step_s))
            self._record()
        self._record()

    def vent(self) -> None:
        self.plant.vent()

    def close(self) -> None:
        self.plant.close()


def pi_pressure_loop(
    plant,
    reference,
    pressure_of,
    *,
    duration_s: float = 2.5,
    rate_Hz: float = 100.0,
    kp: float = 0.5,
    ki: float = 10.0,
    feedforward_gain: float = 1.0,
) -> dict[str, np.ndarray]:
    """A fixed-rate PI loop on measured pressure, for any :class:`ocm.plant.Plant`.

    Each tick ``k`` waits until ``t0 + k / rate_Hz``, reads, and commands
    ``feedforward_gain * r(t) + kp e + ki * integral(e)`` with ``r = reference(t)`` (Pa,
    ``t`` s since start) and ``e = r - pressure_of(measurement)`` (Pa). Returns per tick:
    ``t`` (s), ``error_Pa`` (ticks x channels), ``age_s`` (sample age at the read plus the
    tick's lateness, s) and ``applied_Pa`` (what ``send_pressures`` returned).
    A ``feedforward_gain`` other than 1 stands for a controller model with a gain error,
    which only the integral removes.
    """
    n = int(round(duration_s * rate_Hz))
    integral = 0.0
    out = {"t": np.empty(n), "age_s": np.empty(n), "error_Pa": [], "applied_Pa": []}
    t0 = plant.time()
    for k in range(n):
        tick = t0 + k / rate_Hz
        plant.wait_until(tick)
        m = plant.read()
        now = plant.time()
        t = now - t0
        r = np.asarray(reference(t), dtype=float)
        e = r - pressure_of(m)
        integral = integral + e / rate_Hz
        out["applied_Pa"].append(plant.send_pressures(feedforward_gain * r + kp * e + ki * integral))
        out["t"][k], out["age_s"][k] = t, (now - m.t) + (now - tick)
        out["error_Pa"].append(e)
    out["error_Pa"] = np.array(out["error_Pa"])
    out["applied_Pa"] = np.array(out["applied_Pa"])
    return out
