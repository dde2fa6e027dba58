"""An emulated rig behind pseudo-terminals: an OCM/1 board and EBIMU IMUs over ``/dev/pts``.

:class:`Emulator` opens one pseudo-terminal per device (``os.openpty``), runs a
real-time loop in a thread that behaves like the reference firmware
(``firmware/ocm_board``: VENTED / ARMED / TRIPPED, 250 ms watchdog, ``ERR`` for every
rejected host line, ``SENS`` at a fixed rate) and like an EBIMU (ASCII lines at a fixed
rate, ``<sof1>``/``<sof2>``/``<soc1>`` answered with ``<ok>``), and moves the voltages
from and to a :class:`DeviceModel` advanced in wall-clock time. A host opens the slave
paths (``board_path``, ``imu_paths``) with pyserial exactly as it opens a real rig.

The emulator reads the baud rate the host set on the terminal; if it differs from the
device's, every byte in both directions is scrambled, as a UART at the wrong rate
scrambles them, so a wrong ``baud`` in a rig config fails as it would on hardware.

Device models: :class:`FirstOrderModel` (regulators as first-order lags, linear Hall
sensors, a tilt IMU: small, fast, dependency-free) and :class:`TwinDeviceModel`, which
drives the digital twin (:mod:`ocm.twin`). :class:`ModelPlant` runs a device model
directly as a :class:`ocm.plant.Plant` in simulated time -- the reference the serial
path is compared with (docs/hardware.md, "Emulator comparison").
"""

from __future__ import annotations

import errno
import os
import re
import select
import termios
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from ocm.errors import DesignError
from ocm.hardware.ebimu import EBIMU_BAUD, encode_ebimu_line
from ocm.hardware.protocol import (
    BOARD_TIME_US_MAX,
    PROTOCOL_VERSION,
    REJECT_ERROR_CODE,
    WATCHDOG_S,
    ErrorCode,
    HelloRequest,
    HostLineParser,
    Ping,
    SetPressures,
    Vent,
    encode_ack,
    encode_error,
    encode_heartbeat,
    encode_hello,
    encode_sensor_sample,
)
from ocm.hardware.testrig import emulated_safety
from ocm.plant import Limiter, Measurement, PressureLimits

__all__ = [
    "DeviceModel",
    "FirstOrderModel",
    "TwinDeviceModel",
    "ModelPlant",
    "BoardLogic",
    "ImuLogic",
    "Emulator",
    "SensorDelay",
    "twin_device_model",
    "emulated_rig_config",
    "TruthOnRigClock",
    "EmulatedTwinRig",
]


# --------------------------------------------------------------------------- device models


@runtime_checkable
class DeviceModel(Protocol):
    """What sits behind the board's connectors and the IMUs, in SI and volts.

    ``apply_command_V(v)``: regulator command voltages (0-10 V, one per regulator);
    ``step(dt)``: advance the physics by ``dt`` s; ``hall_V()`` / ``monitor_V()``: the
    analog inputs (0-5 V) now; ``imu_quat()``: (n_imu, 4) orientations (w, x, y, z).
    """

    n_pressure: int
    n_hall: int
    n_imu: int

    def apply_command_V(self, v: np.ndarray) -> None: ...

    def step(self, dt: float) -> None: ...

    def hall_V(self) -> np.ndarray: ...

    def monitor_V(self) -> np.ndarray: ...

    def imu_quat(self) -> np.ndarray: ...


def _rotvec_quat(r: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * r / angle])


