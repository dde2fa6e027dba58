"""The host's safety logic on an injected clock: deterministic, exact trip times.

Every time limit of the serial rig is judged on times passed in (``check(now)``,
``_handle(message, now)``, ``tick(now)``) or read from an injected ``clock``; these tests
feed simulated times, so their verdict cannot depend on how the scheduler runs the test.
Dyadic times (multiples of 2**-8 s) keep every difference exact in binary floating point:
"more than the limit" is tested at the limit itself (no trip) and one ulp after it
(trip). The real-time behaviour through pseudo-terminals is in test_rig_safety.py, the
reaction-time figures in benchmarks/reaction.py.
"""

from __future__ import annotations

import math

from ocm.hardware.board import BoardDriver, _Pending
from ocm.hardware.device_logic import BoardLogic
from ocm.hardware.imu import ImuDriver
from ocm.hardware.protocol import Ack, BoardLineParser, ErrorReport, SensorSample, encode_ping, encode_set_pressures
from ocm.hardware.safety import SafetyLatch, Supervisor

H = 2.0**-8  # one simulated supervisor period, s
LIMIT = 64 * H  # 0.25 s, the default silence limits
AFTER = math.nextafter(1.0 + LIMIT, 2.0)  # the first representable time past 1.0 s + LIMIT


class FakeClock:
    """A clock the test sets by hand (s)."""

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class FakePort:
    """Stands in for a pyserial port: records what the driver writes."""

    def __init__(self) -> None:
        self.lines: list[bytes] = []

    def write(self, line: bytes) -> int:
        self.lines.append(line)
        return len(line)


def sample(k: int, board_t: float) -> SensorSample:
    return SensorSample(board_t, k, (2.5,) * 3, (1.0,) * 3)


def board(clock=None, **kw) -> tuple[BoardDriver, SafetyLatch]:
    latch = SafetyLatch()
    d = BoardDriver("/dev/emulated", 115200, 3, 3, latch, clock=clock or FakeClock(), **kw)
    d.connected = True
    return d, latch


# --------------------------------------------------------------------------- board silence


def test_board_silence_is_judged_exactly_at_its_limit():
    d, _ = board(silence_s=LIMIT)
    d._handle(sample(0, 0.0), 1.0)  # last valid sample received at host 1.0 s
    assert d.check(1.0 + LIMIT) is None  # exactly the limit: not yet
    reason = d.check(AFTER)
    assert reason == "board /dev/emulated: no valid sensor sample for 0.250 s (limit 0.25 s) after 1 samples"


def test_supervisor_trips_on_the_first_tick_past_the_silence_limit():
    """The supervisor thread reads only its injected clock: tick n sees 1.0 + n H. The
    sample at 1.0 s is 64 ticks old at tick 64 (not more than the limit) and the latch
    trips at tick 65, 1.25390625 s, and never runs a check after that."""
    d, latch = board(silence_s=LIMIT)
    d._handle(sample(0, 0.0), 1.0)
    times = iter(1.0 + n * H for n in range(10_000))
    seen: list[float] = []

    def check(now: float) -> str | None:
        seen.append(now)
        return d.check(now)

    sup = Supervisor(latch, [check], period_s=1e-4, clock=lambda: next(times))
    sup.start()
    assert latch.wait(30.0)
    sup.stop()
    assert seen == [1.0 + n * H for n in range(1, 66)]
    assert seen[-1] == 1.25390625
    assert latch.message == "board /dev/emulated: no valid sensor sample for 0.254 s (limit 0.25 s) after 1 samples"


def test_a_check_that_raises_is_itself_a_fault_at_that_tick():
    latch = SafetyLatch()
    times = iter(1.0 + n * H for n in range(100))
    seen: list[float] = []

    def broken(now: float) -> str | None:
        seen.append(now)
        if now >= 1.0 + 3 * H:
            raise KeyError("x")
        return None

    sup = Supervisor(latch, [broken], period_s=1e-4, clock=lambda: next(times))
    sup.start()
    assert latch.wait(30.0)
    sup.stop()
    assert seen == [1.0 + H, 1.0 + 2 * H, 1.0 + 3 * H]
    assert latch.message == "safety supervisor failed: KeyError: 'x'"


