"""Fault paths of the serial rig on an in-memory transport: what bytes leave the host once a
fault starts, where the first command ramps from, which sample the log keeps when one trips,
and what a full disk does to the log and the message."""

from __future__ import annotations

import errno
import sys
import threading
import time

import numpy as np
import pytest

from ocm.errors import SafetyError
from ocm.hardware import board as board_module
from ocm.hardware.protocol import encode_ack, encode_hello, encode_sensor_sample
from ocm.hardware.rig import SerialRig, load_rig


class FakePort:
    """A serial port in memory: records every byte the host writes, answers ``HELLO`` and
    ``SET`` like a board (``ack=False``: no ACKs), and lets the test push board lines."""

    instances: list[FakePort] = []

    stream = False  # True: a SENS after the HELLO reply and after each SET's ACK

    def __init__(self, *args, n_pressure=3, n_hall=3, ack=True, **kwargs):  # noqa: ARG002
        self.written = bytearray()
        self._rx = bytearray()
        self._cond = threading.Condition()
        self.n_pressure, self.n_hall, self.ack = n_pressure, n_hall, ack
        self._k = 0
        self._t0 = time.monotonic()
        self.closed = False
        FakePort.instances.append(self)

    # the pyserial surface the drivers use
    @property
    def in_waiting(self) -> int:
        return len(self._rx)

    def reset_input_buffer(self) -> None:
        with self._cond:
            self._rx.clear()

    def write(self, data: bytes) -> int:
        with self._cond:
            self.written += data
        if data.startswith(b"$HELLO"):
            self.push(encode_hello(self.n_pressure, self.n_hall))
        elif data.startswith(b"$SET") and self.ack:
            self.push(encode_ack(int(data.split(b",")[1])))
        else:
            return len(data)
        if self.stream:
            self._k += 1
            self.push(encode_sensor_sample(time.monotonic() - self._t0, self._k, (2.0,) * self.n_hall,
                                           (1.0,) * self.n_pressure))
        return len(data)

    def read(self, n: int = 1) -> bytes:
        with self._cond:
            if not self._rx and not self.closed:
                self._cond.wait(0.02)
            out = bytes(self._rx[:n])
            del self._rx[:n]
            return out

    def cancel_read(self) -> None:
        """As pyserial's: the read that waits returns at once (with what it has)."""
        with self._cond:
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()

    # test side
    def push(self, line: bytes) -> None:
        with self._cond:
            self._rx += line
            self._cond.notify_all()

    def lines(self) -> list[bytes]:
        with self._cond:
            return bytes(self.written).splitlines()


@pytest.fixture()
def fake_port(monkeypatch):
    FakePort.instances.clear()
    monkeypatch.setattr(FakePort, "stream", False)
    monkeypatch.setattr(board_module.serial, "Serial", FakePort)
    return FakePort


def rig_config(**limits):
    return load_rig({
        "board": {"port": "fake", "sample_rate_Hz": 100.0},
        "limits": {"max_Pa": 40e3, **limits},
        "safety": {"sensor_timeout_s": 5.0},
    })


def sens(k: int, monitor_V=(1.0, 1.0, 1.0), hall_V=(2.0, 2.0, 2.0)) -> bytes:
    return encode_sensor_sample(0.01 * k, k, hall_V, monitor_V)


# --------------------------------------------------------------------------- no SET after a trip


