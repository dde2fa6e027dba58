"""A real (or emulated) rig behind the :class:`ocm.plant.Plant` interface.

The rig configuration file is :mod:`ocm.hardware.rig_config` (re-exported here).
:class:`SerialRig` opens the devices, handshakes, and then behaves like the digital twin:
``send_pressures`` (limited again here), ``read``, ``time``, ``wait_until``, ``vent``,
``close``. Host behaviour and the safety design are described in docs/hardware.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ocm.errors import DesignError, SafetyError
from ocm.hardware.board import BoardDriver
from ocm.hardware.imu import ImuDriver
from ocm.hardware.log import SampleLog
from ocm.hardware.protocol import WATCHDOG_S, SensorSample
from ocm.hardware.rig_config import (
    BoardConfig,
    ChannelMap,
    ImuConfig,
    LimitsConfig,
    RegulatorConfig,
    RigConfig,
    SafetyConfig,
    command_rate_limit_Hz,
    load_rig,
    sens_line_bytes,
)
from ocm.hardware.safety import RejectRateMonitor, SafetyLatch, Supervisor
from ocm.plant import Limiter, Measurement

__all__ = [
    "BoardConfig",
    "ImuConfig",
    "RegulatorConfig",
    "ChannelMap",
    "LimitsConfig",
    "SafetyConfig",
    "RigConfig",
    "load_rig",
    "sens_line_bytes",
    "command_rate_limit_Hz",
    "SerialRig",
    "run_pressure_profile",
]

_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of scalar-first quaternions on plain floats (reader-thread cheap)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


class SerialRig:
    """The :class:`ocm.plant.Plant` of a rig over serial ports.

    Construction opens the board, handshakes (DataError on a wrong baud, version or
    channel count; DesignError for a port that cannot be opened), opens every IMU and
    waits for its first line, then starts the safety supervisor. From then on any
    fault -- sensor silence, a lost device, a degraded link, the board's watchdog or
    error report, missing ACKs, a monitor voltage outside its range -- vents the board
    and latches: every later call raises :class:`SafetyError` with the first fault.

    ``log``: path of a CSV log, one row per board sample written and flushed by the
    reader thread (:class:`ocm.hardware.log.SampleLog`). ``on_fault(message)`` is called
    once, in the thread that detected the fault, after the VENT was sent and the fault
    written to the log (``ocm run`` exits the process from there).

    Time is the host's monotonic clock, zero at construction; ``Measurement.t`` is the
    host receive time of the board sample, ``Measurement.seq`` counts samples received.
    ``clock`` (s): the clock every time of the rig, its drivers and its supervisor is read
    from (default ``time.monotonic``; a simulated board can lend its own, see
    firmware/sim/fwtwin.py: the limits then count simulated time).
    """

    def __init__(
        self,
        config: RigConfig,
        *,
        log: str | Path | None = None,
        on_fault: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.on_fault = on_fault
        self.n_channels = config.n_channels
        self.limits = config.pressure_limits()
        self.hall_calibrations = config.hall_calibrations()
        self._pmap = np.asarray(config.channels.pressure, dtype=int) - 1
        self._hmap = np.asarray(config.channels.hall, dtype=int) - 1
        self._pmap_list = [int(c) for c in self._pmap]
        self._hmap_list = [int(c) for c in self._hmap]
        self._clock = clock
        self._t0 = self._clock()
        self._latch = SafetyLatch(on_trip=self._on_trip)
        self._limiter = Limiter(self.limits, self.n_channels)
        self._last_cmd = np.full(self.n_channels, 0.0)
        self._latest: tuple[float, int, SensorSample] | None = None
        self._closed = False
        self._supervisor: Supervisor | None = None
        s = config.safety
        self.board = BoardDriver(
            config.board.port,
            config.board.baud,
            config.board.n_pressure,
            config.board.n_hall,
            self._latch,
            silence_s=s.sensor_timeout_s,
            ack_timeout_s=s.ack_timeout_s,
            max_missed_acks=s.max_missed_acks,
            keepalive_s=s.keepalive_s,
            reject_monitor=RejectRateMonitor(s.max_reject_fraction, s.reject_window_s),
            write_timeout_s=s.write_timeout_s,
            on_sample=self._on_board_sample,
            clock=clock,
            what="board",
        )
        self.imus = [
            ImuDriver(
                c.port,
                self._latch,
                baud=c.baud,
                mode=c.mode,
                n_fields=c.n_fields,
                configure=c.configure,
                silence_s=s.imu_timeout_s,
                reject_monitor=RejectRateMonitor(s.max_reject_fraction, s.reject_window_s),
                clock=clock,
                what=f"imu[{i + 1}]",
                write_timeout_s=s.write_timeout_s,
            )
            for i, c in enumerate(config.imu)
        ]
        self._frames = [
            (tuple(c.world_in_base_wxyz), (c.mount_wxyz[0], -c.mount_wxyz[1], -c.mount_wxyz[2], -c.mount_wxyz[3]))
            for c in config.imu
        ]
        self._log: SampleLog | None = None
        try:
            if log is not None:
                self._log = SampleLog(log, self._log_columns())
            self._open()
        except BaseException:
            self._shutdown()
            raise

    # ------------------------------------------------------------------ set-up

    def _log_columns(self) -> list[str]:
        n, h = self.n_channels, len(self._hmap)
        cols = ["time_s", "board_time_s", "sample", "board_seq"]
        cols += [f"hall{j + 1}_V" for j in range(h)]
        cols += [f"pressure{i + 1}_Pa" for i in range(n)]
        cols += [f"command{i + 1}_Pa" for i in range(n)]
        for k in range(len(self.imus)):
            cols += [f"imu{k + 1}_q{c}_base" for c in "wxyz"]  # base frame (_quats)
        return cols

    def _open(self) -> None:
        self.board.open()
        self.board.handshake(self.config.board.handshake_timeout_s)
        for imu, c in zip(self.imus, self.config.imu):
            imu.open()
            imu.wait_first(c.startup_timeout_s)
        # The plant starts vented: the first command ramps up from zero.
        self._limiter.reset([0.0] * self.n_channels, self.time())
        checks = [self.board.check] + [imu.check for imu in self.imus]
        self._supervisor = Supervisor(
            self._latch, checks, [self.board.keepalive], period_s=self.config.safety.supervisor_period_s,
            clock=self._clock,
        )
        self._supervisor.start()

    # ------------------------------------------------------------------ reader-thread callbacks

    def _on_board_sample(self, s: SensorSample, now: float) -> None:
        """Reader thread, once per SENS: range-check the monitors, log, keep. Kept cheap
        (plain floats): at 1 kHz it runs a thousand times a second beside the controller.
        A sample with a monitor out of range is logged (that pressure cell empty), never
        kept for the controller, and then trips."""
        reg = self.config.regulator
        lo, hi = reg.monitor_V_lo - reg.monitor_tol_V, reg.monitor_V_hi + reg.monitor_tol_V
        monitor = [s.monitor_V[c] for c in self._pmap_list]
        ok = [lo <= v <= hi for v in monitor]
        t = now - self._t0
        count = self.board.n_samples
        if self._log is not None:
            hall = [s.hall_V[c] for c in self._hmap_list]
            row: list[object] = [t, s.board_time_s, count, s.seq, *hall]
            row += [p if good else None for p, good in zip(reg.pressure_Pa_floats(monitor), ok)]
            row += [float(c) for c in self._last_cmd]
            for q in self._quats():
                row += [float(c) for c in q] if q is not None else [None] * 4
            if not self._log.write(row) and self._log.failed and not self._latch.tripped:
                self._latch.trip(f"sample log {self._log.path}: {self._log.error}: the run is no longer recorded")
                return
        if not all(ok):
            bad = [f"connector {c + 1} reads {v:.3f} V" for c, v, good in zip(self._pmap_list, monitor, ok) if not good]
            self._latch.trip(
                f"regulator monitor {', '.join(bad)}, outside {reg.monitor_V_lo:g}-{reg.monitor_V_hi:g} V: "
                f"regulator unpowered or monitor wire broken"
            )
            return
        self._latest = (t, count, s)

    def _quats(self) -> list[tuple[float, ...] | None]:
        """Latest orientation of each IMU in the base frame (w >= 0), None before the first."""
        out: list[tuple[float, ...] | None] = []
        for imu, (world, mount_conj) in zip(self.imus, self._frames):
            latest = imu.latest
            if latest is None:
                out.append(None)
                continue
            q = tuple(latest.quat_wxyz)
            if world != _IDENTITY:
                q = _qmul(world, q)
            if mount_conj != _IDENTITY:
                q = _qmul(q, mount_conj)
            out.append(q if q[0] >= 0 else tuple(-c for c in q))
        return out

    def _on_trip(self, reason: str) -> str:
        """The latch's action, in the detecting thread: VENT, log, tell ``on_fault``. The note
        says what reached the board and, if the log could not take the fault line, so."""
        try:
            delivered = self.board.vent() if self.board.connected else False
            note = (
                "VENT sent to the board"
                if delivered
                else f"VENT could not be sent ({self.board.port_error or 'board not connected'}); "
                f"the board's own {WATCHDOG_S * 1e3:.0f} ms watchdog vents it"
            )
        except Exception as exc:  # never skip on_fault: it may be what ends the process
            note = f"venting failed ({type(exc).__name__}: {exc})"
        try:
            self._limiter.reset([0.0] * self.n_channels, self._limiter.last_t)
            log = self._log
            if log is not None and not log.comment(f"fault at time_s={self.time():.6f}: {reason}; {note}"):
                note += (
                    f"; the fault line could not be written to the log ({log.error}): {log.path} "
                    f"ends after {log.n_rows} complete rows"
                )
        except Exception as exc:
            note += f"; logging the fault failed ({type(exc).__name__}: {exc})"
        if self.on_fault is not None:
            self.on_fault(f"{reason}; {note}")
        return note

    # ------------------------------------------------------------------ Plant

    def time(self) -> float:
        return self._clock() - self._t0

    @property
    def t0(self) -> float:
        """The host monotonic clock's reading at construction (s): ``time()`` counts from it."""
        return self._t0

    @property
    def fault(self) -> str | None:
        """The latched fault message, or None."""
        return self._latch.message if self._latch.tripped else None

    def send_pressures(self, p_Pa) -> np.ndarray:
        """Limit (clamp, rate limit, NaN holds) and send; returns the applied pressures (Pa)."""
        self._check_open()
        applied = self._limiter(p_Pa, self.time())
        command = np.zeros(self.config.board.n_pressure)
        command[self._pmap] = self.config.regulator.command_V(applied)
        self._last_cmd = applied
        self.board.send_set(command)
        return applied.copy()

    def read(self) -> Measurement:
        """The latest measurement (waits up to 1 s for the first one)."""
        self._check_open()
        deadline = time.monotonic() + 1.0
        while self._latest is None:  # the reader counts a sample just before it keeps it
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self._latch.check()
                raise SafetyError(f"board {self.board.port}: no sensor sample within 1 s of the handshake")
            self.board.wait_sample(self.board.n_samples, min(remaining, 0.005))
            self._latch.check()
        t, count, sample = self._latest
        hall = np.array([sample.hall_V[c] for c in self._hmap_list])
        pressure = self.config.regulator.pressure_Pa(np.array([sample.monitor_V[c] for c in self._pmap_list]))
        quats = None
        if self.imus:
            qs = self._quats()
            quats = np.array([q if q is not None else [np.nan] * 4 for q in qs])
        return Measurement(t=t, seq=count, hall_V=hall, quat_wxyz=quats, pressure_Pa=pressure)

    def wait_new_sample(self, timeout: float = 1.0) -> Measurement:
        """Block until a board sample newer than the last :meth:`read` one arrives, then read."""
        self._check_open()
        seen = self._latest[1] if self._latest is not None else 0
        if not self.board.wait_sample(seen, timeout):
            self._latch.check()
            raise SafetyError(f"board {self.board.port}: no new sample within {timeout:g} s")
        return self.read()

    def wait_until(self, t: float) -> None:
        """Sleep until plant time ``t``; a fault wakes it at once and raises SafetyError."""
        while True:
            self._check_open()
            remaining = t - self.time()
            if remaining <= 0:
                return
            self._latch.wait(min(remaining, 0.1))

    def vent(self) -> None:
        """Command 0 Pa on every channel now (VENT); SafetyError if it cannot be sent."""
        delivered = self.board.vent()
        self._limiter.reset([0.0] * self.n_channels, self.time())
        self._last_cmd = np.zeros(self.n_channels)
        if not delivered:
            self._latch.trip(f"board {self.board.port}: VENT could not be sent ({self.board.port_error})")
            self._latch.check()

    def close(self) -> None:
        """Vent (best effort), stop the threads, close the ports and the log. Idempotent."""
        if self._closed:
            return
        self._shutdown()

    def _shutdown(self) -> None:
        self._closed = True
        if self._supervisor is not None:
            self._supervisor.stop()
        if self.board.connected and not self._latch.tripped:
            self.board.vent()
        for imu in self.imus:
            imu.close()
        self.board.close()
        if self._log is not None:
            if not self._latch.tripped:
                self._log.comment(f"end at time_s={self.time():.6f}: closed, vented")
            self._log.close()

    def _check_open(self) -> None:
        self._latch.check()
        if self._closed:
            raise SafetyError("the rig is closed")

    def __enter__(self) -> SerialRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ extras

    def lengths_m(self, m: Measurement) -> np.ndarray:
        """Column lengths (m) from a measurement's Hall voltages with the rig's calibration."""
        if self.hall_calibrations is None:
            raise DesignError("rig config has no [[hall]] calibrations")
        return np.array([c.length(v) for c, v in zip(self.hall_calibrations, m.hall_V)])

    def stats(self) -> dict[str, object]:
        """Counters of every device and of the limiter."""
        return {
            "board": self.board.stats(),
            "imu": [imu.stats() for imu in self.imus],
            "commands_clipped": self._limiter.clipped,
            "fault": self.fault,
        }

    def clamped_note(self) -> str | None:
        """How many commands the rig limits changed and the latest one, or None if none."""
        lim, n = self.limits, self._limiter.clipped
        if not n:
            return None
        asked, sent = self._limiter.last_clip
        return (
            f"{n} command(s) changed by the rig limits ({lim.min_Pa:g}..{lim.max_Pa:g} Pa, "
            f"{lim.rate_Pa_per_s:g} Pa/s; NaN holds); the latest: commanded "
            f"[{', '.join(f'{x:g}' for x in asked)}] Pa, sent [{', '.join(f'{x:g}' for x in sent)}] Pa"
        )


