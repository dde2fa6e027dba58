"""pyserial driver of an E2BOX EBIMU-9DOFV5 IMU (ASCII output, docs/protocol.md §11).

A daemon reader thread feeds :class:`ocm.hardware.ebimu.EbimuParser` (bad lines are
counted, never raised) and keeps the latest orientation. The IMU has no handshake:
after optionally sending its configuration commands (``<soc1>`` ASCII output, then
``<sof1>`` Euler or ``<sof2>`` quaternion) the driver waits for the first valid line
and names the port and baud if none comes. Losing the port or the stream trips the
shared :class:`ocm.hardware.safety.SafetyLatch`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from ocm.errors import DataError
from ocm.hardware.board import PORT_ERRORS, open_port, port_error_text
from ocm.hardware.ebimu import EBIMU_BAUD, EbimuParser, ImuSample, ebimu_command
from ocm.hardware.safety import RejectRateMonitor, SafetyLatch

#: Reasons that are not link damage: command replies (``<ok>``) are expected.
_BENIGN = ("reply",)


class ImuDriver:
    """One EBIMU on one serial port; ``latest`` is the newest :class:`ImuSample`."""

    def __init__(
        self,
        port: str,
        latch: SafetyLatch,
        *,
        baud: int = EBIMU_BAUD,
        mode: str = "quaternion",
        n_fields: int | None = None,
        configure: bool = True,
        silence_s: float = 0.25,
        reject_monitor: RejectRateMonitor | None = None,
        on_sample: Callable[[ImuSample], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        what: str = "imu[1]",
        write_timeout_s: float = 0.1,
    ) -> None:
        self.port = port
        self.baud = baud
        self.mode = mode
        self.configure = configure
        self.latch = latch
        self.silence_s = silence_s
        self.rejects = reject_monitor or RejectRateMonitor()
        self.on_sample = on_sample
        self.clock = clock
        self.what = what
        self.write_timeout_s = write_timeout_s
        self.parser = EbimuParser(mode, n_fields)
        self._ser = None
        self._reader: threading.Thread | None = None
        self._stopping = False
        self._first = threading.Event()
        self.connected = False
        self.port_error: str | None = None
        self.latest: ImuSample | None = None
        self.last_t: float | None = None
        self.n_samples = 0
        self.bytes_rx = 0

    def open(self) -> None:
        """Open the port, start the reader, send the configuration commands."""
        self._ser = open_port(self.port, self.baud, self.what, self.write_timeout_s)
        self._reader = threading.Thread(target=self._read_loop, name="ocm-imu-rx", daemon=True)
        self._reader.start()
        if self.configure:
            try:
                for command in (ebimu_command("ascii"), ebimu_command(self.mode)):
                    self._ser.write(command)
            except PORT_ERRORS as exc:
                raise DataError(f"{self.what} {self.port}: writing the configuration failed ({exc})") from None

    def wait_first(self, timeout_s: float = 2.0) -> ImuSample:
        """Block until the first valid line, else DataError naming port, baud and what came."""
        if not self._first.wait(timeout_s) or self.latest is None:
            if self.port_error is not None:
                raise DataError(f"{self.what} {self.port}: lost while waiting for data ({self.port_error})")
            raise DataError(self._no_data_message(timeout_s))
        self.rejects = RejectRateMonitor(
            self.rejects.max_fraction, self.rejects.window_s, self.rejects.min_lines
        )
        self.connected = True
        return self.latest

    def _no_data_message(self, timeout_s: float) -> str:
        rejected = {k: v for k, v in self.parser.stats.items() if v}
        head = f"{self.what} {self.port}: no valid EBIMU line within {timeout_s:g} s at {self.baud} baud"
        if self.bytes_rx == 0:
            return f"{head}; nothing was received: check power, the port ({self.what}.port) and the cable"
        if rejected.keys() <= {"non_ascii", "framing", "overlong", "empty", "reply"} or "non_ascii" in rejected:
            return (
                f"{head}; {self.bytes_rx} bytes arrived but no valid line (rejected: {rejected}): "
                f"the baud rate is probably wrong ({self.what}.baud = {self.baud}, EBIMU default 115200) "
                f"or the IMU sends binary output (send <soc1>)"
            )
        return (
            f"{head}; lines arrived but none fits mode {self.mode!r} with {self.parser.n_fields} "
            f"fields (rejected: {rejected}): check {self.what}.mode and {self.what}.n_fields "
            f"against the IMU's output settings (<sof1>/<sof2>, enabled extra fields)"
        )

    def close(self) -> None:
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

    def check(self, now: float) -> str | None:
        """Supervisor check: IMU silence and a degraded link."""
        if not self.connected:
            return None
        if self.last_t is not None and now - self.last_t > self.silence_s:
            return (
                f"{self.what} {self.port}: no valid orientation for {now - self.last_t:.3f} s "
                f"(limit {self.silence_s:g} s) after {self.n_samples} samples"
            )
        if self.rejects.degraded(now):
            frac, total = self.rejects.fraction(now)
            return (
                f"{self.what} {self.port}: link degraded, {frac:.0%} of the last {total} lines rejected "
                f"(limit {self.rejects.max_fraction:.0%}; rejected so far: {self.reject_stats()})"
            )
        return None

    def reject_stats(self) -> dict[str, int]:
        return {k: v for k, v in self.parser.stats.items() if v}

    def _read_loop(self) -> None:
        ser = self._ser
        while not self._stopping:
            try:
                data = ser.read(ser.in_waiting or 1)
            except PORT_ERRORS as exc:
                if not self._stopping:
                    self.port_error = port_error_text(exc)
                    if self.connected:
                        self.latch.trip(
                            f"{self.what} {self.port} disappeared ({self.port_error}) after {self.n_samples} samples"
                        )
                return
            if not data:
                continue
            now = self.clock()
            self.bytes_rx += len(data)
            stats = self.parser.stats
            ok0 = self.parser.n_ok
            bad0 = sum(v for k, v in stats.items() if k not in _BENIGN)
            try:
                samples = self.parser.feed(data, host_time_s=now)
                if samples:
                    self.latest = samples[-1]
                    self.last_t = now
                    self.n_samples += len(samples)
                    if self.on_sample is not None:
                        self.on_sample(samples[-1])
                    self._first.set()
            except Exception as exc:
                self.latch.trip(f"{self.what} {self.port}: reader failed: {type(exc).__name__}: {exc}")
                return
            bad = sum(v for k, v in stats.items() if k not in _BENIGN) - bad0
            self.rejects.record(now, self.parser.n_ok - ok0, bad)

    def stats(self) -> dict[str, object]:
        return {
            "port": self.port,
            "samples": self.n_samples,
            "bytes_rx": self.bytes_rx,
            "rejected": self.reject_stats(),
        }