@pytest.fixture()
def fast_switching():
    """The interpreter switches threads every 50 us (instead of 5 ms) for the test."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(5e-5)
    yield
    sys.setswitchinterval(previous)


def test_no_set_leaves_the_host_once_a_trip_starts(fake_port, fast_switching):
    """A control thread sends as fast as it can while another thread trips the latch; over
    10^3 trips the bytes on the wire never hold a SET after the trip's VENT, and the fault
    handler (which exits the process in `ocm run`) runs with no SET after it either. The
    interpreter switches threads every 50 us instead of 5 ms: more interleavings per trip, and
    a thread's start is not kept waiting a whole switch interval by the sending one."""
    config = rig_config()
    late = []
    for trial in range(1000):
        marks: list[int] = []
        rig = SerialRig(config, on_fault=lambda message: (marks.append(len(port.written)), time.sleep(2e-4)))
        port = fake_port.instances[-1]
        stop = threading.Event()

        def control():
            while not stop.is_set():
                try:
                    rig.send_pressures(np.full(3, 20e3))
                except SafetyError:
                    return

        worker = threading.Thread(target=control)
        worker.start()
        while port.written.count(b"$SET") < 1 + trial % 7:
            time.sleep(0)
        rig._latch.trip("test trip")
        worker.join(2.0)
        stop.set()
        rig.close()
        lines = port.lines()
        vent = next(i for i, line in enumerate(lines) if line.startswith(b"$VENT"))
        after = [line for line in lines[vent:] if line.startswith(b"$SET")]
        after_mark = bytes(port.written[marks[0]:]).count(b"$SET")
        if after or after_mark:
            late.append((trial, len(after), after_mark))
    assert late == []


# --------------------------------------------------------------------------- limits start from the plant


def test_limiter_ramps_from_vented_up_to_min_pa():
    """From 0 Pa the output climbs to min_Pa by rate * dt per step (commands below min_Pa
    included), then stays in min_Pa..max_Pa."""
    from ocm.plant import Limiter, PressureLimits

    lim = Limiter(PressureLimits(min_Pa=5e3, max_Pa=20e3, rate_Pa_per_s=1e5), 2, t0=0.0)
    out = np.array([lim([0.0, 20e3], 0.01 * (k + 1)) for k in range(12)])
    np.testing.assert_allclose(out[:5, 0], [1e3, 2e3, 3e3, 4e3, 5e3])
    np.testing.assert_allclose(out[:5, 1], [1e3, 2e3, 3e3, 4e3, 5e3])
    assert np.all(out[5:, 0] == 5e3)  # 0 commanded, held at the floor once reached
    np.testing.assert_allclose(out[5:, 1], 1e3 * np.arange(6, 13))


def _set_mV(line: bytes) -> list[int]:
    return [int(x) for x in line.split(b"*")[0].split(b",")[2:]]


def test_first_set_after_handshake_and_after_vent_is_rate_limited(fake_port):
    """On the rig with min_Pa = 10 kPa, the first SET after the handshake and the first after
    a vent are rate * elapsed above 0 V, not a jump to min_Pa (200 mV at 0.5 MPa, 10 V)."""
    config = rig_config(min_Pa=10e3, rate_Pa_per_s=200e3)
    with SerialRig(config) as rig:
        port = fake_port.instances[-1]
        first = rig.send_pressures(np.full(3, 20e3))
        bound = 200e3 * rig.time() + 1.0  # the limiter restarted after time 0
        assert np.all(first <= bound) and bound < 10e3
        t1 = rig.time()
        rig.vent()
        again = rig.send_pressures(np.full(3, 20e3))
        assert np.all(again <= 200e3 * (rig.time() - t1) + 1.0)
        sets = [_set_mV(line) for line in port.lines() if line.startswith(b"$SET")]
        assert len(sets) == 2 and max(max(s) for s in sets) < 200


def test_twin_first_commands_ramp_to_min_pa():
    """The twin starts vented: the first applied command with min_Pa = 5 kPa is rate * dt."""
    from ocm.plant import PressureLimits
    from ocm.twin.plant import DigitalTwin, TwinConfig

    tw = DigitalTwin("paper", TwinConfig(limits=PressureLimits(min_Pa=5e3, max_Pa=10e3, rate_Pa_per_s=1e5)))
    tw.wait_until(0.01)
    np.testing.assert_allclose(tw.send_pressures(np.zeros(3)), 1e3)


# --------------------------------------------------------------------------- the tripping sample is logged


def _wait(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.002)
    return predicate()