class FirstOrderModel:
    """A small stand-in rig: ``n`` regulators, ``n`` Hall sensors, one tip IMU.

    Each regulator's pressure follows its set-point (command V -> Pa, ITV2030 scaling)
    as an exact first-order lag ``tau_s``; its monitor reads ``1 + 4 p / p_max`` V. The
    Hall voltage of column ``i`` is ``hall_V0 + hall_V_per_Pa * p_i`` plus white noise
    ``noise_V``; the IMU tilts the tip by ``tilt_rad_per_Pa`` times the pressure
    imbalance of columns spread at 120 deg, plus ``imu_noise_rad`` per axis. Seeded.
    """

    def __init__(
        self,
        n: int = 3,
        *,
        tau_s: float = 0.05,
        p_max_Pa: float = 0.5e6,
        v_max: float = 10.0,
        hall_V0: float = 2.5,
        hall_V_per_Pa: float = -2e-5,
        noise_V: float = 0.002,
        tilt_rad_per_Pa: float = 1e-5,
        imu_noise_rad: float = 0.002,
        seed: int = 0,
    ) -> None:
        if not 1 <= n <= 9:
            raise DesignError(f"FirstOrderModel: n = {n!r} must be in 1..9")
        self.n_pressure = self.n_hall = n
        self.n_imu = 1
        self.tau_s, self.p_max_Pa, self.v_max = tau_s, p_max_Pa, v_max
        self.hall_V0, self.hall_V_per_Pa, self.noise_V = hall_V0, hall_V_per_Pa, noise_V
        self.tilt_rad_per_Pa, self.imu_noise_rad = tilt_rad_per_Pa, imu_noise_rad
        self.rng = np.random.default_rng(seed)
        self.p = np.zeros(n)
        self.setpoint = np.zeros(n)
        angles = 2 * np.pi * np.arange(n) / n
        self._axes = np.stack([-np.sin(angles), np.cos(angles), np.zeros(n)], axis=1)

    def apply_command_V(self, v: np.ndarray) -> None:
        self.setpoint = np.clip(np.asarray(v, float), 0.0, self.v_max) / self.v_max * self.p_max_Pa

    def step(self, dt: float) -> None:
        if dt > 0:
            self.p = self.p + (self.setpoint - self.p) * -np.expm1(-dt / self.tau_s)

    def hall_V(self) -> np.ndarray:
        v = self.hall_V0 + self.hall_V_per_Pa * self.p + self.noise_V * self.rng.standard_normal(self.n_hall)
        return np.clip(v, 0.0, 5.0)

    def monitor_V(self) -> np.ndarray:
        return 1.0 + 4.0 * np.clip(self.p / self.p_max_Pa, 0.0, 1.0)

    def imu_quat(self) -> np.ndarray:
        r = self.tilt_rad_per_Pa * (self._axes.T @ (self.p - self.p.mean()))
        r = r + self.imu_noise_rad * self.rng.standard_normal(3)
        return _rotvec_quat(r)[None, :]

    def hall_lengths_m(self, hall_V: np.ndarray) -> np.ndarray:
        """Pressures the Hall voltages stand for (the 'calibration' of this toy model, Pa)."""
        return (np.asarray(hall_V) - self.hall_V0) / self.hall_V_per_Pa


