"""The emulated board and IMU: firmware-equivalent logic, the device models, and the
pseudo-terminal layer (baud mismatch, disappearing device) through real ptys."""

from __future__ import annotations

import time

import numpy as np
import pytest

import serial
from ocm.errors import DesignError
from ocm.hardware.device_logic import BoardLogic, ImuLogic
from ocm.hardware.devices import DeviceModel, FirstOrderModel
from ocm.hardware.ebimu import EbimuParser
from ocm.hardware.emulator import Emulator
from ocm.hardware.protocol import (
    Ack,
    BoardLineParser,
    ErrorReport,
    Heartbeat,
    Hello,
    SensorSample,
    checksum,
    encode_hello_request,
    encode_ping,
    encode_set_pressures,
    encode_vent,
)
from ocm.hardware.reference import ModelPlant
from ocm.hardware.testrig import EMULATED_WATCHDOG_S
from ocm.plant import Plant, PressureLimits


def board(n_p=3, n_h=3, **kw):
    applied = []
    logic = BoardLogic(n_p, n_h, applied.append, **kw)
    return logic, applied, BoardLineParser(n_p, n_h)


# --------------------------------------------------------------------------- board logic


def test_board_logic_follows_the_spec_session():
    logic, applied, parse = board()
    assert parse.feed(logic.feed(encode_hello_request(), 0.0)) == [Hello("OCM/1", 3, 3)]
    assert parse.feed(logic.feed(encode_set_pressures(1, [5.0, 2.5, 0.0]), 0.01)) == [Ack(1)]
    assert logic.state == "ARMED"
    np.testing.assert_allclose(applied[-1], [5.0, 2.5, 0.0])
    (hb,) = parse.feed(logic.feed(encode_ping(), 0.02))
    assert hb == Heartbeat(0.02, "ARMED")
    (hb,) = parse.feed(logic.feed(encode_vent(), 0.03))
    assert hb.state == "VENTED" and logic.state == "VENTED"
    np.testing.assert_allclose(applied[-1], 0.0)
    (sample,) = parse.feed(logic.sample(0.04, [1.234, 2.5, 0.812], [1.002, 3.0, 1.75]))
    assert sample == SensorSample(0.04, 0, (1.234, 2.5, 0.812), (1.002, 3.0, 1.75))


def test_board_logic_watchdog_trips_and_only_hello_rearms():
    logic, applied, parse = board()
    logic.feed(encode_set_pressures(1, [4.0, 4.0, 4.0]), 1.0)
    assert logic.tick(1.2) == b""  # 200 ms: still armed
    out = parse.feed(logic.tick(1.26))
    assert out[0] == ErrorReport(6, "watchdog") and out[1].state == "TRIPPED"
    np.testing.assert_allclose(applied[-1], 0.0)
    (err,) = parse.feed(logic.feed(encode_set_pressures(2, [5.0, 0.0, 0.0]), 1.3))
    assert err == ErrorReport(7, "tripped")
    np.testing.assert_allclose(logic.command_V, 0.0)  # refused, not applied
    logic.feed(encode_vent(), 1.31)
    assert logic.state == "TRIPPED"  # VENT keeps it tripped
    logic.feed(encode_hello_request(), 1.32)
    assert logic.state == "VENTED"
    assert parse.feed(logic.feed(encode_set_pressures(3, [1.0, 1.0, 1.0]), 1.33)) == [Ack(3)]


@pytest.mark.parametrize(
    "line, code",
    [
        (b"$SET,1,5000,2500,0*70\n", 1),  # checksum
        (b"SET,1\n", 2),  # framing
        (b"$" + b"A" * 200 + b"\n", 2),  # overlong
        (b"$FOO*%02X\n" % checksum(b"FOO"), 3),  # unknown type
        (b"$SET,1,5000,2500,x*%02X\n" % checksum(b"SET,1,5000,2500,x"), 2),  # non-numeric
        (b"$SET,1,5000,2500,10001*%02X\n" % checksum(b"SET,1,5000,2500,10001"), 5),  # range
    ],
)
def test_board_logic_answers_rejected_lines_with_err(line, code):
    logic, applied, parse = board()
    replies = parse.feed(logic.feed(line, 0.0))
    assert len(replies) == 1 and isinstance(replies[0], ErrorReport)
    assert replies[0].code == code
    assert logic.state == "VENTED" and not applied


def test_board_logic_field_count_and_version():
    logic, _, parse = board(version="OCM/2")
    (err,) = parse.feed(logic.feed(encode_set_pressures(1, [1.0, 1.0]), 0.0))
    assert err.code == 4
    (hello,) = parse.feed(logic.feed(encode_hello_request(), 0.0))
    assert hello.version == "OCM/2"


# --------------------------------------------------------------------------- IMU logic, models


def test_imu_logic_commands_and_lines():
    imu = ImuLogic("euler")
    assert imu.feed(b"<soc1><so") == b"<ok>\r\n"
    assert imu.feed(b"f2>") == b"<ok>\r\n" and imu.mode == "quaternion"
    q = np.array([0.9, 0.1, -0.2, 0.3])
    q /= np.linalg.norm(q)
    (sample,) = EbimuParser("quaternion").feed(imu.line(q), host_time_s=0.0)
    np.testing.assert_allclose(sample.quat_wxyz, q, atol=1e-4)


