"""OCM/1, the host <-> board line protocol: encoders and stream parsers.

The specification is ``docs/protocol.md``; this module is its executable form. Nothing
here opens a port or reads a clock, so every function can be fuzzed. One line is::

    $<BODY>*<CC>\\n        BODY = TYPE[,FIELD...]   CC = CRC-8 of BODY, two uppercase hex digits

Units on the wire are integers: millivolts (command, Hall and monitor voltages) and
microseconds (board time). The message objects carry volts (labelled ``_V``) and
seconds; pressures live in Pa on the host and never travel on the wire (the volts <-> Pa
scaling is :mod:`ocm.hardware.regulator`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ocm.errors import DesignError, RangeError

PROTOCOL_VERSION = "OCM/1"
#: Longest line from ``$`` to the checksum digits; the ``\r\n``/``\n`` terminator is extra.
MAX_LINE_BYTES = 128
#: Channels of each kind (pressure, Hall) per board: 3 segments x 3 chambers.
MAX_CHANNELS = 9
#: Sequence numbers count modulo 2**16.
SEQ_MAX = 0xFFFF
#: Regulator command range on the wire, mV (ITV2030 class: 0-10 V input).
COMMAND_MV_MAX = 10_000
#: Board analog input range (Hall and regulator monitor), mV.
INPUT_MV_MAX = 5_000
#: Board time is a never-wrapping microsecond count with at most 15 digits (31 years).
BOARD_TIME_US_MAX = 10**15 - 1
ERROR_TEXT_MAX = 32
#: Board vents if no valid host line arrives for this long, s.
WATCHDOG_S = 0.250
#: Host sends at least one line (SET or PING) this often, s.
HOST_KEEPALIVE_S = 0.100
#: Host gives up on the board after this long without a valid SENS line, s.
BOARD_SILENCE_S = 0.250
#: Host expects the ACK of a SET (and the reply to HELLO/PING/VENT) within this, s.
REPLY_TIMEOUT_S = 0.050
BOARD_STATES = ("VENTED", "ARMED", "TRIPPED")


class ErrorCode(IntEnum):
    """Codes of the board's ``ERR`` line (docs/protocol.md, "Errors")."""

    CHECKSUM = 1
    SYNTAX = 2
    UNKNOWN_TYPE = 3
    FIELD_COUNT = 4
    RANGE = 5
    WATCHDOG = 6
    TRIPPED = 7
    FAULT = 8


#: Why a line was rejected; the keys of every parser's ``stats``.
REJECT_REASONS = (
    "empty",
    "overlong",
    "non_ascii",
    "framing",
    "checksum",
    "unknown_type",
    "field_count",
    "non_numeric",
    "range",
)

#: The ERR code a board answers a rejected host line with (empty lines get no reply).
REJECT_ERROR_CODE = {
    "overlong": ErrorCode.SYNTAX,
    "non_ascii": ErrorCode.SYNTAX,
    "framing": ErrorCode.SYNTAX,
    "checksum": ErrorCode.CHECKSUM,
    "unknown_type": ErrorCode.UNKNOWN_TYPE,
    "field_count": ErrorCode.FIELD_COUNT,
    "non_numeric": ErrorCode.SYNTAX,
    "range": ErrorCode.RANGE,
}


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class Hello:
    """Board -> host: answer to ``HELLO`` with the protocol version and channel counts."""

    version: str
    n_pressure: int
    n_hall: int


@dataclass(frozen=True)
class SensorSample:
    """Board -> host: one sample. Board time in s, voltages in V (1 mV wire resolution)."""

    board_time_s: float
    seq: int
    hall_V: tuple[float, ...]
    monitor_V: tuple[float, ...]


@dataclass(frozen=True)
class Ack:
    """Board -> host: the SET with this sequence number was applied."""

    seq: int


@dataclass(frozen=True)
class ErrorReport:
    """Board -> host: an :class:`ErrorCode` value (1..99) and a short text."""

    code: int
    text: str


@dataclass(frozen=True)
class Heartbeat:
    """Board -> host: board time in s and its state, one of :data:`BOARD_STATES`."""

    board_time_s: float
    state: str


@dataclass(frozen=True)
class HelloRequest:
    """Host -> board: ask for version and channel counts; re-arms a tripped board."""


@dataclass(frozen=True)
class SetPressures:
    """Host -> board: regulator command voltages ``values`` in V (one per channel)."""

    seq: int
    values: tuple[float, ...]


@dataclass(frozen=True)
class Vent:
    """Host -> board: every regulator command to 0 V now."""


@dataclass(frozen=True)
class Ping:
    """Host -> board: keep-alive; the board answers with a heartbeat."""


BoardMessage = Hello | SensorSample | Ack | ErrorReport | Heartbeat
HostMessage = HelloRequest | SetPressures | Vent | Ping