class TwinDeviceModel:
    """The digital twin (:class:`ocm.twin.plant.DigitalTwin`) as a :class:`DeviceModel`.

    Regulator commands become twin set-points (V -> Pa by the regulator scaling), the
    twin's measurement supplies the Hall voltages, the regulator pressures (as monitor
    voltages ``1 + 4 p / p_max``) and the IMU orientation(s). ``step(dt)`` advances the
    twin's own clock by ``dt``, tracking the total so that many small steps add up (the
    twin simulates in substeps of ``twin.dt``). The twin's own limiter should not bind
    before the rig's: :func:`twin_device_model` gives it a rate limit it never reaches.
    """

    def __init__(self, twin, *, p_max_Pa: float = 0.5e6, v_max: float = 10.0) -> None:
        self.twin = twin
        self.p_max_Pa, self.v_max = p_max_Pa, v_max
        self.n_pressure = int(twin.n_channels)
        m = twin.read()
        self._m = m
        self.n_hall = int(np.size(m.hall_V)) if m.hall_V is not None else self.n_pressure
        self.n_imu = 0 if m.quat_wxyz is None else int(np.reshape(m.quat_wxyz, (-1, 4)).shape[0])
        self._setpoint = np.zeros(self.n_pressure)
        self._target = float(twin.time())
        #: age of the twin's sample each time the board read it (twin time - sample time), s
        self.sample_age_s: deque[float] = deque(maxlen=100_000)

    def apply_command_V(self, v: np.ndarray) -> None:
        self._setpoint = np.clip(np.asarray(v, float), 0.0, self.v_max) / self.v_max * self.p_max_Pa
        self.twin.send_pressures(self._setpoint)

    def step(self, dt: float) -> None:
        if dt > 0:
            self._target += dt
            self.twin.wait_until(self._target)
            self._m = self.twin.read()

    def hall_V(self) -> np.ndarray:
        self.sample_age_s.append(float(self.twin.time() - self._m.t))
        return np.clip(np.nan_to_num(np.asarray(self._m.hall_V, float), nan=0.0), 0.0, 5.0)

    def monitor_V(self) -> np.ndarray:
        p = self._m.pressure_Pa if self._m.pressure_Pa is not None else self._setpoint
        return 1.0 + 4.0 * np.clip(np.asarray(p, float) / self.p_max_Pa, 0.0, 1.0)

    def imu_quat(self) -> np.ndarray:
        if self._m.quat_wxyz is None:
            return np.zeros((0, 4))
        return np.reshape(np.asarray(self._m.quat_wxyz, float), (-1, 4))


# --------------------------------------------------------------------------- direct reference


