"""SerialRig end to end through real pseudo-terminals: a controller-like loop closes
through the wire (its integral removes a model gain error), the rig's calibration and channel map, limits enforced
again at the driver, a complete log, bad input with clear messages, and garbage in the
streams counted without disturbing the loop."""

from __future__ import annotations

import random
import time

import numpy as np
import pytest

from ocm.errors import DataError
from ocm.hardware.devices import FirstOrderModel
from ocm.hardware.emulator import Emulator
from ocm.hardware.protocol import encode_sensor_sample
from ocm.hardware.reference import ModelPlant, pi_pressure_loop
from ocm.hardware.rig import SerialRig, load_rig, run_pressure_profile
from ocm.hardware.testrig import EMULATED_WATCHDOG_S, emulated_rig_config
from ocm.plant import Plant

#: The first-order model's Hall map: V = V0 + K p.
V0, K = 2.5, -2e-5


def rig_config(em: Emulator, patch: dict | None = None, **safety):
    """A test rig's config for ``em`` (emulated_rig_config: silence limits that allow for
    the pauses of a loaded machine; these tests are not about them)."""
    cfg = emulated_rig_config(em)
    cfg["safety"].update(safety)
    for table, values in (patch or {}).items():
        if isinstance(cfg.get(table), list):
            for entry in cfg[table]:
                entry.update(values)
        else:
            cfg.setdefault(table, {}).update(values)
    return load_rig(cfg)


@pytest.fixture()
def em():
    with Emulator(FirstOrderModel(seed=1), watchdog_s=EMULATED_WATCHDOG_S) as emulator:
        yield emulator


# --------------------------------------------------------------------------- closed loop


#: The loop's set-points (Pa): one per channel, held.
SETPOINT_PA = np.array([15e3, 20e3, 25e3])


def hall_pressure(m) -> np.ndarray:
    """The pressure (Pa) the first-order model's Hall voltages stand for (its own inverse map)."""
    return FirstOrderModel().hall_pressures_Pa(m.hall_V)


def test_feedforward_gain_error_leaves_the_closed_form_offset_on_the_direct_model():
    """The reference the serial test is judged against: with no feedback, a controller
    whose model gain is 0.9 leaves the plant 10 % short of its set-point once the
    first-order lag (tau 0.05 s) has settled; the mean error is 0.1 r within the noise."""
    run = pi_pressure_loop(ModelPlant(FirstOrderModel(seed=3)), lambda t: SETPOINT_PA, hall_pressure,
                           duration_s=1.0, kp=0.0, ki=0.0, feedforward_gain=0.9)
    settled = run["error_Pa"][run["t"] > 0.5]
    np.testing.assert_allclose(settled.mean(axis=0), 0.1 * SETPOINT_PA, atol=4 * 100 / np.sqrt(len(settled)))


def test_closed_loop_through_ptys_removes_the_gain_error_on_every_tick(em):
    """A PI loop with a 10 % model gain error, through the pseudo-terminals: every tick
    runs and is ACKed, and the integral removes the offset, so the pressure the board
    reports and the command it applies both settle at the set-point, not at the
    feed-forward's 0.9 r. Scheduler-proof: the settled value of a stable loop does not
    depend on how late its samples were (the loop converges within ~0.3 s; a test rig
    trips on pauses beyond its allowance). How closely the serial path tracks a moving
    reference against the direct model at the measured sample ages is a real-time figure:
    ``benchmarks/serial.py --pi``."""
    with SerialRig(rig_config(em)) as rig:
        assert isinstance(rig, Plant)
        run = pi_pressure_loop(rig, lambda t: SETPOINT_PA, hall_pressure, duration_s=3.0, feedforward_gain=0.9)
        n = len(run["t"])  # one SET per tick: wait for the reader thread to see every answer
        assert drained(lambda: rig.board.acks + rig.board.acks_missed >= n)
        stats = rig.stats()
        applied_V = em.board.command_V.copy()
    assert n == 300 and np.all(np.diff(run["t"]) >= 0)
    assert stats["fault"] is None and stats["board"]["lost_samples"] == 0, stats
    assert stats["board"]["acks"] == n and stats["board"]["rejected"].keys() <= {"framing"}, stats
    # the last 50 ticks: noise 100 Pa per sample, so the mean is within 4 sigma of 0,
    # against the 1.5-2.5 kPa the feed-forward alone leaves
    settled = run["error_Pa"][-50:]
    np.testing.assert_allclose(settled.mean(axis=0), 0.0, atol=4 * 100 / np.sqrt(50) + 10)
    # what reached the board: r (10 kPa = 0.2 V), give or take kp times a 4-sigma noise sample
    np.testing.assert_allclose(applied_V, SETPOINT_PA / 0.5e6 * 10, atol=(0.5 * 400 + 50) / 0.5e6 * 10)


