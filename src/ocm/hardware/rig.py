"""A real (or emulated) rig behind the :class:`ocm.plant.Plant` interface.

:class:`RigConfig` is the rig configuration file (``examples/rig.toml`` documents every
key): the board's and IMUs' ports, baud rates and channel counts, which board connector
drives which plant channel, the regulators' scaling, one Hall calibration per column,
the pressure limits and the safety timeouts. :class:`SerialRig` opens the devices,
handshakes, and then behaves like the digital twin: ``send_pressures`` (limited again
here), ``read``, ``time``, ``wait_until``, ``vent``, ``close``. Host behaviour and the
safety design are described in docs/hardware.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic
from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from ocm.calibration.hall import HallCalibration
from ocm.config import Frozen, build, read_toml
from ocm.errors import DataError, DesignError, SafetyError
from ocm.hardware.board import BoardDriver
from ocm.hardware.ebimu import EBIMU_BAUD, MODE_FIELDS
from ocm.hardware.imu import ImuDriver
from ocm.hardware.log import SampleLog
from ocm.hardware.protocol import (
    BOARD_SILENCE_S,
    COMMAND_MV_MAX,
    HOST_KEEPALIVE_S,
    MAX_CHANNELS,
    REPLY_TIMEOUT_S,
    WATCHDOG_S,
    SensorSample,
    encode_sensor_sample,
    monitor_V_to_pressure,
    pressure_to_command_V,
)
from ocm.hardware.safety import RejectRateMonitor, SafetyLatch, Supervisor
from ocm.plant import Limiter, Measurement, PressureLimits

__all__ = [
    "BoardConfig",
    "ImuConfig",
    "RegulatorConfig",
    "ChannelMap",
    "LimitsConfig",
    "SafetyConfig",
    "RigConfig",
    "load_rig",
    "SerialRig",
    "run_pressure_profile",
    "rig_setup",
]

#: Share of the link a board's SENS stream may use (docs/protocol.md §1).
LINK_BUDGET = 0.7


def _fail(message: str) -> PydanticCustomError:
    return PydanticCustomError("rig", message)


def sens_line_bytes(n_pressure: int, n_hall: int) -> int:
    """Bytes of a long SENS line (board time ~11.6 days) including its ``\\n``."""
    return len(encode_sensor_sample(999_999.999999, 65535, [5.0] * n_hall, [5.0] * n_pressure))


class BoardConfig(Frozen):
    """``[board]``: the OCM/1 board (docs/protocol.md)."""

    port: str = Field(min_length=1)
    baud: int = Field(115200, gt=0)
    n_pressure: int = Field(3, ge=1, le=MAX_CHANNELS)
    n_hall: int = Field(3, ge=1, le=MAX_CHANNELS)
    sample_rate_Hz: float = Field(100.0, ge=10.0, le=1000.0)
    handshake_timeout_s: float = Field(3.0, gt=0.0, le=60.0)

    @model_validator(mode="after")
    def _link_budget(self) -> BoardConfig:
        need = sens_line_bytes(self.n_pressure, self.n_hall) * 10 * self.sample_rate_Hz / LINK_BUDGET
        if need > self.baud:
            raise _fail(
                f"sample_rate_Hz = {self.sample_rate_Hz:g} with {self.n_pressure} + {self.n_hall} "
                f"channels needs baud >= {math.ceil(need)} (SENS may use {LINK_BUDGET:.0%} of the link), "
                f"but baud = {self.baud}"
            )
        return self


class ImuConfig(Frozen):
    """``[[imu]]``: one EBIMU per segment tip plate, in segment order.

    ``world_in_base_wxyz`` turns the IMU's world frame (gravity / magnetic north) into
    the robot base frame; ``mount_wxyz`` is the sensor's orientation in its tip plate.
    The reported orientation is ``world_in_base * q_imu * conj(mount)``.
    """

    port: str = Field(min_length=1)
    baud: int = Field(EBIMU_BAUD, gt=0)
    mode: Literal["euler", "quaternion"] = "quaternion"
    n_fields: int | None = Field(None, ge=3, le=64)
    configure: bool = True
    startup_timeout_s: float = Field(2.0, gt=0.0, le=60.0)
    world_in_base_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mount_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _fields(self) -> ImuConfig:
        if self.n_fields is not None and self.n_fields < MODE_FIELDS[self.mode]:
            raise _fail(f"n_fields = {self.n_fields} is fewer than the {MODE_FIELDS[self.mode]} orientation fields of mode {self.mode!r}")
        for name in ("world_in_base_wxyz", "mount_wxyz"):
            q = getattr(self, name)
            if not all(math.isfinite(c) for c in q) or abs(math.hypot(*q) - 1.0) > 1e-3:
                raise _fail(f"{name} = {q}: must be a unit quaternion (w, x, y, z)")
        return self


class RegulatorConfig(Frozen):
    """``[regulator]``: ITV2030-class scaling, shared by every channel (docs/protocol.md §10)."""

    p_max_Pa: float = Field(0.5e6, gt=0.0, le=2e6)
    command_V_max: float = Field(10.0, gt=0.0, le=COMMAND_MV_MAX / 1000)
    monitor_V_lo: float = Field(1.0, ge=0.0, le=5.0)
    monitor_V_hi: float = Field(5.0, ge=0.0, le=5.0)
    monitor_tol_V: float = Field(0.1, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _span(self) -> RegulatorConfig:
        if not self.monitor_V_hi > self.monitor_V_lo:
            raise _fail(f"monitor_V_hi = {self.monitor_V_hi} must be above monitor_V_lo = {self.monitor_V_lo}")
        return self

    def command_V(self, p_Pa: np.ndarray) -> np.ndarray:
        return np.asarray(pressure_to_command_V(p_Pa, self.p_max_Pa, self.command_V_max), dtype=float)

    def pressure_Pa(self, monitor_V: np.ndarray) -> np.ndarray:
        return np.asarray(
            monitor_V_to_pressure(monitor_V, self.p_max_Pa, self.monitor_V_lo, self.monitor_V_hi, self.monitor_tol_V),
            dtype=float,
        )

    def monitor_V(self, p_Pa: np.ndarray) -> np.ndarray:
        """The monitor voltage a regulator at ``p_Pa`` outputs (for emulators)."""
        p = np.asarray(p_Pa, dtype=float)
        return self.monitor_V_lo + np.clip(p / self.p_max_Pa, 0.0, 1.0) * (self.monitor_V_hi - self.monitor_V_lo)


class ChannelMap(Frozen):
    """``[channels]``: board connector (1-based) of each plant channel, in plant order.

    ``pressure[i]`` is the regulator connector driving plant channel ``i``;
    ``hall[j]`` the Hall input of actuator column ``j``. Default: 1..n in order.
    Board regulators not listed are held at 0 V.
    """

    pressure: list[int] | None = None
    hall: list[int] | None = None


class LimitsConfig(Frozen):
    """``[limits]``: the safety limits of the commanded gauge pressure (Pa, Pa/s)."""

    min_Pa: float = Field(0.0, ge=0.0)
    max_Pa: float = Field(40e3, gt=0.0)
    rate_Pa_per_s: float = Field(200e3, gt=0.0)


class SafetyConfig(Frozen):
    """``[safety]``: host-side watchdog and link supervision (docs/hardware.md)."""

    sensor_timeout_s: float = Field(BOARD_SILENCE_S, gt=0.0, le=5.0)
    imu_timeout_s: float = Field(0.25, gt=0.0, le=5.0)
    ack_timeout_s: float = Field(REPLY_TIMEOUT_S, gt=0.0, le=1.0)
    max_missed_acks: int = Field(3, ge=1, le=100)
    keepalive_s: float = Field(HOST_KEEPALIVE_S, gt=0.0, lt=WATCHDOG_S)
    max_reject_fraction: float = Field(0.1, gt=0.0, le=1.0)
    reject_window_s: float = Field(1.0, gt=0.0, le=60.0)
    supervisor_period_s: float = Field(0.005, gt=0.0, le=0.05)


class RigConfig(Frozen):
    """A whole rig configuration file (see ``examples/rig.toml``)."""

    name: str = "rig"
    board: BoardConfig
    imu: list[ImuConfig] = []
    regulator: RegulatorConfig = RegulatorConfig()
    channels: ChannelMap = Field(default_factory=ChannelMap, validate_default=True)
    limits: LimitsConfig = Field(default_factory=LimitsConfig, validate_default=True)
    safety: SafetyConfig = SafetyConfig()
    hall: list[dict[str, Any]] = Field(default_factory=list, validate_default=True)

    @field_validator("channels")
    @classmethod
    def _channels(cls, v: ChannelMap, info: pydantic.ValidationInfo) -> ChannelMap:
        board = info.data.get("board")
        if board is None:
            return v
        pressure = v.pressure if v.pressure is not None else list(range(1, board.n_pressure + 1))
        hall = v.hall if v.hall is not None else list(range(1, board.n_hall + 1))
        for key, conns, n in (("pressure", pressure, board.n_pressure), ("hall", hall, board.n_hall)):
            if not conns:
                raise _fail(f"{key} = []: at least one channel is needed")
            if any(not 1 <= c <= n for c in conns):
                raise _fail(f"{key} = {conns}: connectors must be in 1..{n} (board.n_{key})")
            if len(set(conns)) != len(conns):
                raise _fail(f"{key} = {conns}: a connector appears twice")
        return ChannelMap(pressure=pressure, hall=hall)

    @field_validator("limits")
    @classmethod
    def _limits(cls, v: LimitsConfig, info: pydantic.ValidationInfo) -> LimitsConfig:
        reg = info.data.get("regulator")
        if reg is None:
            return v
        if v.max_Pa > reg.p_max_Pa:
            raise _fail(
                f"max_Pa = {v.max_Pa:g} Pa is above the regulator range 0..{reg.p_max_Pa:g} Pa "
                f"(regulator.p_max_Pa); the regulator cannot be commanded above its range"
            )
        if not v.min_Pa < v.max_Pa:
            raise _fail(f"min_Pa = {v.min_Pa:g} must be below max_Pa = {v.max_Pa:g}")
        return v

    @field_validator("hall")
    @classmethod
    def _hall(cls, v: list[dict[str, Any]], info: pydantic.ValidationInfo) -> list[dict[str, Any]]:
        for i, d in enumerate(v):
            try:
                HallCalibration.from_dict(d)
            except DataError as exc:
                raise _fail(f"[{i + 1}]: {exc}") from None
        channels = info.data.get("channels")
        if v and channels is not None and len(v) != len(channels.hall):
            raise _fail(f"{len(v)} calibrations for {len(channels.hall)} Hall channels (channels.hall): give one per channel or none")
        return v

    @model_validator(mode="after")
    def _timing(self) -> RigConfig:
        period = 1.0 / self.board.sample_rate_Hz
        if self.safety.sensor_timeout_s < 3 * period:
            raise _fail(
                f"safety.sensor_timeout_s = {self.safety.sensor_timeout_s:g} s is shorter than 3 sample "
                f"periods ({3 * period:g} s at board.sample_rate_Hz = {self.board.sample_rate_Hz:g})"
            )
        return self

    # ------------------------------------------------------------------ derived

    @property
    def n_channels(self) -> int:
        return len(self.channels.pressure)

    def pressure_limits(self) -> PressureLimits:
        return PressureLimits(self.limits.min_Pa, self.limits.max_Pa, self.limits.rate_Pa_per_s, self.regulator.p_max_Pa)

    def hall_calibrations(self) -> tuple[HallCalibration, ...] | None:
        """One calibration per Hall channel (plant order), or None if the file has none."""
        return tuple(HallCalibration.from_dict(d) for d in self.hall) or None


def load_rig(source: str | Path | dict[str, Any]) -> RigConfig:
    """A validated :class:`RigConfig` from a TOML file or a dict; DesignError lines name
    each bad key, its value and the rule."""
    if isinstance(source, dict):
        return build(RigConfig, source, "rig config")
    return build(RigConfig, read_toml(source), f"rig config {source}")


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
    """

    def __init__(
        self,
        config: RigConfig,
        *,
        log: str | Path | None = None,
        on_fault: Callable[[str], None] | None = None,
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
        self._clock = time.monotonic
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
            on_sample=self._on_board_sample,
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
                what=f"imu[{i + 1}]",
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
            cols += [f"imu{k + 1}_{c}" for c in "wxyz"]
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
            self._latch, checks, [self.board.keepalive], period_s=self.config.safety.supervisor_period_s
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
            row += [p if good else None for p, good in zip(self._monitor_to_Pa(monitor), ok)]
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

    def _monitor_to_Pa(self, monitor: list[float]) -> list[float]:
        """:func:`ocm.hardware.protocol.monitor_V_to_pressure` for in-range readings, on plain
        floats (tests check it equals the spec function)."""
        reg = self.config.regulator
        span = reg.monitor_V_hi - reg.monitor_V_lo
        return [
            (min(max(v, reg.monitor_V_lo), reg.monitor_V_hi) - reg.monitor_V_lo) / span * reg.p_max_Pa
            for v in monitor
        ]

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
        if self._latest is None and not self.board.wait_sample(0, 1.0):
            self._latch.check()
            raise SafetyError(f"board {self.board.port}: no sensor sample within 1 s of the handshake")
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
    if not (duration_s > 0 and rate_Hz > 0):
        raise DesignError(f"duration_s = {duration_s!r} and rate_Hz = {rate_Hz!r} must be > 0")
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


def rig_setup(
    config: RigConfig,
    robot="paper",
    *,
    log_dir: str | Path | None = None,
    on_load: Callable[[object], None] | None = None,
    on_fault: Callable[[str], None] | None = None,
    **settings,
):
    """An experiment :class:`ocm.experiments.common.Setup` on the rig ``config``.

    Every run gets a freshly opened :class:`SerialRig` (a new handshake), logging to
    ``log_dir/rig_log_<n>.csv``. The controller's model is ``robot``; the Hall
    calibrations are the rig config's ``[[hall]]`` tables (required). A rig cannot apply
    an experiment's tool load: ``on_load(load)`` is told each run's
    :class:`~ocm.twin.mechanics.LoadSchedule` (the operator applies it). Once a run ended
    in a fault, no further run is started: the next ``make_plant`` raises that fault.
    ``on_fault``: passed to every :class:`SerialRig`. ``settings``: further Setup fields
    (gains, lead_s, ...).
    """
    from ocm.control.model import RobotModel
    from ocm.experiments.common import Setup

    calibrations = config.hall_calibrations()
    if calibrations is None or len(calibrations) != 3 or config.n_channels != 3:
        raise DesignError(
            f"rig config {config.name!r}: the experiments need 3 pressure channels and one [[hall]] "
            f"calibration per column (ocm fit hall), got {config.n_channels} channels and "
            f"{0 if calibrations is None else len(calibrations)} calibrations"
        )
    folder = Path(log_dir) if log_dir is not None else None
    rigs: list[SerialRig] = []

    def make_plant(load):
        for previous in rigs:
            if previous.fault is not None:
                raise SafetyError(f"not starting another run: the previous one faulted ({previous.fault})")
        if on_load is not None:
            on_load(load)
        log = folder / f"rig_log_{len(rigs) + 1}.csv" if folder is not None else None
        rig = SerialRig(config, log=log, on_fault=on_fault)
        rigs.append(rig)
        return rig

    setup = Setup(
        model=RobotModel(robot),
        make_plant=make_plant,
        calibrations=list(calibrations),
        limits=config.pressure_limits(),
        source=f"rig {config.name}",
        **settings,
    )
    setup.rigs = rigs  # the runs' rigs, for their stats and faults
    return setup
