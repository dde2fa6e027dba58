"""The real board firmware (firmware/ocm_board) in simavr, against docs/protocol.md.

The binary is the one `make firmware` builds for an Arduino Uno; the harness
(firmware/sim/ocm_sim.c) runs it, bridges its UART to a pseudo-terminal and reports, in
AVR clock cycles, when each host line reached the AVR and when the PWM outputs changed.
Every duration asserted here is measured on that simulated clock, so a loaded machine
(which slows the simulation) cannot make a test pass or fail; wall time only bounds a
hang. Marker `firmware`: `make test-firmware` runs these (`make test` deselects them);
without the toolchain they fail in the build fixture.
"""

from __future__ import annotations

import math
import random
import subprocess
import sys
import time
from pathlib import Path

import pytest

import serial
from ocm.errors import DataError
from ocm.hardware.board import BoardDriver
from ocm.hardware.protocol import (
    REJECT_ERROR_CODE,
    WATCHDOG_S,
    Ack,
    BoardLineParser,
    ErrorReport,
    Heartbeat,
    Hello,
    HostLineParser,
    SensorSample,
    checksum,
    encode_hello_request,
    encode_ping,
    encode_set_pressures,
    encode_vent,
)
from ocm.hardware.safety import SafetyLatch

FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"
sys.path.insert(0, str(FIRMWARE / "sim"))
import fwsim  # noqa: E402

pytestmark = pytest.mark.firmware

#: docs/protocol.md section 7: outputs change within 1 ms of a SET / VENT terminator or a trip.
APPLY_S = 1e-3
#: board -> (flash for the sketch under the bootloader, SRAM (boards.txt), PWM TOP of
#: the sketch's command outputs: 8-bit analogWrite on the Uno, 14-bit timer 4 on the Mega)
LIMITS = {"uno": (32256, 2048, 255), "mega": (253952, 8192, 16383)}
#: SRAM kept free for the stack: the deepest call chain (loop with a SENS under
#: construction -> service -> an ERR/HB reply -> digit formatting -> Serial.write, plus an
#: interrupt frame) needs ~0.58 kB by avr-gcc -fstack-usage (153 + 185 + 136 + 44 bytes of
#: frames, ~60 for the rest and return addresses).
STACK_RESERVE = 700


@pytest.fixture(scope="module")
def built():
    """firmware/build, built now: a missing toolchain fails here (never a skip)."""
    return fwsim.build()


class Board:
    """A simulated board (``uno`` or ``mega``) and a host port on its pseudo-terminal."""

    def __init__(self, name: str) -> None:
        elf, mcu = fwsim.BOARDS[name]
        self.name, self.top = name, LIMITS[name][2]
        self.sim = fwsim.FirmwareSim(elf, mcu=mcu)
        self.port = serial.Serial(self.sim.path, 115200, timeout=0)
        self.sim.wait_boot()

    def send(self, line: bytes) -> fwsim.Event:
        """Write one host line; return its RX event (the terminator reached the AVR)."""
        m = self.sim.mark()
        self.port.write(line)
        text = line.rstrip(b"\n").decode("ascii", "backslashreplace")
        return self.sim.wait_for(lambda e: e.kind == "RX" and e.text == text, after=m, what=f"RX of {text}")

    def reply(self, after: int, kind=None, what: str = "a reply") -> tuple[fwsim.Event, object]:
        """The first board message (parsed) after event index ``after``, optionally of a type."""
        parser = BoardLineParser(3, 3)

        def match(e):
            if e.kind != "TX":
                return False
            msgs = parser.feed(e.text.encode() + b"\n")
            return bool(msgs) and not isinstance(msgs[0], SensorSample) and (kind is None or isinstance(msgs[0], kind))

        ev = self.sim.wait_for(match, after=after, what=what)
        return ev, BoardLineParser(3, 3).feed(ev.text.encode() + b"\n")[0]

    def close(self) -> None:
        self.port.close()
        self.sim.close()


@pytest.fixture(params=["uno", "mega"])
def board(built, request):
    b = Board(request.param)
    yield b
    b.close()


def expected_out_mV(cmd_mV: float, top: int = 255) -> tuple[float, float]:
    """(value, tolerance) of one regulator command: the nearest step of a phase-correct
    PWM with TOP ``top`` (duty = OCR / TOP) times 10 V full scale; the harness reports
    1 uV."""
    ocr = math.floor(cmd_mV * top / 10000 + 0.5)
    return ocr / top * 10000, 1.1e-3


def outputs_are(values, cmd_mV, top: int = 255) -> bool:
    return all(abs(v - e) <= tol for v, (e, tol) in zip(values, (expected_out_mV(c, top) for c in cmd_mV)))


# --------------------------------------------------------------------------- build


