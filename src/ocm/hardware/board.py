"""pyserial driver of an OCM/1 board (docs/protocol.md): handshake, SET/ACK, keep-alive.

A daemon reader thread reads whatever the port has, feeds
:class:`ocm.hardware.protocol.BoardLineParser` (which never raises on input: bad lines
are counted in ``parser.stats``) and acts on each message. The control thread only
writes (``send_set``, ``vent``, ``ping``) and reads the latest sample. Everything that
makes the board unusable -- the port disappearing, the board's watchdog firing, an
error report, three missing ACKs, a degraded link, a board reset -- trips the shared
:class:`ocm.hardware.safety.SafetyLatch`, whose owner vents.

Host rules implemented here are those of docs/protocol.md §8 ("Host rules"); how each
is decided is in docs/hardware.md.
"""

from __future__ import annotations

import os
import select
import termios
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import serial
from ocm.errors import DataError, DesignError, SafetyError
from ocm.hardware.protocol import (
    BOARD_SILENCE_S,
    HOST_KEEPALIVE_S,
    PROTOCOL_VERSION,
    REPLY_TIMEOUT_S,
    SEQ_MAX,
    Ack,
    BoardLineParser,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    Hello,
    SensorSample,
    encode_hello_request,
    encode_ping,
    encode_set_pressures,
    encode_vent,
)
from ocm.hardware.safety import RejectRateMonitor, SafetyLatch

#: Allowance for the board crystal's drift against the host clock when estimating the
#: board -> host clock offset (200 ppm, four times a common crystal's tolerance).
CLOCK_DRIFT = 2e-4
#: A sample stamped this much (s) later than its arrival allows (board time mapped to host
#: time by the running offset) is stamped in the future (a buggy board clock) and dropped.
MAX_BOARD_AHEAD_S = 0.05
#: Longest single wait (s) of :func:`write_line` for a full output queue before it looks at
#: its clock again.
WRITE_POLL_S = 0.01
#: Unknown-type ERR reports tolerated before calling it a version mismatch.
MAX_UNKNOWN_TYPE_ERRORS = 3
#: Errors that mean "serial port gone" when raised by pyserial on read/write (termios
#: raises its own error type, not an OSError, e.g. from tcdrain on a hung-up line).
PORT_ERRORS = (serial.SerialException, OSError, TypeError, AttributeError, ValueError, termios.error)


def port_error_text(exc: BaseException) -> str:
    """A short cause for a failed read/write (pyserial's hang-up message is long)."""
    text = str(exc)
    if "returned no data" in text:
        return "hang-up: the device closed the line"
    return text


def write_line(ser, data: bytes, timeout_s: float, clock: Callable[[], float] = time.monotonic) -> None:
    """Write all of ``data`` to the port ``ser``; ``serial.SerialTimeoutException`` only if
    the port took no bytes for ``timeout_s`` (s, on ``clock``) while some were left.

    pyserial's own ``write`` checks its timeout after each ``os.write``, so a line that went
    out whole still raises "Write timeout" if the writing thread was delayed past the
    timeout (a loaded host), and the host called a present board lost. Here the time only
    counts while the kernel refuses bytes (its output queue full: the line is really stuck).
    A port without a file descriptor (not POSIX) uses pyserial's ``write``.
    """
    fd = getattr(ser, "fd", None)
    if fd is None:
        ser.write(data)
        return
    view, deadline = memoryview(data), None
    while True:
        try:
            view = view[os.write(fd, view):]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as exc:
            raise serial.SerialException(f"write failed: {exc}") from None
        if not view:
            return
        now = clock()
        deadline = now + timeout_s if deadline is None else deadline
        if now >= deadline:
            raise serial.SerialTimeoutException("Write timeout")
        select.select([], [fd], [], min(deadline - now, WRITE_POLL_S))