# --------------------------------------------------------------------------- measurement, channels, limits


def test_measurement_channel_map_and_calibration():
    model = FirstOrderModel(seed=2, noise_V=0.0, imu_noise_rad=0.0, tau_s=0.01)
    with Emulator(model, watchdog_s=EMULATED_WATCHDOG_S) as em:
        cfg = rig_config(em, {"channels": {"pressure": [3, 1, 2], "hall": [2, 3, 1]},
                              "limits": {"rate_Pa_per_s": 1e7}})
        with SerialRig(cfg) as rig:
            assert rig.n_channels == 3 and rig.limits.max_Pa == 40e3
            m0 = rig.read()
            assert m0.quat_wxyz.shape == (1, 4) and m0.hall_V.shape == (3,)
            time.sleep(0.02)
            applied = rig.send_pressures([10e3, 20e3, 30e3])
            np.testing.assert_allclose(applied, [10e3, 20e3, 30e3])
            # plant channel 0 -> connector 3, 1 -> 1, 2 -> 2 (10 kPa = 0.2 V)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline and em.board.command_V[2] == 0:
                time.sleep(0.01)
            np.testing.assert_allclose(em.board.command_V, [0.4, 0.6, 0.2], atol=1e-3)
            # a sample the board took >= 0.3 s (30 time constants) after it applied the
            # command (board clock), whatever pauses delayed its arrival
            settled = em.clock() - em.board.t0 + 0.3
            while rig.board.last_sample.board_time_s < settled:
                rig.wait_new_sample(timeout=10.0)
            m = rig.read()
            # connector pressures are 20, 30, 10 kPa; hall channel j reads connector hall[j]
            np.testing.assert_allclose(m.pressure_Pa, [10e3, 20e3, 30e3], atol=300)
            np.testing.assert_allclose(m.hall_V, V0 + K * np.array([30e3, 10e3, 20e3]), atol=0.01)
            assert m.seq > m0.seq and m.t > m0.t


def test_driver_enforces_limits_and_rate_again(em):
    cfg = rig_config(em, {"limits": {"max_Pa": 30e3, "rate_Pa_per_s": 100e3}})
    with SerialRig(cfg) as rig:
        sent, before, after = [], [], []
        t0 = rig.time()
        for k in range(60):
            rig.wait_until(t0 + 0.01 * (k + 1))
            before.append(rig.time())
            sent.append(rig.send_pressures([1e6, -5e3, np.nan]))
            after.append(rig.time())
        sent = np.array(sent)
        assert sent.max() <= 30e3 and sent.min() >= 0.0
        # ramps at <= 100 kPa/s: the limiter's clock reading of call k is within [before, after]
        max_step = 100e3 * (np.array(after[1:]) - np.array(before[:-1]))
        assert np.all(np.diff(sent[:, 0]) <= max_step + 1e-6)
        # the first command ramps from 0 too: rig time is 0 at construction, before the reset
        assert sent[0, 0] <= 100e3 * after[0] + 1e-6
        assert sent[-1, 0] == 30e3 and np.all(sent[:, 2] == 0.0)  # NaN holds the last (0)
        time.sleep(0.05)
        assert em.board.command_V.max() <= 30e3 / 0.5e6 * 10 + 1e-9  # what reached the board
        assert rig.stats()["commands_clipped"] == 60


def test_log_holds_every_sample_and_is_flushed_as_it_goes(em, tmp_path):
    log = tmp_path / "log.csv"
    with SerialRig(rig_config(em), log=log) as rig:
        run_pressure_profile(rig, lambda t: np.full(3, 10e3), 0.5)
        n_now = rig.board.n_samples
        rows_now = log.read_text().count("\n") - 1  # before close: already on disk
        assert rows_now >= n_now - 1
    lines = log.read_text().splitlines()
    header, rows = lines[0].split(","), [ln.split(",") for ln in lines[1:] if not ln.startswith("#")]
    assert header[:4] == ["time_s", "board_time_s", "sample", "board_seq"]
    assert "command1_Pa" in header and "imu1_qw_base" in header and "hall3_V" in header
    samples = [int(r[2]) for r in rows]
    assert samples == list(range(1, len(rows) + 1)) and len(rows) == rig.board.n_samples
    board_seq = [int(r[3]) for r in rows]
    assert all((b - a) % 65536 == 1 for a, b in zip(board_seq, board_seq[1:]))
    assert lines[-1].startswith("# end")


# --------------------------------------------------------------------------- bad input