# --------------------------------------------------------------------------- IMU silence


def test_imu_silence_is_judged_exactly_at_its_limit():
    latch = SafetyLatch()
    imu = ImuDriver("/dev/imu", latch, silence_s=LIMIT, clock=FakeClock(), what="imu[1]")
    imu.connected = True
    imu.last_t, imu.n_samples = 1.0, 7  # what the reader thread records for a valid line at 1.0 s
    assert imu.check(1.0 + LIMIT) is None
    assert imu.check(AFTER) == "imu[1] /dev/imu: no valid orientation for 0.250 s (limit 0.25 s) after 7 samples"


# --------------------------------------------------------------------------- keep-alive


def test_keepalive_pings_exactly_when_the_host_was_quiet_for_its_period():
    clock = FakeClock(1.0)
    d, _ = board(clock, keepalive_s=16 * H)  # 62.5 ms
    d._ser = FakePort()
    d.send_set([1.0, 1.0, 1.0])  # last line sent at 1.0 s
    d.keepalive(math.nextafter(1.0 + 16 * H, 0.0))
    assert len(d._ser.lines) == 1  # just before the period: no PING
    clock.t = 1.0 + 16 * H
    d.keepalive(clock.t)
    assert d._ser.lines[1:] == [encode_ping()] and d.last_tx_t == 1.0625
    d.keepalive(1.0625 + 15 * H)
    assert len(d._ser.lines) == 2  # the PING itself restarted the period


# --------------------------------------------------------------------------- ACK deadline


def test_ack_deadline_is_exact_on_the_board_clock():
    """Host time = board time + 1 s exactly. A SET sent at host 1.0 s with a 62.5 ms ACK
    deadline is not missed by a sample the board sent at the deadline itself, and is
    missed by the first sample sent after it; the third consecutive miss trips."""
    d, latch = board(ack_timeout_s=16 * H, max_missed_acks=3)
    for k in range(4):
        d._handle(sample(k, k * H), 1.0 + k * H)  # offset estimate: exactly 1 s
    d._pending.append(_Pending(1, 1.0))
    d._handle(sample(4, 16 * H), 1.0 + 16 * H)  # sent exactly at the deadline
    assert d.acks_missed == 0 and len(d._pending) == 1
    late = math.nextafter(16 * H, 1.0)
    d._handle(sample(5, late), 1.0 + 17 * H)  # sent one ulp after the deadline
    assert d.acks_missed == 1 and not d._pending and not latch.tripped
    d._handle(Ack(1), 1.0 + 17 * H)  # a late ACK for a SET already counted as missed
    assert d.acks_unknown == 1 and d.acks == 0
    for seq in (2, 3):
        d._pending.append(_Pending(seq, 1.0 + 17 * H))
    d._handle(sample(6, 33 * H), 1.0 + 33 * H)  # 1 s + 17 H + 16 H: exactly due, no miss
    assert d.acks_missed == 1 and not latch.tripped
    d._handle(sample(7, 34 * H), 1.0 + 34 * H)
    assert d.acks_missed == 3 and latch.tripped
    assert latch.message == "board /dev/emulated: 3 consecutive SETs without ACK within 62.5 ms (last seq 3)"


# --------------------------------------------------------------------------- the board's own watchdog


def test_board_watchdog_trips_exactly_after_250_ms_of_host_silence():
    """The emulated firmware's watchdog (BoardLogic, clock passed in): armed by a SET at
    1.0 s, still armed at 1.25 s, TRIPPED (outputs 0 V, ERR 6) one ulp later."""
    applied: list = []
    logic = BoardLogic(3, 3, applied.append, t0=0.0)
    parse = BoardLineParser(3, 3)
    logic.feed(encode_set_pressures(1, [4.0, 4.0, 4.0]), 1.0)
    assert logic.tick(1.0 + LIMIT) == b"" and logic.state == "ARMED"
    out = parse.feed(logic.tick(AFTER))
    assert out[0] == ErrorReport(6, "watchdog") and out[1].state == "TRIPPED"
    assert out[1].board_time_s == round(AFTER, 6) and list(applied[-1]) == [0.0, 0.0, 0.0]