def open_port(port: str, baud: int, what: str, write_timeout_s: float = 0.1) -> serial.Serial:
    """Open a serial port exclusively, 8N1, or DesignError naming the config key and cause."""
    try:
        ser = serial.Serial(
            port, baud, timeout=0.02, write_timeout=write_timeout_s, exclusive=True
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        cause = getattr(exc, "strerror", None) or str(exc)
        hint = (
            "check the port name (ls /dev/ttyACM* /dev/ttyUSB* /dev/serial/by-id/), that "
            "no other program holds it, and that you may open it (group dialout); "
            "`ocm emulate` prints the ports of an emulated rig"
        )
        raise DesignError(f"{what}.port = {port!r}: cannot open it at {baud} baud ({cause}); {hint}") from None
    try:
        ser.reset_input_buffer()
    except PORT_ERRORS:
        pass
    return ser


@dataclass
class _Pending:
    seq: int
    t_sent: float


class BoardDriver:
    """One OCM/1 board on one serial port.

    Parameters are the rig configuration's ``[board]`` and ``[safety]`` values;
    ``latch`` is tripped on every fault (the owner's ``on_trip`` vents);
    ``on_sample(sample, host_time)`` is called in the reader thread for each valid
    ``SENS`` in arrival order (the rig builds its measurement and log row there).
    """

    def __init__(
        self,
        port: str,
        baud: int,
        n_pressure: int,
        n_hall: int,
        latch: SafetyLatch,
        *,
        silence_s: float = BOARD_SILENCE_S,
        ack_timeout_s: float = REPLY_TIMEOUT_S,
        max_missed_acks: int = 3,
        keepalive_s: float = HOST_KEEPALIVE_S,
        reject_monitor: RejectRateMonitor | None = None,
        write_timeout_s: float = 0.1,
        on_sample: Callable[[SensorSample, float], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        what: str = "board",
    ) -> None:
        self.port = port
        self.baud = baud
        self.n_pressure = n_pressure
        self.n_hall = n_hall
        self.latch = latch
        self.silence_s = silence_s
        self.ack_timeout_s = ack_timeout_s
        self.max_missed_acks = max_missed_acks
        self.keepalive_s = keepalive_s
        self.rejects = reject_monitor or RejectRateMonitor()
        self.write_timeout_s = write_timeout_s
        self.on_sample = on_sample
        self.clock = clock
        self.what = what
        self.parser = BoardLineParser(n_pressure, n_hall)
        self._ser: serial.Serial | None = None
        self._reader: threading.Thread | None = None
        self._stopping = False
        self._wlock = threading.Lock()
        self._cond = threading.Condition()
        self._hello_event = threading.Event()
        self.hello: Hello | None = None
        self.connected = False  # handshake done
        self.armed = False  # a SET was sent since the last VENT
        self.board_state: str | None = None
        self.port_error: str | None = None
        # counters
        self.bytes_rx = 0
        self.bytes_tx = 0  # bytes handed to the port
        self.lines_tx = 0
        self.n_samples = 0
        self.lost_samples = 0
        self.repeated_seq = 0  # samples whose seq repeats the previous one's
        self.future_samples = 0  # samples stamped ahead of the host clock, dropped
        self.seq_seen: int | None = None  # board seq of the latest valid SENS line, kept or not
        self.acks = 0
        self.acks_missed = 0
        self.acks_unknown = 0
        self.hellos = 0
        self.errors: dict[int, int] = {}
        self.heartbeats = 0
        self.ack_latency_s: deque[float] = deque(maxlen=10_000)
        # state of the stream
        self.last_sample: SensorSample | None = None
        self.last_sample_t: float | None = None
        self.last_tx_t: float = -float("inf")
        self._last_board_seq: int | None = None
        self._last_board_t: float | None = None
        self._offset: float | None = None  # host time - board time, running minimum
        self._offset_t = 0.0
        self._pending: deque[_Pending] = deque()
        self._consecutive_missed = 0
        self._seq = 0

    # ------------------------------------------------------------------ life cycle

    def open(self) -> None:
        """Open the port and start the reader thread (DesignError if it cannot be opened)."""
        self._ser = open_port(self.port, self.baud, self.what, self.write_timeout_s)
        self._reader = threading.Thread(target=self._read_loop, name="ocm-board-rx", daemon=True)
        self._reader.start()

    def close(self) -> None:
        """Stop the reader and close the port (no VENT here: the rig vents first)."""
        self._stopping = True
        ser = self._ser
        if ser is not None:
            try:
                ser.cancel_read()
            except PORT_ERRORS:
                pass
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(1.0)
        if ser is not None:
            try:
                ser.close()
            except PORT_ERRORS:
                pass
        with self._cond:
            self._cond.notify_all()

    def handshake(self, timeout_s: float = 3.0, interval_s: float = 0.1) -> Hello:
        """Send HELLO every ``interval_s`` until the board answers (docs/protocol.md §7).

        Raises DataError naming the port and baud if no valid reply comes within
        ``timeout_s`` (with what was received instead), if the board speaks another
        protocol version, or if its channel counts differ from the configuration.
        """
        deadline = self.clock() + timeout_s
        while not self._hello_event.is_set():
            self._write(encode_hello_request(), "HELLO")
            if self._hello_event.wait(interval_s):
                break
            if self.port_error is not None:
                raise DataError(f"{self.what} {self.port}: lost during the handshake ({self.port_error})")
            if self.clock() >= deadline:
                raise DataError(self._no_hello_message(timeout_s))
        hello = self.hello
        assert hello is not None
        if hello.version != PROTOCOL_VERSION:
            raise DataError(
                f"{self.what} {self.port} speaks protocol {hello.version}, this host speaks "
                f"{PROTOCOL_VERSION}: flash matching firmware (firmware/ocm_board) or use a "
                f"matching ocm version; no SET was sent"
            )
        if (hello.n_pressure, hello.n_hall) != (self.n_pressure, self.n_hall):
            raise DataError(
                f"{self.what} {self.port} reports {hello.n_pressure} pressure and {hello.n_hall} Hall "
                f"channels, the rig config says {self.what}.n_pressure = {self.n_pressure} and "
                f"{self.what}.n_hall = {self.n_hall}: fix the config or the firmware; no SET was sent"
            )
        # The link is judged from here on: stale bytes of the connect are forgotten.
        self.rejects = RejectRateMonitor(
            self.rejects.max_fraction, self.rejects.window_s, self.rejects.min_lines
        )
        if self.last_sample_t is None:  # silence counts from the handshake on
            self.last_sample_t = self.clock()
        self.connected = True
        return hello

    def _no_hello_message(self, timeout_s: float) -> str:
        """Why the handshake failed, from what the reader saw."""
        rejected = {k: v for k, v in self.parser.stats.items() if v}
        head = f"{self.what} {self.port}: no valid HELLO reply within {timeout_s:g} s at {self.baud} baud"
        if self.bytes_rx == 0:
            return (
                f"{head}; nothing at all was received: check that the board is powered, runs "
                f"the OCM/1 firmware and that {self.what}.port is its port"
            )
        if self.parser.n_ok == 0:
            return (
                f"{head}; {self.bytes_rx} bytes arrived but not one valid line (rejected: "
                f"{rejected}): the baud rate is probably wrong -- {self.what}.baud = {self.baud} "
                f"must match the firmware's (reference firmware: 115200)"
            )
        return (
            f"{head}; {self.parser.n_ok} valid lines arrived (rejected: {rejected}) but no "
            f"HELLO reply: the board does not answer HELLO (old or foreign firmware?)"
        )

    # ------------------------------------------------------------------ writing

    def _write(self, line: bytes, what: str, armed: bool = False) -> None:
        """Write one line; a failure trips the latch (device lost) and raises SafetyError.

        ``armed`` (a SET): refused with SafetyError if a trip has started, tested under
        the same lock as the write, so a SET computed before a trip is either on the wire
        before the trip's VENT or never sent.
        """
        ser = self._ser
        try:
            with self._wlock:
                if armed and self.latch.tripped:
                    raise SafetyError(f"{self.latch.message} (SET not sent)")
                if ser is None or self._stopping:
                    raise serial.SerialException("port closed")
                write_line(ser, line, self.write_timeout_s)
                self.last_tx_t = self.clock()
                self.bytes_tx += len(line)
                self.lines_tx += 1
                self.armed = self.armed or armed
        except PORT_ERRORS as exc:
            reason = f"{self.what} {self.port} disappeared (writing {what} failed: {port_error_text(exc)})"
            self.port_error = self.port_error or port_error_text(exc)
            if self.connected:
                self.latch.trip(reason)
                self.latch.check()
            raise SafetyError(reason) from None

    def send_set(self, command_V: Sequence[float]) -> int:
        """Send ``SET`` with one command voltage per board channel; returns its seq."""
        self.latch.check()
        if not self.connected:
            raise SafetyError(f"{self.what} {self.port}: SET before a successful handshake")
        self._seq = (self._seq + 1) % (SEQ_MAX + 1)
        line = encode_set_pressures(self._seq, command_V)
        with self._cond:
            self._pending.append(_Pending(self._seq, self.clock()))
        self._write(line, "SET", armed=True)
        return self._seq

    def vent(self) -> bool:
        """Send ``VENT`` (best effort, never raises); True if it was written to the port.

        No ``flush`` (tcdrain): a safety path must not wait on the kernel's output queue
        of a line that may be hung up; the kernel sends what was written.
        """
        self.armed = False
        ser = self._ser
        if ser is None:
            return False
        try:
            with self._wlock:
                line = encode_vent()
                write_line(ser, line, self.write_timeout_s)
                self.last_tx_t = self.clock()
                self.bytes_tx += len(line)
                self.lines_tx += 1
            return True
        except Exception as exc:  # whatever the port raises, VENT must not raise
            self.port_error = self.port_error or port_error_text(exc)
            return False

    def keepalive(self, now: float) -> None:
        """Supervisor task: ``PING`` if nothing was sent for ``keepalive_s``."""
        if self.connected and now - self.last_tx_t >= self.keepalive_s:
            self._write(encode_ping(), "PING")

    # ------------------------------------------------------------------ supervision

    def check(self, now: float) -> str | None:
        """Supervisor check: board silence and a degraded link."""
        if not self.connected:
            return None
        last = self.last_sample_t
        if last is not None and now - last > self.silence_s:
            return (
                f"{self.what} {self.port}: no valid sensor sample for {now - last:.3f} s "
                f"(limit {self.silence_s:g} s) after {self.n_samples} samples"
                + (f"; {self.future_samples} samples stamped in the future were dropped" if self.future_samples else "")
            )
        if self.rejects.degraded(now):
            frac, total = self.rejects.fraction(now)
            return (
                f"{self.what} {self.port}: link degraded, {frac:.0%} of the last {total} lines "
                f"rejected over {self.rejects.window_s:g} s (limit {self.rejects.max_fraction:.0%}; "
                f"rejected so far: {self.reject_stats()})"
            )
        return None

    def reject_stats(self) -> dict[str, int]:
        return {k: v for k, v in self.parser.stats.items() if v}

    def wait_sample(self, after: int, timeout: float) -> bool:
        """Block until more than ``after`` samples arrived (True), a fault, or the timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.n_samples <= after:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.latch.tripped or self._stopping:
                    return self.n_samples > after
                self._cond.wait(min(remaining, 0.05))
        return True

    # ------------------------------------------------------------------ reading

    def _read_loop(self) -> None:
        ser = self._ser
        assert ser is not None
        while not self._stopping:
            try:
                data = ser.read(ser.in_waiting or 1)
            except PORT_ERRORS as exc:
                if not self._stopping:
                    self._port_lost(exc)
                return
            if not data:
                continue
            now = self.clock()
            self.bytes_rx += len(data)
            ok0, bad0 = self.parser.n_ok, sum(self.parser.stats.values())
            try:
                for message in self.parser.feed(data):
                    self._handle(message, now)
            except Exception as exc:  # a bug in a handler must not leave the rig unsupervised
                self.latch.trip(f"{self.what} {self.port}: reader failed: {type(exc).__name__}: {exc}")
                return
            self.rejects.record(now, self.parser.n_ok - ok0, sum(self.parser.stats.values()) - bad0)

    def _port_lost(self, exc: Exception) -> None:
        self.port_error = port_error_text(exc)
        with self._cond:
            self._cond.notify_all()
        if self.connected:
            self.latch.trip(
                f"{self.what} {self.port} disappeared ({self.port_error}) after {self.n_samples} samples"
            )

    def _handle(self, message: object, now: float) -> None:
        if isinstance(message, SensorSample):
            self._on_sample(message, now)
        elif isinstance(message, Ack):
            self._on_ack(message, now)
        elif isinstance(message, Heartbeat):
            self.heartbeats += 1
            self.board_state = message.state
            if message.state == "TRIPPED" and self.connected and self.armed:
                self.latch.trip(f"{self.what} {self.port} reports state TRIPPED (it vented itself)")
        elif isinstance(message, ErrorReport):
            self._on_error(message)
        elif isinstance(message, Hello):
            self.hellos += 1
            if self.hello is None:
                self.hello = message
                self._hello_event.set()

    def _on_sample(self, s: SensorSample, now: float) -> None:
        """Book-keeping of one SENS; ``on_sample`` (the log row) runs before a fault this
        sample reveals is tripped, so the sample that trips is in the log."""
        self.seq_seen = s.seq
        reset = None
        if self._last_board_t is not None and s.board_time_s < self._last_board_t:
            if self.connected:
                reset = (
                    f"{self.what} {self.port} was reset (board time went back from "
                    f"{self._last_board_t:.6f} s to {s.board_time_s:.6f} s)"
                )
            self._offset = None
        if reset is None and self._offset is not None:
            # Every sample arrives after it was sent: host time - board time never falls below
            # the running minimum (plus drift); one far below was stamped in the future.
            floor = self._offset + CLOCK_DRIFT * (now - self._offset_t)
            if now - s.board_time_s < floor - MAX_BOARD_AHEAD_S:
                self.future_samples += 1
                return
        if self._last_board_seq is not None:
            if s.seq == self._last_board_seq:
                self.repeated_seq += 1  # a stuck counter, not 65535 lost samples
            else:
                self.lost_samples += (s.seq - self._last_board_seq - 1) % (SEQ_MAX + 1)
        self._last_board_seq = s.seq
        self._last_board_t = s.board_time_s
        # Running minimum of (host receive time - board time): the board's send time in
        # host time is then board_time + offset, whatever delays the reader thread saw.
        offset = now - s.board_time_s
        if self._offset is None:
            self._offset = offset
        else:
            self._offset = min(self._offset + CLOCK_DRIFT * (now - self._offset_t), offset)
        self._offset_t = now
        sent_host_t = s.board_time_s + self._offset
        with self._cond:
            self.last_sample = s
            self.last_sample_t = now
            self.n_samples += 1
            fault = self._expire_acks(sent_host_t, now)
            self._cond.notify_all()
        if self.on_sample is not None:
            self.on_sample(s, now)
        if reset or fault:
            self.latch.trip(reset or fault)

    def _expire_acks(self, sent_host_t: float, now: float) -> str | None:
        """SETs whose ACK should precede this sample in the stream are missed.

        A SET counts as missed only if the board sent this sample more than
        ``ack_timeout_s`` after the SET (board clock, mapped to host time) *and* it is
        that old on the host clock: a reader thread that was late does not fake misses.
        """
        while self._pending:
            p = self._pending[0]
            if not (p.t_sent + self.ack_timeout_s < sent_host_t and p.t_sent + self.ack_timeout_s < now):
                break
            self._pending.popleft()
            self.acks_missed += 1
            self._consecutive_missed += 1
            if self._consecutive_missed >= self.max_missed_acks and self.connected:
                return (
                    f"{self.what} {self.port}: {self._consecutive_missed} consecutive SETs without "
                    f"ACK within {self.ack_timeout_s * 1e3:g} ms (last seq {p.seq})"
                )
        return None

    def _on_ack(self, ack: Ack, now: float) -> None:
        with self._cond:
            if not any(p.seq == ack.seq for p in self._pending):
                self.acks_unknown += 1
                return
            while self._pending:
                p = self._pending.popleft()
                if p.seq == ack.seq:
                    self.ack_latency_s.append(now - p.t_sent)
                    break
                self.acks_missed += 1  # superseded: its line was lost on the way
            self.acks += 1
            self._consecutive_missed = 0

    def _on_error(self, err: ErrorReport) -> None:
        self.errors[err.code] = self.errors.get(err.code, 0) + 1
        if not self.connected:
            return
        where = f"{self.what} {self.port}"
        code = err.code
        if code in (ErrorCode.CHECKSUM, ErrorCode.SYNTAX):
            return  # a host line was corrupted on the way; the next SET supersedes it
        if code == ErrorCode.UNKNOWN_TYPE:
            if self.errors[code] >= MAX_UNKNOWN_TYPE_ERRORS:
                self.latch.trip(f"{where} rejected {self.errors[code]} host lines as unknown type: protocol mismatch")
            return
        if code in (ErrorCode.FIELD_COUNT, ErrorCode.RANGE):
            self.latch.trip(f"{where} rejected a host line (ERR {code}, {err.text}): "
                            "host/board channel mismatch or host bug")
        elif code == ErrorCode.WATCHDOG:
            self.latch.trip(f"{where}: board watchdog fired (no valid host line for 250 ms), the board vented itself")
        elif code == ErrorCode.TRIPPED:
            self.latch.trip(f"{where} is TRIPPED and refused a SET (it had vented itself)")
        else:
            self.latch.trip(f"{where} reports a fault: {err.text} (ERR {code}); the board vented itself")

    # ------------------------------------------------------------------ report

    def stats(self) -> dict[str, object]:
        lat = sorted(self.ack_latency_s)
        pct = (lambda q: lat[min(len(lat) - 1, int(q * len(lat)))] if lat else None)  # noqa: E731
        return {
            "port": self.port,
            "samples": self.n_samples,
            "lost_samples": self.lost_samples,
            "repeated_seq": self.repeated_seq,
            "future_samples": self.future_samples,
            "bytes_rx": self.bytes_rx,
            "lines_tx": self.lines_tx,
            "rejected": self.reject_stats(),
            "acks": self.acks,
            "acks_missed": self.acks_missed,
            "acks_unknown": self.acks_unknown,
            "ack_latency_p50_s": pct(0.5),
            "ack_latency_p99_s": pct(0.99),
            "errors": dict(self.errors),
            "board_state": self.board_state,
        }