def _rows_and_fault(text: str) -> tuple[list[int], int | None]:
    """(board_seq of each data row, index among the lines of the `# fault` line)."""
    lines = text.splitlines()
    col = lines[0].split(",").index("board_seq")
    seqs = [int(line.split(",")[col]) for line in lines[1:] if line and not line.startswith("#")]
    fault = next((i for i, line in enumerate(lines) if line.startswith("# fault")), None)
    return seqs, fault


def _tripping_sample_case(fake_port, tmp_path, case: str, exit_mode: bool):
    log = tmp_path / f"{case}.csv"
    seen: list[str] = []  # the log as it is when on_fault runs (`ocm run` exits there)
    hook = (lambda message: seen.append(log.read_text())) if exit_mode else None
    rig = SerialRig(rig_config(), log=log, on_fault=hook)
    port = fake_port.instances[-1]
    port.ack = case != "ack"
    t1 = time.monotonic()
    port.push(sens(1))
    assert _wait(lambda: rig.board.n_samples == 1)
    if case == "ack":
        for _ in range(3):
            rig.send_pressures(np.full(3, 5e3))
        time.sleep(0.1)  # the board sends its next sample 0.1 s later, with no ACK before it
        port.push(encode_sensor_sample(0.01 + time.monotonic() - t1, 2, (2.0, 2.0, 2.0), (1.0, 1.0, 1.0)))
    else:
        port.push(sens(2, monitor_V=(1.0, 0.0, 1.0)))
    assert _wait(lambda: rig.fault is not None and rig._latch._event.is_set())
    rig.close()
    text = seen[0] if exit_mode else log.read_text()
    seqs, fault = _rows_and_fault(text)
    assert seqs == [1, 2], (case, exit_mode, text)
    assert fault is not None and fault == len(text.splitlines()) - 1
    return text, rig.fault


@pytest.mark.parametrize("exit_mode", [True, False])
@pytest.mark.parametrize("case", ["ack", "monitor"])
def test_the_sample_that_trips_is_logged(fake_port, tmp_path, case, exit_mode):
    """The sample on which a missed ACK or a monitor at 0 V is detected is the last row of the
    log, before the `# fault` line, both when on_fault ends the process (the log as it is at
    that moment) and when the run finishes."""
    text, fault = _tripping_sample_case(fake_port, tmp_path, case, exit_mode)
    assert ("without ACK" if case == "ack" else "connector 2 reads 0.000 V") in fault
    if case == "monitor":  # the out-of-range monitor has no pressure: an empty cell, not a clamped value
        lines = [line for line in text.splitlines() if line and not line.startswith("#")]
        header = lines[0].split(",")
        assert lines[-1].split(",")[header.index("pressure2_Pa")] == ""


# --------------------------------------------------------------------------- a full disk


class FullDisk:
    """A binary file on a disk with room for ``capacity`` bytes: a write past it stores what
    fits and returns the count, the next raises OSError(ENOSPC), like a real full disk;
    truncating frees the space again, and ``freed`` more bytes become free after the first
    ENOSPC (another program deleting a file)."""

    def __init__(self, path, capacity: int, freed: int = 0):
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115
        self.capacity, self.freed = capacity, freed

    def write(self, data) -> int:
        room = self.capacity - self._f.tell()
        if room <= 0:
            self.capacity, self.freed = self.capacity + self.freed, 0
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._f.write(bytes(data[:room]))

    def truncate(self, n: int) -> int:
        return self._f.truncate(n)

    def seek(self, n: int) -> int:
        return self._f.seek(n)

    @property
    def closed(self) -> bool:
        return self._f.closed

    def close(self) -> None:
        self._f.close()