def test_wrong_board_baud_names_the_baud(em):
    cfg = rig_config(em, {"board": {"baud": 9600, "sample_rate_Hz": 10.0, "handshake_timeout_s": 0.6}},
                     sensor_timeout_s=1.0)
    t0 = time.monotonic()
    with pytest.raises(DataError) as info:
        SerialRig(cfg)
    msg = str(info.value)
    assert "no valid HELLO reply" in msg and "9600 baud" in msg and "baud rate is probably wrong" in msg
    assert "board.baud = 9600" in msg and time.monotonic() - t0 < 5
    assert em.board.counts["SET"] == 0


def test_wrong_imu_baud_names_the_baud(em):
    cfg = rig_config(em, {"imu": {"baud": 57600, "startup_timeout_s": 0.5}})
    with pytest.raises(DataError, match=r"imu\[1\].*57600 baud.*baud rate is probably wrong"):
        SerialRig(cfg)
    assert em.board.counts["SET"] == 0 and em.board.state == "VENTED"


def test_imu_output_format_mismatch(em):
    em.imus[0].mode = "euler"
    cfg = rig_config(em, {"imu": {"configure": False, "startup_timeout_s": 0.5}})
    with pytest.raises(DataError, match=r"none fits mode 'quaternion' with 4 fields"):
        SerialRig(cfg)


def test_wrong_protocol_version_is_refused_before_any_set():
    with Emulator(FirstOrderModel(), version="OCM/2") as em:
        with pytest.raises(DataError) as info:
            SerialRig(rig_config(em))
        msg = str(info.value)
        assert "speaks protocol OCM/2" in msg and "this host speaks OCM/1" in msg and "no SET" in msg
        assert em.board.counts["SET"] == 0


def test_channel_count_mismatch_is_refused():
    with Emulator(FirstOrderModel(n=2)) as em:
        cfg = emulated_rig_config(em)
        cfg["board"].update(n_pressure=3, n_hall=3)
        with pytest.raises(DataError, match=r"reports 2 pressure and 2 Hall channels.*board.n_pressure = 3"):
            SerialRig(load_rig(cfg))


def test_silent_device_is_named():
    with Emulator(FirstOrderModel()) as em:
        em.set_silent("board")
        em.board.feed = lambda data, now: b""  # a board that hears nothing and says nothing
        cfg = rig_config(em, {"board": {"handshake_timeout_s": 0.3}})
        with pytest.raises(DataError, match="nothing at all was received"):
            SerialRig(cfg)


# --------------------------------------------------------------------------- garbage in the streams


def _garbage_lines(rng: random.Random, n: int) -> list[bytes]:
    """Junk a noisy link produces: random bytes, single-byte corruptions of real lines
    (CRC-8 catches every one), truncations, NaN fields, wrong field counts, overlong."""
    good = encode_sensor_sample(12.345678, 321, [1.2, 2.3, 3.4], [1.0, 2.0, 3.0]).rstrip(b"\n")
    out = []
    for _ in range(n):
        kind = rng.randrange(6)
        if kind == 0:
            body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60))).replace(b"\n", b"")
        elif kind == 1:
            i = rng.randrange(len(good))
            body = good[:i] + bytes([rng.choice([b for b in range(256) if b not in (good[i], 10)])]) + good[i + 1:]
        elif kind == 2:
            body = good[: rng.randrange(1, len(good) - 1)]
        elif kind == 3:
            body = good.replace(b"1234", b"nan", 1)
        elif kind == 4:
            body = b"$SENS,1,2,3*00"
        else:
            body = b"$" + b"9" * rng.randrange(129, 400)
        out.append(body + b"\n")
    return out


def drained(predicate, timeout: float = 10.0) -> bool:
    """Wait (up to ``timeout`` s, generous for a loaded machine) until ``predicate()``."""
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.002)
    return predicate()


