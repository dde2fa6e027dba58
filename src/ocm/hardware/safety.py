"""Host-side safety for a serial rig: a fault latch, a supervisor thread, vent-on-exit.

The rig has three lines of defence (docs/hardware.md, "Safety design"):

1. the controller's own limits;
2. the driver (:class:`ocm.hardware.rig.SerialRig`) clamps and rate-limits every
   command again with :class:`ocm.plant.Limiter`, and this module's
   :class:`Supervisor` vents and latches a fault when sensor data stop, the link
   degrades or a device disappears;
3. the board's own 250 ms watchdog vents if the host goes quiet (process killed,
   cable pulled), whatever the host does.

A latched fault is final for the session: every later plant call raises
:class:`SafetyError` with the first fault's message; re-arming needs a new rig
(a new handshake), never an automatic retry.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator

from ocm.errors import SafetyError


class SafetyLatch:
    """The first fault wins and stays. ``trip`` may be called from any thread.

    A trip is visible at once: :attr:`tripped` is True from the first instruction of
    :meth:`trip` on, before ``on_trip`` (set by the owner) runs, so that nothing a
    control thread sends can overtake the vent (a writer that tests :attr:`tripped`
    under its write lock, as :meth:`ocm.hardware.board.BoardDriver.send_set` does, is
    either written before ``on_trip``'s VENT or refused). ``on_trip`` is called once,
    in the tripping thread, and returns a short note on what it did (e.g. whether VENT
    reached the board); the note ends the fault message. :meth:`wait` and other
    threads' :meth:`check` wake when the message is complete.
    """

    def __init__(self, on_trip: Callable[[str], str] | None = None) -> None:
        self.on_trip = on_trip
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._message: str | None = None
        self._reason: str | None = None
        self._tripping = False
        self._owner: int | None = None
        self.trip_time: float | None = None

    @property
    def tripped(self) -> bool:
        """True from the moment a trip starts (also while ``on_trip`` is still venting)."""
        return self._tripping

    @property
    def message(self) -> str | None:
        """The fault message: the reason alone while ``on_trip`` runs, then with its note."""
        return self._message if self._event.is_set() else self._reason

    def trip(self, reason: str) -> bool:
        """Latch ``reason`` (True) unless a fault is already latched (False).

        If another thread is tripping at this moment, waits (up to 1 s) until its fault
        is latched, so that a following :meth:`check` raises it.
        """
        with self._lock:
            tripping = self._tripping
            if not tripping:
                self._reason = reason
                self._owner = threading.get_ident()
                self.trip_time = time.monotonic()
                self._tripping = True
        if tripping:
            if self._owner != threading.get_ident():
                self._event.wait(1.0)
            return False
        note = ""
        if self.on_trip is not None:
            try:
                note = self.on_trip(reason) or ""
            except Exception as exc:  # venting is best effort; the fault must still latch
                note = f"venting failed ({exc})"
        self._message = f"{reason}; {note}" if note else reason
        self._event.set()
        return True

    def check(self) -> None:
        """Raise the fault as SafetyError, if a trip started. Another thread's trip in
        progress is waited for (up to 1 s) so that the message says what ``on_trip`` did."""
        if not self._tripping:
            return
        if self._owner != threading.get_ident():
            self._event.wait(1.0)
        raise SafetyError(self.message)

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s, waking early (True) when a fault latches."""
        return self._event.wait(max(timeout, 0.0))


class RejectRateMonitor:
    """Fraction of rejected lines over a sliding time window (docs/protocol.md §8).

    ``record(t, n_ok, n_bad)`` adds the lines of one received chunk; ``degraded(t)``
    is True when, over the last ``window_s``, at least ``min_lines`` lines arrived and
    more than ``max_fraction`` of them were rejected. The minimum keeps one bad line
    among the first few from counting as a degraded link.
    """

    def __init__(self, max_fraction: float = 0.1, window_s: float = 1.0, min_lines: int = 20) -> None:
        self.max_fraction = max_fraction
        self.window_s = window_s
        self.min_lines = min_lines
        self._events: deque[tuple[float, int, int]] = deque()
        self._ok = 0
        self._bad = 0
        self._lock = threading.Lock()

    def record(self, t: float, n_ok: int, n_bad: int) -> None:
        if n_ok == 0 and n_bad == 0:
            return
        with self._lock:
            self._events.append((t, n_ok, n_bad))
            self._ok += n_ok
            self._bad += n_bad
            self._expire(t)

    def _expire(self, t: float) -> None:
        while self._events and self._events[0][0] < t - self.window_s:
            _, ok, bad = self._events.popleft()
            self._ok -= ok
            self._bad -= bad

    def fraction(self, t: float) -> tuple[float, int]:
        """(rejected fraction, lines) over the window ending at ``t``."""
        with self._lock:
            self._expire(t)
            total = self._ok + self._bad
            return (self._bad / total if total else 0.0), total

    def degraded(self, t: float) -> bool:
        frac, total = self.fraction(t)
        return total >= self.min_lines and frac > self.max_fraction


class Supervisor:
    """A daemon thread that runs ``checks`` every ``period_s`` and trips the latch.

    Each check is a callable ``check(now) -> str | None`` returning a fault reason or
    None; ``tasks`` are callables ``task(now)`` run on the same tick (e.g. the
    keep-alive ``PING``). An exception inside a check or task is itself a fault: a
    broken supervisor must not leave the plant pressurised unsupervised.
    """

    def __init__(
        self,
        latch: SafetyLatch,
        checks: list[Callable[[float], str | None]],
        tasks: list[Callable[[float], None]] | None = None,
        period_s: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.latch = latch
        self.checks = list(checks)
        self.tasks = list(tasks or [])
        self.period_s = period_s
        self.clock = clock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="ocm-safety", daemon=True)
        self.ticks = 0
        self.max_tick_gap_s = 0.0

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    def _run(self) -> None:
        last = self.clock()
        while not self._stop.wait(self.period_s):
            now = self.clock()
            self.max_tick_gap_s = max(self.max_tick_gap_s, now - last)
            last = now
            self.ticks += 1
            if self.latch.tripped:
                return
            try:
                for check in self.checks:
                    reason = check(now)
                    if reason:
                        self.latch.trip(reason)
                        return
                for task in self.tasks:
                    task(now)
            except Exception as exc:
                self.latch.trip(f"safety supervisor failed: {type(exc).__name__}: {exc}")
                return


@contextlib.contextmanager
def vent_on_exit(plant) -> Iterator[object]:
    """``with vent_on_exit(plant):`` -- whatever ends the block (normal end, exception,
    Ctrl-C, SIGTERM via :func:`sigterm_raises`), the plant is vented and closed.

    Exceptions propagate unchanged after venting; a failure to vent is reported as a
    note on the exception, never hides it.
    """
    try:
        yield plant
    except BaseException as exc:
        try:
            plant.close()
        except Exception as close_exc:  # report, but keep the original exception
            exc.add_note(f"closing the plant failed: {close_exc}")
        raise
    else:
        plant.close()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread so that ``finally`` / ``with`` blocks vent."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block SIGTERM raises :class:`Terminated` (a KeyboardInterrupt) in the
    main thread instead of killing the process without cleanup. No-op off the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):  # noqa: ARG001
        raise Terminated("terminated by SIGTERM")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
