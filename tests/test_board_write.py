"""Writing a line to the board port: a write the kernel took whole never times out, however
late the writing thread looked at the clock; a port whose output queue stays full does,
after exactly its timeout. Real pseudo-terminals, an injected clock (no wall time)."""

from __future__ import annotations

import os

import pytest
import serial.serialutil

import serial
from ocm.hardware.board import write_line


class JumpingClock:
    """Each reading 10 s after the previous one: a thread delayed between every step."""

    def __init__(self):
        self.t, self.calls = 0.0, 0

    def __call__(self):
        self.calls += 1
        self.t += 10.0
        return self.t


@pytest.fixture
def port():
    master, slave = os.openpty()
    ser = serial.Serial(os.ttyname(slave), 115200, timeout=0.02, write_timeout=0.1)
    yield ser, master
    ser.close()
    os.close(master)
    os.close(slave)


def test_a_line_the_kernel_took_is_never_a_timeout(port):
    ser, master = port
    clock = JumpingClock()
    line = b"$SET,1,1000,1000,1000*00\n"
    write_line(ser, line, 0.1, clock)
    assert os.read(master, 100) == line
    assert clock.calls == 0  # the time is not even read when nothing was refused


def test_pyserial_alone_calls_a_delayed_complete_write_a_timeout(port, monkeypatch):
    """The bug write_line avoids: pyserial's write, its thread delayed between its clock
    readings, raises "Write timeout" although the whole line reached the other end."""
    ser, master = port
    monkeypatch.setattr(serial.serialutil.Timeout, "TIME", JumpingClock())
    line = b"$PING*00\n"
    with pytest.raises(serial.SerialTimeoutException, match="Write timeout"):
        ser.write(line)
    assert os.read(master, 100) == line


def test_a_full_output_queue_times_out_after_the_timeout(port):
    """Nobody reads the terminal: once the kernel queue is full the port takes nothing; with
    10 s between clock readings the first refusal starts the 15 s allowance, the next reading
    (10 s later) is inside it, the third (20 s) beyond: SerialTimeoutException."""
    ser, master = port
    clock = JumpingClock()
    with pytest.raises(serial.SerialTimeoutException, match="Write timeout"):
        write_line(ser, b"x" * (1 << 22), 15.0, clock)
    assert clock.calls == 3