class ModelPlant:
    """A :class:`DeviceModel` run directly as a :class:`ocm.plant.Plant` in simulated time.

    The same limits and scaling as a :class:`~ocm.hardware.rig.SerialRig`, sensors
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
        p_max_Pa: float = 0.5e6,
        v_max: float = 10.0,
        sample_rate_Hz: float = 100.0,
        sensor_delay_s: float = 0.0,
    ) -> None:
        if not sensor_delay_s >= 0:
            raise DesignError(f"sensor_delay_s = {sensor_delay_s!r} must be >= 0")
        self.model = model
        self.n_channels = model.n_pressure
        self.limits = limits or PressureLimits(hardware_max_Pa=p_max_Pa)
        self.p_max_Pa, self.v_max = p_max_Pa, v_max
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
            pressure_Pa=(mon - 1.0) / 4.0 * self.p_max_Pa,
        ))
        while len(self._samples) > 1 and self._samples[1].t <= self._t - self._delay + 1e-12:
            self._samples.popleft()

    def time(self) -> float:
        return self._t

    def send_pressures(self, p_Pa) -> np.ndarray:
        applied = self._limiter(p_Pa, self._t)
        self.model.apply_command_V(applied / self.p_max_Pa * self.v_max)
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


# --------------------------------------------------------------------------- device logic


class BoardLogic:
    """The reference firmware's behaviour (firmware/ocm_board), clock passed in.

    ``feed(data, now)`` handles host bytes and returns the reply bytes; ``tick(now)``
    runs the watchdog; ``sample(now, hall_V, monitor_V)`` is one ``SENS`` line.
    ``on_command(v)`` is called with the regulator voltages whenever the outputs change.
    """

    def __init__(
        self,
        n_pressure: int,
        n_hall: int,
        on_command: Callable[[np.ndarray], None],
        *,
        version: str = PROTOCOL_VERSION,
        watchdog_s: float = WATCHDOG_S,
        t0: float = 0.0,
    ) -> None:
        self.n_pressure, self.n_hall = n_pressure, n_hall
        self.on_command = on_command
        self.version = version
        self.watchdog_s = watchdog_s
        self.t0 = t0
        self.state = "VENTED"
        self.command_V = np.zeros(n_pressure)
        self.last_valid_host = t0
        self.sample_seq = 0
        self.drop_acks = False
        self.counts = {"HELLO": 0, "SET": 0, "VENT": 0, "PING": 0, "ERR": 0, "watchdog": 0}
        self._out = bytearray()
        self._now = t0
        self.parser = HostLineParser(n_pressure, on_reject=self._reject)

    def _board_time(self, now: float) -> float:
        return min(max(now - self.t0, 0.0), BOARD_TIME_US_MAX / 1e6)

    def _reject(self, reason: str) -> None:
        if reason in REJECT_ERROR_CODE:
            code = REJECT_ERROR_CODE[reason]
            self._send_error(code, code.name.lower())

    def _send_error(self, code: int, text: str) -> None:
        self.counts["ERR"] += 1
        self._out += encode_error(int(code), text)

    def _set_outputs(self, v: np.ndarray) -> None:
        self.command_V = np.asarray(v, float).copy()
        self.on_command(self.command_V)

    def feed(self, data: bytes, now: float) -> bytes:
        self._now = now
        for msg in self.parser.feed(data):
            self.last_valid_host = now
            if isinstance(msg, SetPressures):
                self.counts["SET"] += 1
                if self.state == "TRIPPED":
                    self._send_error(ErrorCode.TRIPPED, "tripped")
                    continue
                self._set_outputs(np.asarray(msg.values))
                self.state = "ARMED"
                if not self.drop_acks:
                    self._out += encode_ack(msg.seq)
            elif isinstance(msg, HelloRequest):
                self.counts["HELLO"] += 1
                if self.state == "TRIPPED":
                    self.state = "VENTED"
                self._out += encode_hello(self.n_pressure, self.n_hall, self.version)
            elif isinstance(msg, Vent):
                self.counts["VENT"] += 1
                self._set_outputs(np.zeros(self.n_pressure))
                if self.state == "ARMED":
                    self.state = "VENTED"
                self._out += encode_heartbeat(self._board_time(now), self.state)
            elif isinstance(msg, Ping):
                self.counts["PING"] += 1
                self._out += encode_heartbeat(self._board_time(now), self.state)
        return self._take()

    def tick(self, now: float) -> bytes:
        if self.state == "ARMED" and now - self.last_valid_host > self.watchdog_s:
            self._set_outputs(np.zeros(self.n_pressure))
            self.state = "TRIPPED"
            self.counts["watchdog"] += 1
            self._send_error(ErrorCode.WATCHDOG, "watchdog")
            self._out += encode_heartbeat(self._board_time(now), self.state)
        return self._take()

    def fault(self, now: float, text: str) -> bytes:
        """A board-side fault: outputs to 0 V, TRIPPED, ``ERR,8,text``."""
        self._set_outputs(np.zeros(self.n_pressure))
        self.state = "TRIPPED"
        clean = re.sub(r"[^\x20-\x7e]|[$*,]", " ", text)[:32].strip() or "fault"
        self._send_error(ErrorCode.FAULT, clean)
        self._out += encode_heartbeat(self._board_time(now), self.state)
        return self._take()

    def sample(self, now: float, hall_V: Sequence[float], monitor_V: Sequence[float]) -> bytes:
        line = encode_sensor_sample(
            self._board_time(now),
            self.sample_seq,
            np.clip(np.asarray(hall_V, float), 0.0, 5.0),
            np.clip(np.asarray(monitor_V, float), 0.0, 5.0),
        )
        self.sample_seq = (self.sample_seq + 1) % 65536
        return line

    def _take(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out


_IMU_COMMAND = re.compile(rb"<([a-z]+)([0-9]*)>")


class ImuLogic:
    """An EBIMU's ASCII output and its configuration commands."""

    def __init__(self, mode: str = "quaternion", n_extra: int = 0) -> None:
        self.mode = mode
        self.n_extra = n_extra
        self._in = bytearray()
        self.commands: list[bytes] = []

    def feed(self, data: bytes) -> bytes:
        """Configuration commands in ``data`` -> ``<ok>`` replies (mode switches applied)."""
        self._in += data
        out = bytearray()
        for m in _IMU_COMMAND.finditer(bytes(self._in)):
            cmd = m.group(0)
            self.commands.append(cmd)
            if cmd == b"<sof1>":
                self.mode = "euler"
            elif cmd == b"<sof2>":
                self.mode = "quaternion"
            out += b"<ok>\r\n"
        cut = self._in.rfind(b">")
        if cut >= 0:
            del self._in[: cut + 1]
        if len(self._in) > 64:
            self._in.clear()
        return bytes(out)

    def line(self, quat_wxyz: np.ndarray) -> bytes:
        return encode_ebimu_line(quat_wxyz, self.mode, [0.0] * self.n_extra)