@pytest.mark.parametrize("name", ["uno", "mega"])
def test_binary_fits_the_board(built, name):
    flash_max, sram, _ = LIMITS[name]
    out = subprocess.run(["avr-size", "-A", str(fwsim.BOARDS[name][0])], capture_output=True, text=True, check=True).stdout
    size = {f[0]: int(f[1]) for f in (line.split() for line in out.splitlines()) if len(f) >= 2 and f[0].startswith(".") and f[1].isdigit()}
    flash = size[".text"] + size[".data"]
    ram = size[".data"] + size[".bss"]
    print(f"{name}: flash {flash} B of {flash_max}, static RAM {ram} B of {sram}")
    assert flash <= flash_max
    assert ram + STACK_RESERVE <= sram


# --------------------------------------------------------------------------- stream


def test_hello_sens_rate_and_adc_inputs(board):
    sim = board.sim
    inputs = {3: 1234.0, 4: 2500.0, 5: 812.0, 0: 1002.0, 1: 3000.0, 2: 5000.0}  # Hall A3..A5, monitor A0..A2
    for ch, mv in inputs.items():
        sim.set_input_mV(ch, mv)
    m = sim.mark()
    rx = board.send(encode_hello_request())
    _, hello = board.reply(m, Hello, "HELLO reply")
    assert hello == Hello("OCM/1", 3, 3)
    m = sim.mark()
    parser = BoardLineParser(3, 3)
    samples = []
    while len(samples) < 21:
        ev = sim.wait_for(lambda e: e.kind == "TX" and e.text.startswith("$SENS"), after=m, what="SENS")
        m = sim.events.index(ev) + 1
        if ev.cycle > rx.cycle:
            samples.append((ev.cycle, parser.feed(ev.text.encode() + b"\n")[0]))
    # the datasheet ADC (code = floor(V 1024 / 5 V)) and the middle of its step, 1 mV wire units
    step = 5000 / 1024
    for _, s in samples[1:]:
        for v, ch in zip(s.hall_V + s.monitor_V, fwsim.HALL_ADC + fwsim.MONITOR_ADC):
            assert abs(1e3 * v - min(inputs[ch], 5000 - step / 2)) <= step / 2 + 1.0
    seqs = [s.seq for _, s in samples]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # 100 Hz on the board clock, and the board clock runs at the AVR's (micros() on timer 0)
    t = [s.board_time_s for _, s in samples]
    assert (t[-1] - t[0]) / (len(t) - 1) == pytest.approx(0.010, abs=20e-6)
    assert max(abs(b - a - 0.010) for a, b in zip(t, t[1:])) < 0.5e-3
    cyc = [c for c, _ in samples]
    assert t[-1] - t[0] == pytest.approx(sim.seconds(cyc[-1] - cyc[0]), abs=0.5e-3)


# --------------------------------------------------------------------------- SET, VENT


def test_set_drives_the_pwm_within_1ms_and_acks(board):
    sim = board.sim
    board.send(encode_hello_request())
    for seq, cmd in ((1, (5000, 2500, 0)), (2, (10000, 39, 7777))):
        m = sim.mark()
        rx = board.send(encode_set_pressures(seq, [c / 1e3 for c in cmd]))
        out = sim.wait_for(lambda e: e.kind == "OUT" and outputs_are(e.values, cmd, board.top),
                           after=m, what=f"outputs {cmd}")
        ack_ev, ack = board.reply(m, Ack, "ACK")
        assert ack == Ack(seq)
        assert 0 <= out.cycle - rx.cycle <= APPLY_S * sim.f_cpu
        assert ack_ev.cycle > out.cycle