# --------------------------------------------------------------------------- checksum

_CRC8_POLY = 0x07  # x^8 + x^2 + x + 1, init 0x00, not reflected, no final XOR (CRC-8/SMBUS)


def _crc8_of_byte(byte: int) -> int:
    """CRC-8 register after shifting one byte through an all-zero register."""
    crc = byte
    for _ in range(8):
        crc = ((crc << 1) ^ _CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


_CRC8_TABLE = tuple(_crc8_of_byte(b) for b in range(256))


def checksum(body: bytes | str) -> int:
    """CRC-8/SMBUS (poly 0x07, init 0) of a line body, i.e. the bytes between ``$`` and ``*``."""
    data = body.encode("ascii") if isinstance(body, str) else body
    crc = 0
    for byte in data:
        crc = _CRC8_TABLE[crc ^ byte]
    return crc


# --------------------------------------------------------------------------- encoders

_VERSION = re.compile(r"OCM/[0-9]{1,3}")
#: printable ASCII except '$' (0x24), '*' (0x2A) and ',' (0x2C)
_ERROR_TEXT = re.compile(r"[\x20-\x23\x25-\x29\x2b\x2d-\x7e]{1,%d}" % ERROR_TEXT_MAX)


def _frame(*fields: object) -> bytes:
    """One wire line: ``$`` + comma-joined fields + ``*`` + checksum + ``\\n``."""
    body = ",".join(str(f) for f in fields).encode("ascii")
    return b"$%s*%02X\n" % (body, checksum(body))


def _wire_int(value: int, lo: int, hi: int, what: str) -> int:
    """An integer field lo..hi, else RangeError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise RangeError(f"{what} = {value!r}: must be an integer in {lo}..{hi}")
    return int(value)


def _wire_mV(volts: float, max_mV: int, what: str) -> int:
    """Volts -> integer millivolts (rounded), else RangeError outside 0..max_mV."""
    mv = round(volts * 1000.0) if math.isfinite(volts) else -1
    if not 0 <= mv <= max_mV:
        raise RangeError(f"{what} = {volts!r} V: must be in 0..{max_mV / 1000:g} V")
    return mv


def _wire_us(seconds: float) -> int:
    """Board time in s -> integer microseconds, else RangeError."""
    us = round(seconds * 1e6) if math.isfinite(seconds) else -1
    if not 0 <= us <= BOARD_TIME_US_MAX:
        raise RangeError(f"board time = {seconds!r} s: must be in 0..{BOARD_TIME_US_MAX / 1e6:g} s")
    return us


def _wire_channels(volts: Sequence[float], max_mV: int, what: str) -> list[int]:
    """A per-channel voltage list -> millivolts; 1..MAX_CHANNELS entries."""
    if not 1 <= len(volts) <= MAX_CHANNELS:
        raise RangeError(f"{what}: {len(volts)} channels, allowed 1..{MAX_CHANNELS}")
    return [_wire_mV(v, max_mV, f"{what}[{i}]") for i, v in enumerate(volts)]


def encode_hello_request() -> bytes:
    """Host -> board ``$HELLO``."""
    return _frame("HELLO")


def encode_set_pressures(seq: int, command_V: Sequence[float]) -> bytes:
    """Host -> board ``$SET,seq,mV...``: regulator command voltages in V (0..10 V, 1 mV steps)."""
    mv = _wire_channels(command_V, COMMAND_MV_MAX, "command voltage")
    return _frame("SET", _wire_int(seq, 0, SEQ_MAX, "seq"), *mv)


def encode_vent() -> bytes:
    """Host -> board ``$VENT``."""
    return _frame("VENT")


def encode_ping() -> bytes:
    """Host -> board ``$PING``."""
    return _frame("PING")


def encode_hello(n_pressure: int, n_hall: int, version: str = PROTOCOL_VERSION) -> bytes:
    """Board -> host ``$HELLO,version,n_pressure,n_hall``."""
    if not _VERSION.fullmatch(version):
        raise RangeError(f"version = {version!r}: must look like 'OCM/1'")
    n_p = _wire_int(n_pressure, 1, MAX_CHANNELS, "n_pressure")
    return _frame("HELLO", version, n_p, _wire_int(n_hall, 1, MAX_CHANNELS, "n_hall"))


def encode_sensor_sample(
    board_time_s: float, seq: int, hall_V: Sequence[float], monitor_V: Sequence[float]
) -> bytes:
    """Board -> host ``$SENS,t_us,seq,hall_mV...,monitor_mV...`` (inputs 0..5 V)."""
    hall = _wire_channels(hall_V, INPUT_MV_MAX, "hall voltage")
    monitor = _wire_channels(monitor_V, INPUT_MV_MAX, "monitor voltage")
    seq = _wire_int(seq, 0, SEQ_MAX, "seq")
    return _frame("SENS", _wire_us(board_time_s), seq, *hall, *monitor)


def encode_ack(seq: int) -> bytes:
    """Board -> host ``$ACK,seq``."""
    return _frame("ACK", _wire_int(seq, 0, SEQ_MAX, "seq"))


def encode_error(code: int, text: str) -> bytes:
    """Board -> host ``$ERR,code,text``; text is 1..32 printable characters without ``$*,``."""
    if not _ERROR_TEXT.fullmatch(text):
        raise RangeError(f"error text {text!r}: 1..{ERROR_TEXT_MAX} printable chars, no '$*,'")
    return _frame("ERR", _wire_int(code, 1, 99, "error code"), text)


def encode_heartbeat(board_time_s: float, state: str) -> bytes:
    """Board -> host ``$HB,t_us,state``."""
    if state not in BOARD_STATES:
        raise RangeError(f"state = {state!r}: must be one of {BOARD_STATES}")
    return _frame("HB", _wire_us(board_time_s), state)


# --------------------------------------------------------------------------- line parsing


class LineRejected(Exception):
    """Raised inside a parser for the current line; ``feed`` counts it and never re-raises."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class LineSplitter:
    """Cuts a byte stream into ``\\n``-terminated lines with at most max_line_bytes + 1 buffered."""

    def __init__(self, max_line_bytes: int) -> None:
        self.max_line_bytes = max_line_bytes
        self._buf = bytearray()
        self._overflowed = False

    @property
    def pending_bytes(self) -> int:
        """Bytes of the unfinished line held in memory."""
        return len(self._buf)

    def feed(self, data: bytes) -> list[bytes | None]:
        """Complete lines without terminator (``\\r`` stripped); ``None`` for an overlong line."""
        *complete, tail = data.split(b"\n")
        lines: list[bytes | None] = []
        for piece in complete:
            self._append(piece)
            line = bytes(self._buf).removesuffix(b"\r")
            lines.append(None if self._overflowed or len(line) > self.max_line_bytes else line)
            self._buf.clear()
            self._overflowed = False
        self._append(tail)
        return lines

    def _append(self, piece: bytes) -> None:
        """Buffer a piece of the current line, or drop the line once it cannot fit."""
        if self._overflowed:
            return
        if len(self._buf) + len(piece) > self.max_line_bytes + 1:  # +1 for a '\r'
            self._overflowed = True
            self._buf.clear()
        else:
            self._buf += piece


_NOT_PRINTABLE = re.compile(rb"[^\x20-\x7e]")


class LineParser:
    """Shared machinery: splitting, the empty / non-ASCII checks, counting rejections.

    ``stats`` maps every reason in ``reasons`` to its count, ``n_ok`` counts accepted
    lines; together they account for every complete line fed. ``on_reject(reason)`` is
    called for each rejected line (a board emulator answers it with ``ERR``).
    """

    reasons: tuple[str, ...] = REJECT_REASONS

    def __init__(self, max_line_bytes: int, on_reject: Callable[[str], None] | None) -> None:
        self._splitter = LineSplitter(max_line_bytes)
        self._on_reject = on_reject
        self.stats = dict.fromkeys(self.reasons, 0)
        self.n_ok = 0

    @property
    def pending_bytes(self) -> int:
        """Bytes of the unfinished line held in memory (bounded by the line limit)."""
        return self._splitter.pending_bytes

    def _parse_stream(self, data: bytes, parse_line: Callable[[bytes], object]) -> list:
        """Split ``data`` and parse each complete printable line with ``parse_line``."""
        messages = []
        for line in self._splitter.feed(data):
            try:
                messages.append(parse_line(_printable(line)))
            except LineRejected as rejection:
                self.stats[rejection.reason] += 1
                if self._on_reject is not None:
                    self._on_reject(rejection.reason)
            else:
                self.n_ok += 1
        return messages


def _printable(line: bytes | None) -> bytes:
    """The line if it is non-empty printable ASCII, else LineRejected."""
    if line is None:
        raise LineRejected("overlong")
    if not line:
        raise LineRejected("empty")
    if _NOT_PRINTABLE.search(line):
        raise LineRejected("non_ascii")
    return line


_FRAME = re.compile(rb"\$([^$*]*)\*([0-9A-F]{2})")
_INT = re.compile(r"-?[0-9]+")

#: message type -> (number of fields after the type, handler taking those fields)
_Handlers = dict[str, tuple[int, Callable[[list[str]], object]]]


def _dispatch(line: bytes, handlers: _Handlers) -> object:
    """Check framing and checksum, then hand the fields to the handler of the type."""
    match = _FRAME.fullmatch(line)
    if match is None:
        raise LineRejected("framing")
    body, check = match.groups()
    if checksum(body) != int(check, 16):
        raise LineRejected("checksum")
    kind, *fields = body.decode("ascii").split(",")
    if kind not in handlers:
        raise LineRejected("unknown_type")
    n_fields, handler = handlers[kind]
    if len(fields) != n_fields:
        raise LineRejected("field_count")
    return handler(fields)


def _int_field(token: str, lo: int, hi: int) -> int:
    """A decimal integer field in lo..hi (lo >= 0); any sign, even ``-0``, is 'range'."""
    if not _INT.fullmatch(token):
        raise LineRejected("non_numeric")
    value = int(token)
    if token.startswith("-") or not lo <= value <= hi:
        raise LineRejected("range")
    return value


def _volts_fields(tokens: list[str], max_mV: int) -> tuple[float, ...]:
    """Millivolt fields -> volts."""
    return tuple(_int_field(t, 0, max_mV) / 1000.0 for t in tokens)


def _check_channel_count(n: int, what: str) -> None:
    """Constructor argument check: 1..MAX_CHANNELS, else DesignError."""
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CHANNELS:
        raise DesignError(f"{what} = {n!r}: must be an integer in 1..{MAX_CHANNELS}")


class BoardLineParser(LineParser):
    """Host side: parses the board's lines (HELLO, SENS, ACK, ERR, HB); never raises on input."""

    def __init__(
        self, n_pressure: int = 3, n_hall: int = 3, on_reject: Callable[[str], None] | None = None
    ) -> None:
        _check_channel_count(n_pressure, "n_pressure")
        _check_channel_count(n_hall, "n_hall")
        super().__init__(MAX_LINE_BYTES, on_reject)
        self.n_pressure = n_pressure
        self.n_hall = n_hall
        self._handlers: _Handlers = {
            "HELLO": (3, self._hello),
            "SENS": (2 + n_hall + n_pressure, self._sensor_sample),
            "ACK": (1, self._ack),
            "ERR": (2, self._error),
            "HB": (2, self._heartbeat),
        }

    def feed(self, data: bytes) -> list[BoardMessage]:
        """Messages of every complete valid line in ``data`` (partial lines are kept)."""
        return self._parse_stream(data, lambda line: _dispatch(line, self._handlers))

    @staticmethod
    def _hello(fields: list[str]) -> Hello:
        version, n_pressure, n_hall = fields
        if not _VERSION.fullmatch(version):
            raise LineRejected("range")
        return Hello(
            version, _int_field(n_pressure, 1, MAX_CHANNELS), _int_field(n_hall, 1, MAX_CHANNELS)
        )

    def _sensor_sample(self, fields: list[str]) -> SensorSample:
        t_us = _int_field(fields[0], 0, BOARD_TIME_US_MAX)
        seq = _int_field(fields[1], 0, SEQ_MAX)
        hall = _volts_fields(fields[2 : 2 + self.n_hall], INPUT_MV_MAX)
        monitor = _volts_fields(fields[2 + self.n_hall :], INPUT_MV_MAX)
        return SensorSample(t_us / 1e6, seq, hall, monitor)

    @staticmethod
    def _ack(fields: list[str]) -> Ack:
        return Ack(_int_field(fields[0], 0, SEQ_MAX))

    @staticmethod
    def _error(fields: list[str]) -> ErrorReport:
        code, text = fields
        if not _ERROR_TEXT.fullmatch(text):
            raise LineRejected("range")
        return ErrorReport(_int_field(code, 1, 99), text)

    @staticmethod
    def _heartbeat(fields: list[str]) -> Heartbeat:
        t_us, state = fields
        if state not in BOARD_STATES:
            raise LineRejected("range")
        return Heartbeat(_int_field(t_us, 0, BOARD_TIME_US_MAX) / 1e6, state)


class HostLineParser(LineParser):
    """Board side (emulator): parses the host's lines (HELLO, SET, VENT, PING)."""

    def __init__(self, n_pressure: int = 3, on_reject: Callable[[str], None] | None = None) -> None:
        _check_channel_count(n_pressure, "n_pressure")
        super().__init__(MAX_LINE_BYTES, on_reject)
        self.n_pressure = n_pressure
        self._handlers: _Handlers = {
            "HELLO": (0, lambda _: HelloRequest()),
            "SET": (1 + n_pressure, self._set_pressures),
            "VENT": (0, lambda _: Vent()),
            "PING": (0, lambda _: Ping()),
        }

    def feed(self, data: bytes) -> list[HostMessage]:
        """Messages of every complete valid line in ``data`` (partial lines are kept)."""
        return self._parse_stream(data, lambda line: _dispatch(line, self._handlers))

    @staticmethod
    def _set_pressures(fields: list[str]) -> SetPressures:
        seq = _int_field(fields[0], 0, SEQ_MAX)
        return SetPressures(seq, _volts_fields(fields[1:], COMMAND_MV_MAX))