def run_pressure_profile(
    plant,
    profile: Callable[[float], np.ndarray],
    duration_s: float,
    rate_Hz: float = 100.0,
    on_step: Callable[[float, Measurement, np.ndarray], None] | None = None,
) -> dict[str, float]:
    """A bring-up loop on any plant: at ``rate_Hz`` read, command ``profile(t)`` (Pa), wait.

    Returns the step count and the loop's timing (period p50/p99, late steps).
    """
    if not (0 < duration_s < float("inf") and 0 < rate_Hz < float("inf")):
        raise DesignError(f"duration_s = {duration_s!r} and rate_Hz = {rate_Hz!r} must be finite and > 0")
    period = 1.0 / rate_Hz
    t0 = plant.time()
    n = int(round(duration_s * rate_Hz))
    starts = []
    late = 0
    for k in range(n):
        target = t0 + k * period
        plant.wait_until(target)
        now = plant.time()
        late += now - target > 0.5 * period
        starts.append(now)
        m = plant.read()
        applied = plant.send_pressures(profile(now - t0))
        if on_step is not None:
            on_step(now - t0, m, applied)
    periods = np.diff(starts) if len(starts) > 1 else np.array([period])
    return {
        "steps": n,
        "rate_Hz": (n - 1) / (starts[-1] - starts[0]) if n > 1 else float("nan"),
        "period_p50_s": float(np.percentile(periods, 50)),
        "period_p99_s": float(np.percentile(periods, 99)),
        "late_steps": int(late),
    }