def test_full_disk_leaves_a_parseable_log_and_says_what_reached_the_board(fake_port, tmp_path, monkeypatch):
    """For disk capacities ending anywhere in the 3rd..5th row, with or without space freed
    after the failure: the log holds only complete rows (read_table parses it), ends with a
    `# fault` line or the message says the fault line could not be written, and the message
    says VENT reached the board."""
    from ocm.datafiles import read_table
    from ocm.hardware import rig as rig_module
    from ocm.hardware.log import SampleLog

    outcomes = set()
    for capacity, freed in [(c, f) for c in range(230, 360, 11) for f in (0, 400)]:  # header 151 B, rows ~40 B
        path = tmp_path / f"log{capacity}_{freed}.csv"
        monkeypatch.setattr(rig_module, "SampleLog",
                            lambda p, cols, _c=capacity, _f=freed, _p=path: SampleLog(p, cols, file=FullDisk(_p, _c, _f)))
        messages: list[str] = []
        rig = SerialRig(rig_config(), log=path, on_fault=messages.append)
        port = fake_port.instances[-1]
        for k in range(1, 12):
            port.push(sens(k))
        assert _wait(lambda: rig.fault is not None and rig._latch._event.is_set())
        rig.close()
        text = path.read_text()
        assert text.endswith("\n") and text.count("\n") >= 1
        rows = [line for line in text.splitlines()[1:] if not line.startswith("#")]
        table = read_table(path, {"board_seq": ""})
        np.testing.assert_array_equal(table["board_seq"], np.arange(1, len(rows) + 1))
        message = messages[0]
        assert "No space left on device" in message and "VENT sent to the board" in message
        if text.splitlines()[-1].startswith("# fault"):
            outcomes.add("fault line")
        else:
            assert "the fault line could not be written" in message
            outcomes.add("no room for it")
    assert outcomes == {"fault line", "no room for it"}


# --------------------------------------------------------------------------- sequence and time stamps


def test_stuck_sens_sequence_is_not_reported_as_lost_samples(fake_port):
    """Five samples with seq stuck at 7, then 8, 10: 4 repeats, 1 lost (not 4 x 65535)."""
    with SerialRig(rig_config()) as rig:
        port = fake_port.instances[-1]
        for k, seq in enumerate([7, 7, 7, 7, 7, 8, 10]):
            port.push(encode_sensor_sample(0.01 * (k + 1), seq, (2.0,) * 3, (1.0,) * 3))
        assert _wait(lambda: rig.board.n_samples == 7)
        stats = rig.stats()["board"]
        assert (stats["repeated_seq"], stats["lost_samples"]) == (4, 1)


def test_sample_stamped_in_the_future_is_dropped_not_taken_for_a_reset(fake_port):
    """A sample 1000 s ahead of the board clock is counted and dropped; the next normal
    sample is accepted (no 'board was reset' fault)."""
    with SerialRig(rig_config()) as rig:
        port = fake_port.instances[-1]
        port.push(sens(1))
        port.push(sens(2))
        assert _wait(lambda: rig.board.n_samples == 2)
        port.push(encode_sensor_sample(1000.0, 3, (2.0,) * 3, (1.0,) * 3))
        port.push(sens(4))
        assert _wait(lambda: rig.board.n_samples == 3)
        time.sleep(0.02)
        assert rig.fault is None and rig.board.future_samples == 1
        assert rig.read().seq == 3 and rig.board.last_sample.seq == 4


def test_control_loop_refuses_a_measurement_from_the_future():
    """A plant whose measurement is stamped 1 s after its clock: a sensor fault, vented."""
    import dataclasses

    from ocm.control.loop import run
    from ocm.control.openloop import OpenLoopController
    from ocm.control.reference import configuration_reference
    from ocm.twin.plant import DigitalTwin

    class Ahead(DigitalTwin):
        def read(self):
            m = super().read()
            return dataclasses.replace(m, t=m.t + 1.0) if self.t > 0.05 else m

    tw = Ahead()
    t = np.arange(20) * 0.01
    rest = tw.model.equilibrium(np.zeros(3)).su
    ref = configuration_reference(tw.model, t, np.tile(rest, (len(t), 1)), limits=tw.limits)
    res = run(tw, OpenLoopController(tw.limits, 0.01), ref)
    assert res.status == "tripped" and res.kind == "sensor" and "stamped in the future" in res.message
    assert res.t_trip == pytest.approx(0.06)