def test_first_order_model_is_a_device_model_and_model_plant_a_plant():
    model = FirstOrderModel(seed=3, noise_V=0.0, imu_noise_rad=0.0)
    assert isinstance(model, DeviceModel)
    plant = ModelPlant(model, PressureLimits(max_Pa=100e3, rate_Pa_per_s=1e9))
    assert isinstance(plant, Plant)
    plant.wait_until(0.01)
    assert plant.send_pressures([50e3, 0.0, 0.0])[0] == 50e3
    plant.wait_until(1.0)  # 20 time constants
    m = plant.read()
    np.testing.assert_allclose(m.pressure_Pa, [50e3, 0, 0], atol=1.0)
    np.testing.assert_allclose(m.hall_V, [2.5 - 1.0, 2.5, 2.5], atol=1e-4)
    assert m.t == pytest.approx(1.0) and m.seq == 101
    # a tilt away from column 1
    assert np.linalg.norm(m.quat_wxyz[0, 1:]) > 0.1


def test_model_plant_sensor_delay():
    plant = ModelPlant(FirstOrderModel(noise_V=0.0), sample_rate_Hz=100, sensor_delay_s=0.02)
    plant.wait_until(0.5)
    assert plant.read().t == pytest.approx(0.48)
    with pytest.raises(DesignError):
        ModelPlant(FirstOrderModel(), sensor_delay_s=-1)


# --------------------------------------------------------------------------- pseudo-terminals


def _open(path, baud=115200):
    return serial.Serial(path, baud, timeout=0.5)


def _read_lines(ser, parser, until, timeout=20.0):
    """Feed the port to ``parser`` until ``until(messages)`` holds."""
    messages = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        messages += parser.feed(ser.read(ser.in_waiting or 1))
        if until(messages):
            break
    return messages


def test_emulator_streams_and_answers_over_a_pty():
    with Emulator(FirstOrderModel(seed=1), sample_rate_Hz=200, watchdog_s=EMULATED_WATCHDOG_S) as em:
        assert em.board_path.startswith("/dev/")
        with _open(em.board_path) as ser:
            parser = BoardLineParser()
            ser.write(encode_hello_request())
            msgs = _read_lines(ser, parser, lambda m: any(isinstance(x, Hello) for x in m))
            assert Hello("OCM/1", 3, 3) in msgs
            ser.write(encode_set_pressures(7, [2.0, 0.0, 0.0]))
            msgs = _read_lines(ser, parser, lambda m: Ack(7) in m)
            assert Ack(7) in msgs
            samples = _read_lines(
                ser, parser, lambda m: sum(isinstance(x, SensorSample) for x in m) >= 20
            )
            sens = [s for s in samples if isinstance(s, SensorSample)]
            # 2 V command = 100 kPa -> monitor heads towards 1.8 V
            assert sens[-1].monitor_V[0] > 1.1
            assert all((b.seq - a.seq) % 65536 == 1 for a, b in zip(sens, sens[1:]))
            assert sum(parser.stats.values()) <= 1  # at most a partial first line
        with _open(em.imu_paths[0]) as imu:
            imu.write(b"<sof1>")
            parser = EbimuParser("euler")
            got = []
            deadline = time.monotonic() + 3.0
            while len(got) < 5 and time.monotonic() < deadline:
                got += parser.feed(imu.read(imu.in_waiting or 1))
            assert len(got) >= 5 and parser.stats["reply"] >= 1


def test_wrong_baud_scrambles_both_directions():
    with Emulator(FirstOrderModel()) as em:
        with _open(em.board_path, 9600) as ser:
            parser = BoardLineParser()
            ser.write(encode_hello_request())
            deadline = time.monotonic() + 0.5
            n = 0
            while time.monotonic() < deadline:
                data = ser.read(ser.in_waiting or 1)
                n += len(data)
                assert parser.feed(data) == []
            assert n > 100 and parser.n_ok == 0
            assert em.board.counts["HELLO"] == 0  # the board never understood us


def test_disconnect_makes_the_host_port_fail():
    with Emulator(FirstOrderModel()) as em:
        ser = _open(em.board_path)
        assert ser.read(10)
        em.disconnect("board")
        with pytest.raises((serial.SerialException, OSError)):  # in_waiting raises OSError
            for _ in range(100):
                ser.read(ser.in_waiting or 1)
        ser.close()


def test_model_failure_becomes_a_board_fault():
    class Broken(FirstOrderModel):
        def step(self, dt):
            if self.p.max() > 0:
                raise RuntimeError("diverged")
            super().step(dt)

    with Emulator(Broken()) as em, _open(em.board_path) as ser:
        ser.write(encode_set_pressures(1, [1.0, 1.0, 1.0]))
        parser = BoardLineParser()
        msgs = _read_lines(ser, parser, lambda m: any(isinstance(x, ErrorReport) for x in m))
        err = [x for x in msgs if isinstance(x, ErrorReport)]
        assert err and err[0].code == 8 and "model" in err[0].text
        assert em.error and "diverged" in em.error
        assert em.board.state == "TRIPPED"


def test_emulator_rejects_bad_rates_and_bauds():
    with pytest.raises(DesignError, match="sample_rate_Hz"):
        Emulator(FirstOrderModel(), sample_rate_Hz=5000)
    em = Emulator(FirstOrderModel(), board_baud=12345)
    with pytest.raises(DesignError, match="12345"):
        em.start()
    em.stop()