# --------------------------------------------------------------------------- pseudo-terminals


def _speed_constant(baud: int) -> int:
    const = getattr(termios, f"B{baud}", None)
    if const is None:
        raise DesignError(f"emulator baud = {baud}: not a standard rate of this system's terminals")
    return const


class _Pty:
    """One emulated serial device: the master end we drive, the slave path a host opens."""

    def __init__(self, name: str, baud: int, seed: int) -> None:
        self.name = name
        self.baud = baud
        self._speed = _speed_constant(baud)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[4] = attrs[5] = self._speed
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.open = True
        self.silent = False
        self.bytes_dropped = 0
        self.bytes_tx = 0
        self.bytes_rx = 0
        rng = np.random.default_rng(seed)
        self._garble = bytes(rng.integers(0, 256, 256, dtype=np.uint8).tolist())

    def baud_ok(self) -> bool:
        """True if the host set this device's baud rate (or nobody set another)."""
        try:
            return termios.tcgetattr(self._slave)[5] == self._speed
        except termios.error:
            return True

    def scramble(self, data: bytes) -> bytes:
        return data if self.baud_ok() else data.translate(self._garble)

    def write(self, data: bytes) -> None:
        if not self.open or not data:
            return
        data = self.scramble(data)
        try:
            n = os.write(self.master, data)
        except BlockingIOError:
            n = 0
        except OSError as exc:  # EIO: nobody can read any more
            if exc.errno != errno.EIO:
                raise
            n = 0
        self.bytes_tx += n
        self.bytes_dropped += len(data) - n

    def read(self) -> bytes:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno == errno.EIO:
                return b""
            raise
        self.bytes_rx += len(data)
        return self.scramble(data)

    def close(self) -> None:
        """The device disappears: the host's next read or write fails."""
        if self.open:
            self.open = False
            for fd in (self.master, self._slave):
                try:
                    os.close(fd)
                except OSError:
                    pass