def test_garbage_injected_into_both_streams_is_counted_and_harmless(em):
    rng = random.Random(6)
    # this test is about counting, not tripping: no reject-rate trip, and the config's longest
    # write timeout (5 s), because parsing the flood starves the host's other threads of the
    # interpreter on a loaded machine (a PING write once outlived the test rig's 1.1 s)
    cfg = rig_config(em, max_reject_fraction=1.0, write_timeout_s=5.0)
    with SerialRig(cfg) as rig:
        rig.read()
        board_rejects0 = sum(rig.board.parser.stats.values())
        imu_rejects0 = sum(rig.imus[0].parser.stats.values())
        board_junk = _garbage_lines(rng, 3000)
        imu_junk = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))).replace(b"\n", b"") + b"\r\n"
                    for _ in range(1000)]
        imu_junk += [b"*nan,0,0,1\r\n", b"*1,2\r\n", b"*0.5,0.5,0.5,0.9\r\n", b"<ok>\r\n"] * 50
        t0 = rig.time()
        for k in range(0, 3000, 30):  # injected between real lines while the loop runs
            em.inject("board", b"".join(board_junk[k:k + 30]))
            em.inject("imu1", b"".join(imu_junk[k // 3:k // 3 + 12]))
            # flow control, as a UART's FIFO gives: the next burst only once the host read
            # this one (a host paused on a loaded machine would let the terminal overflow)
            sent = em.port_stats()
            assert drained(lambda: rig.board.bytes_rx >= sent["board"]["bytes_tx"]
                           and rig.imus[0].bytes_rx >= sent["imu1"]["bytes_tx"])
            rig.wait_until(t0 + 0.01 * (k // 30 + 1))
            rig.read()
            rig.send_pressures([5e3, 5e3, 5e3])
        expected = sum(line.count(b"\n") for line in board_junk)
        assert drained(lambda: sum(rig.board.parser.stats.values()) - board_rejects0 >= expected)
        assert all(p["bytes_dropped"] == 0 for p in em.port_stats().values())
        n0 = rig.board.n_samples
        rig.wait_new_sample()
        assert rig.board.n_samples > n0 and rig.fault is None
        assert sum(rig.board.parser.stats.values()) - board_rejects0 == expected
        imu_rejected = sum(rig.imus[0].parser.stats.values()) - imu_rejects0
        assert imu_rejected >= 0.98 * len(imu_junk)
        assert rig.board.parser.pending_bytes <= 130 and rig.imus[0].parser.pending_bytes <= 258
        assert rig.board.lost_samples == 0 and rig.board.acks_missed == 0, rig.board.stats()


def test_imu_frames_and_fast_pressure_conversion():
    from ocm.hardware.regulator import monitor_V_to_pressure

    model = FirstOrderModel(noise_V=0.0, imu_noise_rad=0.0)
    with Emulator(model, watchdog_s=EMULATED_WATCHDOG_S) as em:
        s = 0.5**0.5
        cfg = rig_config(em, {"imu": {"world_in_base_wxyz": [s, 0.0, 0.0, s], "mount_wxyz": [s, s, 0.0, 0.0]}})
        with SerialRig(cfg) as rig:
            q = rig.read().quat_wxyz[0]
            # world_in_base * identity * conj(mount): 90 deg about z, then -90 deg about x
            np.testing.assert_allclose(q, [0.5, -0.5, -0.5, 0.5], atol=1e-3)
            monitor = list(np.random.default_rng(0).uniform(0.9, 5.1, 50))
            fast = rig.config.regulator.pressure_Pa_floats(monitor)
            np.testing.assert_allclose(fast, monitor_V_to_pressure(np.array(monitor)))


def test_a_non_default_regulator_scaling_reaches_the_emulator_and_the_rig():
    """A 0.2 MPa regulator with a 0-10 V command and a 0.5-4.5 V monitor: the device model
    and the rig config emulated_rig_config writes share that scaling, so the board sees
    p / p_max * 10 V and the rig reads back the pressures the model holds (a 1-5 V monitor
    on either side would read 25 kPa off). Wire resolution 1 mV: 20 Pa of command, 50 Pa
    of monitor here."""
    from ocm.hardware.regulator import RegulatorConfig

    reg = RegulatorConfig(p_max_Pa=0.2e6, command_V_max=10.0, monitor_V_lo=0.5, monitor_V_hi=4.5)
    target = np.array([10e3, 20e3, 30e3])
    model = FirstOrderModel(regulator=reg, tau_s=0.02, noise_V=0.0, imu_noise_rad=0.0)
    with Emulator(model, watchdog_s=EMULATED_WATCHDOG_S) as em:
        cfg = rig_config(em)
        assert cfg.regulator == reg
        with SerialRig(cfg) as rig:
            t0 = rig.time()
            while rig.time() - t0 < 0.6:  # 200 kPa/s: at the target after 0.15 s, then 20 tau
                rig.send_pressures(target)
                rig.wait_new_sample(1.0)
            m = rig.wait_new_sample(1.0)
            assert rig.fault is None, rig.fault
            np.testing.assert_allclose(em.board.command_V, target / 0.2e6 * 10.0, atol=0.5e-3)
            np.testing.assert_allclose(model.monitor_V(), 0.5 + target / 0.2e6 * 4.0, atol=0.5e-3)
            np.testing.assert_allclose(m.pressure_Pa, target, atol=10.0 + 25.0)
    # the direct reference plant scales with the same model's regulator
    plant = ModelPlant(FirstOrderModel(regulator=reg, tau_s=0.02, noise_V=0.0))
    for k in range(60):
        plant.send_pressures(target)
        plant.wait_until(0.01 * (k + 1))
    np.testing.assert_allclose(plant.read().pressure_Pa, target, rtol=1e-6)