def test_vent_latency_over_the_sample_cycle(board):
    """40 VENTs at random phases of the 10 ms sample cycle, some while a SENS is being
    sampled (the ~1.8 ms the loop spends converting): every one reaches the outputs
    within 1 ms of its terminator, on the AVR clock."""
    sim = board.sim
    rng = random.Random(7)
    board.send(encode_hello_request())
    latencies, vents = [], []
    for seq in range(1, 41):
        m = sim.mark()
        board.send(encode_set_pressures(seq, [4.0, 6.0, 8.0]))
        board.reply(m, Ack, "ACK")
        time.sleep(rng.uniform(0.0, 0.012))
        m = sim.mark()
        rx = board.send(encode_vent())
        out = sim.wait_for(lambda e: e.kind == "OUT" and e.values == (0.0, 0.0, 0.0), after=m, what="outputs at 0 V")
        _, hb = board.reply(m, Heartbeat, "HB after VENT")
        assert hb.state == "VENTED"
        latencies.append(sim.seconds(out.cycle - rx.cycle))
        vents.append(sim.seconds(rx.cycle))
    sim.wait_cycles(sim.f_cpu // 50)  # the SENS lines sampled before the last VENT
    stamps = [BoardLineParser(3, 3).feed(e.text.encode() + b"\n")[0].board_time_s for e in sim.since(0, "TX")
              if e.text.startswith("$SENS")]
    phases = [t - max(s for s in stamps if s <= t) for t in vents]
    in_sample = [lat for lat, p in zip(latencies, phases) if p < 1.8e-3]
    print(f"VENT latency max {1e6 * max(latencies):.0f} us, mean {1e6 * sum(latencies) / len(latencies):.0f} us; "
          f"{len(in_sample)} VENTs during a sample, max {1e6 * max(in_sample, default=0):.0f} us")
    assert max(latencies) <= APPLY_S
    assert min(latencies) > 0
    assert in_sample  # the sampling window was hit


# --------------------------------------------------------------------------- watchdog


def test_watchdog_vents_250ms_after_the_last_valid_line_and_trips(board):
    """Armed, then only lines with a wrong CRC (each answered ERR,1, none feeding the
    watchdog): outputs at 0 V 250 ms (+ at most 1 ms) after the last valid terminator,
    ERR,6 and HB TRIPPED; SET refused with ERR,7 until HELLO."""
    sim = board.sim
    board.send(encode_hello_request())
    m = sim.mark()
    rx_set = board.send(encode_set_pressures(1, [5.0, 5.0, 5.0]))
    bad = b"$PING*00\n"  # the CRC of PING is 1F
    crc_errors = 0
    while True:
        n = sim.mark()
        rx_bad = board.send(bad)
        sim.wait_for(lambda e: e.kind == "TX" and e.text.startswith("$ERR,1,checksum*"), after=n, what="ERR,1")
        crc_errors += 1 if rx_bad.cycle > rx_set.cycle else 0
        trip = [e for e in sim.since(m, "OUT") if e.values == (0.0, 0.0, 0.0)]
        if trip:
            crc_errors -= 1 if rx_bad.cycle > trip[0].cycle else 0
            break
        time.sleep(0.02)
    silence = sim.seconds(trip[0].cycle - rx_set.cycle)
    print(f"tripped {1e3 * silence:.3f} ms after the last valid line; {crc_errors} bad-CRC lines in between")
    assert WATCHDOG_S < silence <= WATCHDOG_S + APPLY_S
    assert crc_errors >= 3
    hb = sim.wait_for(lambda e: e.kind == "TX" and e.text.startswith("$HB,") and "TRIPPED" in e.text, after=m,
                      what="HB TRIPPED")
    tx = [e.text for e in sim.since(m, "TX") if e.cycle <= hb.cycle and not e.text.startswith("$SENS")]
    assert tx[-2:] == ["$ERR,6,watchdog*D9", hb.text]
    # SET refused and not applied while TRIPPED
    n = sim.mark()
    board.send(encode_set_pressures(2, [5.0, 5.0, 5.0]))
    _, err = board.reply(n, ErrorReport, "ERR,7")
    assert err == ErrorReport(7, "tripped")
    assert len([e for e in sim.since(n, "TX") if e.text.startswith("$ERR")]) == 1
    board.send(encode_ping())
    assert sim.outputs_mV() == (0.0, 0.0, 0.0)
    # HELLO re-arms: the next SET applies
    n = sim.mark()
    board.send(encode_hello_request())
    board.reply(n, Hello, "HELLO reply")
    n = sim.mark()
    board.send(encode_set_pressures(3, [5.0, 5.0, 5.0]))
    _, ack = board.reply(n, Ack, "ACK after HELLO")
    assert ack == Ack(3)
    assert outputs_are(sim.outputs_mV(), (5000,) * 3, board.top)


# --------------------------------------------------------------------------- rejections


def _fuzz_lines(rng: random.Random, n: int) -> list[bytes]:
    """Valid-looking host lines with one byte changed, dropped or inserted."""
    base = [encode_ping(), encode_vent(), encode_hello_request(), encode_set_pressures(9, [1.0, 2.0, 3.0]),
            b"$SET,1,10001,0,0*" + b"%02X\n" % checksum(b"SET,1,10001,0,0"),
            b"$SET,70000,0,0,0*" + b"%02X\n" % checksum(b"SET,70000,0,0,0"),
            b"$SET,1,-5,0,0*" + b"%02X\n" % checksum(b"SET,1,-5,0,0"),
            b"$SET,1,1.5,0,0*" + b"%02X\n" % checksum(b"SET,1,1.5,0,0"),
            b"$SET,1,0,0*" + b"%02X\n" % checksum(b"SET,1,0,0"),
            b"$PING,1*" + b"%02X\n" % checksum(b"PING,1"),
            b"$NOPE*" + b"%02X\n" % checksum(b"NOPE"),
            b"$ping*" + b"%02X\n" % checksum(b"ping"),
            b"$PING*1f\n", b"PING*1F\n", b"$PING\n", b"$PING*1F$\n", b"$" + b"A" * 140 + b"*00\n",
            b"$PI\x01NG*1F\n", b"$PING*1F \n", b"$SET,,0,0,0*" + b"%02X\n" % checksum(b"SET,,0,0,0")]
    lines = list(base)
    alphabet = b"$*,-0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ\x7f\x80"
    while len(lines) < n:
        line = bytearray(rng.choice(base[:4]).rstrip(b"\n"))
        i = rng.randrange(len(line))
        op = rng.randrange(3)
        if op == 0:
            line[i] = rng.choice(alphabet)
        elif op == 1:
            del line[i]
        else:
            line.insert(i, rng.choice(alphabet))
        lines.append(bytes(line) + b"\n")
    return lines


def test_rejections_answer_the_code_the_protocol_parser_gives(board):
    """Every rejected host line gets exactly the ERR code that ocm.hardware.protocol
    (an independent implementation of docs/protocol.md section 8) assigns; valid lines
    get their normal reply. Includes CRC failures of every kind of corruption."""
    sim = board.sim
    m = sim.mark()
    board.send(encode_hello_request())
    board.reply(m, Hello, "HELLO reply")
    reasons: list[str] = []
    host = HostLineParser(3, on_reject=reasons.append)
    checked = {}
    for line in _fuzz_lines(random.Random(3), 120):
        reasons.clear()
        msgs = host.feed(line)
        if msgs and type(msgs[0]).__name__ == "SetPressures":
            continue  # a valid SET would arm the board; covered above
        m = sim.mark()
        board.port.write(line)
        ev, reply = board.reply(m, what=f"a reply to {line!r}")
        if reasons:
            assert isinstance(reply, ErrorReport), (line, reply)
            assert reply.code == REJECT_ERROR_CODE[reasons[0]], (line, reasons[0], reply)
            checked[reasons[0]] = checked.get(reasons[0], 0) + 1
        else:
            assert isinstance(reply, (Hello, Heartbeat)), (line, reply)
    print("rejections checked:", checked)
    assert {"checksum", "framing", "unknown_type", "field_count", "non_numeric", "range", "overlong", "non_ascii"} <= set(checked)
    assert sim.outputs_mV() == (0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- host driver


def _driver(path: str) -> BoardDriver:
    return BoardDriver(path, 115200, 3, 3, SafetyLatch())


def test_host_refuses_a_board_speaking_another_version(built):
    """The same sketch built as OCM/2: the host's handshake raises DataError naming the
    version, and not one SET reaches the board."""
    sim = fwsim.FirmwareSim(fwsim.ELF_OCM2)
    drv = _driver(sim.path)
    try:
        drv.open()
        with pytest.raises(DataError, match="OCM/2"):
            drv.handshake(timeout_s=20.0)
        sim.wait_cycles(sim.f_cpu // 10)
        rx = [e.text for e in sim.events if e.kind == "RX"]
        assert rx and all(t == "$HELLO*35" for t in rx)
    finally:
        drv.close()
        sim.close()


def test_host_driver_holds_the_real_board_armed(built):
    """The host driver against the real firmware: handshake, SETs, keep-alive PINGs over
    1 s of simulated time without a trip; the board's outputs follow; VENT vents."""
    sim = fwsim.FirmwareSim(fwsim.ELF)
    drv = _driver(sim.path)
    try:
        drv.open()
        assert drv.handshake(timeout_s=20.0) == Hello("OCM/1", 3, 3)
        m = sim.mark()
        drv.send_set([2.0, 4.0, 6.0])
        sim.wait_for(lambda e: e.kind == "OUT" and outputs_are(e.values, (2000, 4000, 6000)),
                     after=m, what="outputs of the SET")
        start = sim.cycle
        while sim.cycle - start < sim.f_cpu:  # 1 s simulated; no supervisor thread here: keep-alive by hand
            drv.keepalive(time.monotonic())
            time.sleep(0.02)
        assert not [e for e in sim.since(m, "TX") if "watchdog" in e.text]
        assert not drv.latch.tripped, drv.latch.message
        assert drv.n_samples >= 90
        # the board acknowledged the SET (whether the driver saw the ACK within its 50 ms of
        # wall time depends on the machine's load, not on the firmware)
        assert [e.text for e in sim.since(m, "TX") if e.text.startswith("$ACK")] == ["$ACK,1*A4"]
        m = sim.mark()
        drv.vent()
        sim.wait_for(lambda e: e.kind == "OUT" and e.values == (0.0, 0.0, 0.0), after=m, what="vented outputs")
    finally:
        drv.close()
        sim.close()