class Emulator:
    """A board and ``model.n_imu`` IMUs behind pseudo-terminals, driven by ``model``.

    ``start()`` creates the terminals and the real-time thread; ``board_path`` and
    ``imu_paths`` are what a rig config's ``port`` keys name (``link_dir`` adds stable
    symlinks ``board``, ``imu1``, ...). Test hooks: ``inject(device, data)`` writes raw
    bytes into a host-bound stream, ``set_silent(device, True)`` stops its samples,
    ``disconnect(device)`` makes it disappear, ``board.drop_acks`` suppresses ACKs;
    device names are ``"board"``, ``"imu1"``, ``"imu2"``... ``watchdog_s``: the board's
    watchdog (the firmware's 250 ms; tests not about it use
    :data:`ocm.hardware.testrig.EMULATED_WATCHDOG_S`).
    """

    def __init__(
        self,
        model: DeviceModel,
        *,
        sample_rate_Hz: float = 100.0,
        imu_rate_Hz: float = 100.0,
        board_baud: int = 115200,
        imu_baud: int = EBIMU_BAUD,
        imu_mode: str = "quaternion",
        imu_extra_fields: int = 0,
        version: str = PROTOCOL_VERSION,
        link_dir: str | Path | None = None,
        seed: int = 0,
        watchdog_s: float = WATCHDOG_S,
    ) -> None:
        if not (10.0 <= sample_rate_Hz <= 1000.0 and 1.0 <= imu_rate_Hz <= 1000.0):
            raise DesignError(
                f"emulator rates: sample_rate_Hz = {sample_rate_Hz!r} must be in 10..1000, "
                f"imu_rate_Hz = {imu_rate_Hz!r} in 1..1000"
            )
        self.model = model
        self.sample_rate_Hz = sample_rate_Hz
        self.imu_rate_Hz = imu_rate_Hz
        self.board_baud, self.imu_baud = board_baud, imu_baud
        self.imu_mode = imu_mode
        self.imu_extra_fields = imu_extra_fields
        self.version = version
        self.link_dir = Path(link_dir) if link_dir is not None else None
        self.seed = seed
        self.clock = time.monotonic
        self._t0 = self.clock()
        self.board = BoardLogic(
            model.n_pressure, model.n_hall, self._apply, version=version, watchdog_s=watchdog_s, t0=self._t0
        )
        self.imus = [ImuLogic(imu_mode, imu_extra_fields) for _ in range(model.n_imu)]
        self._ports: dict[str, _Pty] = {}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t_model = self._t0
        self.samples_sent = 0
        self.imu_lines_sent = 0
        self.error: str | None = None
        self.max_loop_gap_s = 0.0

    # ------------------------------------------------------------------ life cycle

    @property
    def board_path(self) -> str:
        return self._ports["board"].path

    @property
    def imu_paths(self) -> list[str]:
        return [self._ports[f"imu{k + 1}"].path for k in range(len(self.imus))]

    def paths(self) -> dict[str, str]:
        """Device name -> the path a host opens (the symlink if ``link_dir`` is set)."""
        out = {}
        for name, port in self._ports.items():
            out[name] = str(self.link_dir / name) if self.link_dir is not None else port.path
        return out

    def start(self) -> Emulator:
        self._ports["board"] = _Pty("board", self.board_baud, self.seed)
        for k in range(len(self.imus)):
            self._ports[f"imu{k + 1}"] = _Pty(f"imu{k + 1}", self.imu_baud, self.seed + k + 1)
        if self.link_dir is not None:
            self.link_dir.mkdir(parents=True, exist_ok=True)
            for name, port in self._ports.items():
                link = self.link_dir / name
                if link.is_symlink() or link.exists():
                    link.unlink()
                link.symlink_to(port.path)
        self._thread = threading.Thread(target=self._run, name="ocm-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        with self._lock:
            for port in self._ports.values():
                port.close()
        if self.link_dir is not None:
            for name in self._ports:
                link = self.link_dir / name
                if link.is_symlink():
                    link.unlink()

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def serve_forever(self, duration_s: float | None = None) -> None:
        """Block until ``stop()`` (another thread or a signal handler) or ``duration_s``."""
        self._stop.wait(duration_s)

    # ------------------------------------------------------------------ test hooks

    def inject(self, device: str, data: bytes) -> None:
        with self._lock:
            self._ports[device].write(data)

    def set_silent(self, device: str, silent: bool = True) -> None:
        with self._lock:
            self._ports[device].silent = silent

    def disconnect(self, device: str) -> None:
        with self._lock:
            self._ports[device].close()

    def port_stats(self) -> dict[str, dict[str, int]]:
        return {
            name: {"bytes_tx": p.bytes_tx, "bytes_rx": p.bytes_rx, "bytes_dropped": p.bytes_dropped}
            for name, p in self._ports.items()
        }

    # ------------------------------------------------------------------ loop

    def _apply(self, v: np.ndarray) -> None:
        self.model.apply_command_V(v)

    def _advance(self, now: float) -> None:
        dt = now - self._t_model
        if dt > 0:
            self.model.step(dt)
            self._t_model = now

    def _run(self) -> None:
        board = self._ports["board"]
        imu_ports = [self._ports[f"imu{k + 1}"] for k in range(len(self.imus))]
        period = 1.0 / self.sample_rate_Hz
        imu_period = 1.0 / self.imu_rate_Hz
        next_sample = next_imu = self.clock()
        last = self.clock()
        try:
            while not self._stop.is_set():
                now = self.clock()
                wake = min(next_sample, next_imu if imu_ports else next_sample, now + 0.005)
                fds = [p.master for p in (board, *imu_ports) if p.open]
                if not fds:
                    self._stop.wait(0.01)
                    continue
                readable, _, _ = select.select(fds, [], [], max(0.0, wake - now))
                now = self.clock()
                self.max_loop_gap_s = max(self.max_loop_gap_s, now - last)
                last = now
                with self._lock:
                    if board.open and board.master in readable:
                        data = board.read()
                        if data:
                            self._advance(now)  # the new command acts from now on
                            board.write(self.board.feed(data, now))
                    for port, logic in zip(imu_ports, self.imus):
                        if port.open and port.master in readable:
                            port.write(logic.feed(port.read()))
                    if board.open:
                        board.write(self.board.tick(now))
                    if now >= next_sample:
                        self._advance(now)
                        if board.open and not board.silent:
                            board.write(self.board.sample(now, self.model.hall_V(), self.model.monitor_V()))
                            self.samples_sent += 1
                        next_sample += period
                        if next_sample < now:
                            next_sample = now + period  # fell behind: skip, as the firmware does
                    if imu_ports and now >= next_imu:
                        self._advance(now)
                        quats = self.model.imu_quat()
                        for port, logic, q in zip(imu_ports, self.imus, quats):
                            if port.open and not port.silent:
                                port.write(logic.line(q))
                                self.imu_lines_sent += 1
                        next_imu += imu_period
                        if next_imu < now:
                            next_imu = now + imu_period
        except Exception as exc:  # the model failed: the board vents and reports, as firmware would
            self.error = f"{type(exc).__name__}: {exc}"
            with self._lock:
                if board.open:
                    board.write(self.board.fault(self.clock(), "emulator model failed"))


# --------------------------------------------------------------------------- helpers for the CLI


def twin_device_model(seed: int = 0, robot="paper_fit", config=None, load=None):
    """(TwinDeviceModel, Hall calibration dicts, p_max_Pa) of a digital twin for emulation.

    The twin is built as the experiments build theirs (``robot``, ``config`` =
    :class:`ocm.twin.plant.TwinConfig`, ``seed``, ``load``), with its rate limit lifted
    (the rig's driver limits the commands; the emulated hardware has only its range).
    Its Hall sensors are calibrated on a separate bench twin of the same seed, as
    :func:`ocm.experiments.common.twin_setup` does, so the twin behind the terminals
    draws exactly the noise a direct twin of that seed draws.
    """
    from ocm.calibration.hall import fit_hall
    from ocm.twin.plant import DigitalTwin, TwinConfig

    cfg = config or TwinConfig()
    lim = cfg.limits
    emulated = cfg.with_(limits=PressureLimits(lim.min_Pa, lim.max_Pa, 1e12, lim.hardware_max_Pa))
    bench = DigitalTwin(robot, cfg, seed)
    V, L = bench.hall_calibration_data()
    calibrations = [fit_hall(V[i], L[i]).to_dict() for i in range(V.shape[0])]
    twin = DigitalTwin(robot, emulated, seed, load)
    p_max = float(cfg.regulator.max_Pa)
    model = TwinDeviceModel(twin, p_max_Pa=p_max)
    model.limits = lim  # what a rig config for this twin should enforce
    return model, calibrations, p_max


class TruthOnRigClock:
    """The ground truth of the twin behind an in-process :class:`Emulator`, on the clock of
    a plant that talks to it (a :class:`~ocm.hardware.rig.SerialRig`): ``at(t)`` takes
    times relative to the plant's first ``time()`` call, like a fresh twin's truth. For
    evaluating the serial path against ground truth; a real rig has no such channel."""

    def __init__(self, em: Emulator, rig) -> None:
        self.em, self.rig = em, rig
        self.t_first: float | None = None

    def at(self, t) -> dict:
        twin = self.em.model.twin
        # twin time = monotonic - emulator start; rig time = monotonic - rig start
        origin = (self.t_first or 0.0) + self.rig._t0 - self.em._t0
        with self.em._lock:  # the emulator thread appends to the truth log while it steps
            return twin.truth.at(np.asarray(t, float) + origin)


class EmulatedTwinRig:
    """A SerialRig to an in-process emulated twin, with that twin's ``truth`` (see
    :class:`TruthOnRigClock`). ``close`` closes the rig and stops the emulator.

    Records the timing the controller saw: ``sample_age_s`` (rig time at each ``read``
    minus the sample's receive time) and ``lateness_s`` (how late each ``wait_until``
    returned); with the twin's own sample age at each board sample
    (``TwinDeviceModel.sample_age_s``) that is the sensor delay of the serial path,
    which :meth:`mean_delay_s` sums up for the comparison with the direct twin.
    """

    def __init__(self, em: Emulator, rig) -> None:
        self.em, self.rig = em, rig
        self.n_channels, self.limits = rig.n_channels, rig.limits
        self.truth = TruthOnRigClock(em, rig)
        self.sample_age_s: deque[float] = deque(maxlen=100_000)
        self.lateness_s: deque[float] = deque(maxlen=100_000)

    def mean_delay_s(self) -> float:
        """Mean age of the twin state the controller acted on: the twin sample's age when
        the board sampled it + the board sample's age at ``read`` + the tick's lateness."""
        twin_age = self.em.model.sample_age_s
        parts = [twin_age, self.sample_age_s, self.lateness_s]
        return float(sum(np.mean(p) for p in parts if len(p)))

    def time(self) -> float:
        t = self.rig.time()
        if self.truth.t_first is None:
            self.truth.t_first = t
        return t

    def send_pressures(self, p_Pa) -> np.ndarray:
        return self.rig.send_pressures(p_Pa)

    def read(self) -> Measurement:
        m = self.rig.read()
        self.sample_age_s.append(self.rig.time() - m.t)
        return m

    def wait_until(self, t: float) -> None:
        self.rig.wait_until(t)
        self.lateness_s.append(max(0.0, self.rig.time() - t))

    def vent(self) -> None:
        self.rig.vent()

    def close(self) -> None:
        try:
            self.rig.close()
        finally:
            self.em.stop()


def emulated_rig_config(
    em: Emulator,
    *,
    hall_calibrations: Sequence[dict] = (),
    p_max_Pa: float = 0.5e6,
    limits: PressureLimits | None = None,
    name: str = "emulated rig",
) -> dict:
    """A rig config (dict, the TOML layout of examples/rig.toml) for an emulator's devices.

    ``limits`` default to the model's ``limits`` attribute if it has one (the twin's
    configured safety limits), else 0..40 kPa at 200 kPa/s. The silence limits are a test
    rig's (:func:`emulated_safety`), not a real rig's."""
    limits = limits or getattr(em.model, "limits", None) or PressureLimits(0.0, 40e3, 200e3, p_max_Pa)
    paths = em.paths()
    cfg: dict = {
        "name": name,
        "board": {
            "port": paths["board"],
            "baud": em.board_baud,
            "n_pressure": em.model.n_pressure,
            "n_hall": em.model.n_hall,
            "sample_rate_Hz": em.sample_rate_Hz,
        },
        "imu": [
            {"port": paths[f"imu{k + 1}"], "baud": em.imu_baud, "mode": em.imu_mode,
             "n_fields": {"quaternion": 4, "euler": 3}[em.imu_mode] + em.imu_extra_fields}
            for k in range(len(em.imus))
        ],
        "regulator": {"p_max_Pa": p_max_Pa},
        "limits": {"min_Pa": float(limits.min_Pa), "max_Pa": float(min(limits.max_Pa, p_max_Pa)),
                   "rate_Pa_per_s": float(limits.rate_Pa_per_s)},
        "safety": emulated_safety(em.sample_rate_Hz, em.imu_rate_Hz),
    }
    if hall_calibrations:
        cfg["hall"] = [dict(c) for c in hall_calibrations]
    return cfg
