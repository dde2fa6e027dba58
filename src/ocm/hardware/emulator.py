"""An emulated rig behind pseudo-terminals: an OCM/1 board and EBIMU IMUs over ``/dev/pts``.

:class:`Emulator` opens one pseudo-terminal per device (``os.openpty``), runs a
real-time loop in a thread that moves bytes between the terminals and the devices'
firmware logic (:mod:`ocm.hardware.device_logic`: the board's states, watchdog and
``SENS`` stream at a fixed rate, the EBIMU's lines), and moves the voltages from and to a
device model (:mod:`ocm.hardware.devices`) advanced in wall-clock time. A host opens the
slave paths (``board_path``, ``imu_paths``) with pyserial exactly as it opens a real rig;
:func:`ocm.hardware.testrig.emulated_rig_config` writes the rig config for them.

The emulator reads the baud rate the host set on the terminal; if it differs from the
device's, every byte in both directions is scrambled, as a UART at the wrong rate
scrambles them, so a wrong ``baud`` in a rig config fails as it would on hardware.
"""

from __future__ import annotations

import errno
import os
import select
import termios
import threading
import time
import tty
from pathlib import Path

import numpy as np

from ocm.errors import DesignError
from ocm.hardware.device_logic import BoardLogic, ImuLogic
from ocm.hardware.devices import DeviceModel
from ocm.hardware.ebimu import EBIMU_BAUD
from ocm.hardware.protocol import PROTOCOL_VERSION, WATCHDOG_S

__all__ = ["Emulator"]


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
    :data:`ocm.hardware.testrig.EMULATED_WATCHDOG_S`). ``lock`` is held while the loop
    steps the model; ``t0`` is the ``clock`` reading the model's time counts from.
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
        #: the clock's reading at construction, s: the device model's time zero
        self.t0 = self.clock()
        self.board = BoardLogic(
            model.n_pressure, model.n_hall, model.apply_command_V, version=version, watchdog_s=watchdog_s, t0=self.t0
        )
        self.imus = [ImuLogic(imu_mode, imu_extra_fields) for _ in range(model.n_imu)]
        self._ports: dict[str, _Pty] = {}
        #: held by the loop while it steps the model or writes to a terminal
        self.lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t_model = self.t0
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
        with self.lock:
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
        with self.lock:
            self._ports[device].write(data)

    def set_silent(self, device: str, silent: bool = True) -> None:
        with self.lock:
            self._ports[device].silent = silent

    def disconnect(self, device: str) -> None:
        with self.lock:
            self._ports[device].close()

    def port_stats(self) -> dict[str, dict[str, int]]:
        return {
            name: {"bytes_tx": p.bytes_tx, "bytes_rx": p.bytes_rx, "bytes_dropped": p.bytes_dropped}
            for name, p in self._ports.items()
        }

    # ------------------------------------------------------------------ loop

    def advance_to(self, now: float) -> None:
        """Step the device model to clock time ``now`` (s, ``clock``); the caller holds
        ``lock``. Public for a board other than :class:`BoardLogic` driving the model
        (``firmware/sim``)."""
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
                try:
                    readable, _, _ = select.select(fds, [], [], max(0.0, wake - now))
                except OSError as exc:  # a device disconnected (its fd closed) after the list was made
                    if exc.errno != errno.EBADF:
                        raise
                    continue
                now = self.clock()
                self.max_loop_gap_s = max(self.max_loop_gap_s, now - last)
                last = now
                with self.lock:
                    if board.open and board.master in readable:
                        data = board.read()
                        if data:
                            self.advance_to(now)  # the new command acts from now on
                            board.write(self.board.feed(data, now))
                    for port, logic in zip(imu_ports, self.imus):
                        if port.open and port.master in readable:
                            port.write(logic.feed(port.read()))
                    if board.open:
                        board.write(self.board.tick(now))
                    if now >= next_sample:
                        self.advance_to(now)
                        if board.open and not board.silent:
                            board.write(self.board.sample(now, self.model.hall_V(), self.model.monitor_V()))
                            self.samples_sent += 1
                        next_sample += period
                        if next_sample < now:
                            next_sample = now + period  # fell behind: skip, as the firmware does
                    if imu_ports and now >= next_imu:
                        self.advance_to(now)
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
            with self.lock:
                if board.open:
                    board.write(self.board.fault(self.clock(), "emulator model failed"))
