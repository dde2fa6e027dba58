"""The emulated devices' firmware logic, with the clock passed in and no I/O.

:class:`BoardLogic` behaves like the reference firmware (``firmware/ocm_board``: VENTED /
ARMED / TRIPPED, 250 ms watchdog, ``ERR`` for every rejected host line, ``SENS`` lines);
:class:`ImuLogic` like an EBIMU (ASCII lines, ``<sof1>``/``<sof2>``/``<soc1>`` answered
with ``<ok>``). Bytes in, bytes out: :class:`ocm.hardware.emulator.Emulator` moves them
over pseudo-terminals, tests drive them directly.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence

import numpy as np

from ocm.hardware.ebimu import encode_ebimu_line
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

__all__ = ["BoardLogic", "ImuLogic"]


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
