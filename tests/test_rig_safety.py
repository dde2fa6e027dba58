"""Safety of the serial rig through real pseudo-terminals: every fault vents the board,
latches, and ends the run with a clear SafetyError; exceptions and Ctrl-C vent.

These runs share a loaded machine: the rig gets the limits of a test rig
(:mod:`ocm.hardware.testrig`: silence limits allow for a 1 s pause), and no verdict depends
on how fast the host reacted. The exact trip times are tested on injected clocks
(test_rig_clock.py); the reaction times are measured by benchmarks/reaction.py."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from ocm.errors import DesignError, SafetyError
from ocm.hardware.devices import FirstOrderModel
from ocm.hardware.emulator import Emulator
from ocm.hardware.protocol import WATCHDOG_S, encode_error, encode_heartbeat, encode_sensor_sample
from ocm.hardware.rig import SerialRig, load_rig
from ocm.hardware.safety import RejectRateMonitor, SafetyLatch, vent_on_exit
from ocm.hardware.testrig import EMULATED_WATCHDOG_S, emulated_rig_config

#: How long a test waits for something that must happen (not a measurement: the wait ends
#: as soon as it happens); generous, for a loaded machine.
PATIENCE_S = 10.0


def rig_config(em, **safety):
    """A test rig's config for ``em`` (emulated_rig_config: test-rig silence limits)."""
    cfg = emulated_rig_config(em)
    cfg["safety"].update(safety)
    return load_rig(cfg)


@pytest.fixture()
def em():
    with Emulator(FirstOrderModel(seed=4), watchdog_s=EMULATED_WATCHDOG_S) as emulator:
        yield emulator


def reported_silence(err) -> tuple[float, float]:
    """(silence, limit) in s from a silence fault's message."""
    silence, limit = re.search(r"for (\d+\.\d+) s \(limit (\d+(?:\.\d+)?) s\)", str(err)).groups()
    return float(silence), float(limit)


def pressurise(rig, p=20e3, duration=0.3):
    """Run a 100 Hz loop holding ``p`` for ``duration`` s, so the board is ARMED."""
    t0 = rig.time()
    for k in range(int(duration * 100)):
        rig.wait_until(t0 + 0.01 * (k + 1))
        rig.read()
        rig.send_pressures(np.full(rig.n_channels, p))


def run_until_fault(rig, timeout=PATIENCE_S, p=20e3):
    """Keep the control loop going until a SafetyError; return (error, seconds waited)."""
    t0 = time.monotonic()
    with pytest.raises(SafetyError) as info:
        while time.monotonic() - t0 < timeout:
            rig.wait_until(rig.time() + 0.01)
            rig.read()
            rig.send_pressures(np.full(rig.n_channels, p))
    return info.value, time.monotonic() - t0


def wait_for(predicate, timeout=PATIENCE_S):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.005)
    return predicate()


def assert_vented(em):
    """The emulated board received VENT (or vented itself) and its outputs are 0 V."""
    assert wait_for(lambda: em.board.counts["VENT"] >= 1 or em.board.state == "TRIPPED")
    assert wait_for(lambda: np.all(em.board.command_V == 0.0))
    assert em.board.state in ("VENTED", "TRIPPED")


def assert_latched(rig, words):
    for call in (rig.read, lambda: rig.send_pressures([1.0, 1.0, 1.0]), lambda: rig.wait_until(rig.time() + 1)):
        with pytest.raises(SafetyError) as info:
            call()
        for w in words:
            assert w in str(info.value)


# --------------------------------------------------------------------------- watchdog and lost devices


def test_sensor_silence_vents_and_latches(em):
    with SerialRig(rig_config(em)) as rig:
        limit = rig.config.safety.sensor_timeout_s
        pressurise(rig)
        em.set_silent("board")
        err, _ = run_until_fault(rig)
        assert "no valid sensor sample" in str(err) and f"limit {limit:g} s" in str(err)
        assert "VENT sent to the board" in str(err)
        silence, reported_limit = reported_silence(err)
        assert reported_limit == limit and silence >= limit  # never before the limit
        assert_vented(em)
        assert_latched(rig, ["no valid sensor sample"])


def test_board_that_answers_but_never_streams(em):
    em.set_silent("board")
    with SerialRig(rig_config(em, sensor_timeout_s=0.25)) as rig:
        with pytest.raises(SafetyError, match="no valid sensor sample .* after 0 samples"):
            rig.read()


def test_imu_silence_vents(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig)
        em.set_silent("imu1")
        err, _ = run_until_fault(rig)
        assert "imu[1]" in str(err) and "no valid orientation" in str(err)
        silence, limit = reported_silence(err)
        assert limit == rig.config.safety.imu_timeout_s and silence >= limit
        assert_vented(em)


def test_imu_that_disappears_vents_the_board(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig)
        em.disconnect("imu1")
        err, _ = run_until_fault(rig)
        # the reader thread's read error, not the (1 s) silence limit, found it
        assert "imu[1]" in str(err) and "disappeared" in str(err) and "VENT sent" in str(err), str(err)
        assert_vented(em)


def test_board_that_disappears_ends_with_a_clear_message(em, tmp_path):
    with SerialRig(rig_config(em), log=tmp_path / "log.csv") as rig:
        pressurise(rig)
        n = rig.board.n_samples
        em.disconnect("board")
        err, _ = run_until_fault(rig)
        msg = str(err)
        assert "board" in msg and "disappeared" in msg and "VENT could not be sent" in msg
        assert "watchdog vents it" in msg
    text = (tmp_path / "log.csv").read_text()
    assert "# fault at" in text and text.count("\n") - 2 >= n  # header + fault comment


def test_missing_acks_trip_after_three(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig, duration=0.1)
        em.board.drop_acks = True
        err, _ = run_until_fault(rig)
        ack_ms = rig.config.safety.ack_timeout_s * 1e3
        assert f"3 consecutive SETs without ACK within {ack_ms:g} ms" in str(err)
        assert_vented(em)


def test_ack_deadlines_are_judged_on_the_board_clock():
    """A reader thread held up for 250 ms receives the samples and the ACK together, in
    stream order: no miss. Samples sent (board clock) after a SET's deadline without its
    ACK before them are misses; three in a row trip."""
    from ocm.hardware.board import BoardDriver, _Pending
    from ocm.hardware.protocol import Ack, SensorSample

    latch = SafetyLatch()
    d = BoardDriver("/dev/emulated", 115200, 3, 3, latch)
    d.connected = True
    sample = lambda k: SensorSample(0.01 * k, k, (2.5,) * 3, (1.0,) * 3)  # noqa: E731
    for k in range(5):  # host time = board time + 1 s (+ 0.5 ms transport)
        d._handle(sample(k), 1.0005 + 0.01 * k)
    d._pending.append(_Pending(1, 1.045))  # SET sent at host 1.045 s, due by 1.095 s
    for k in range(5, 10):  # sent up to board 0.09 s = host 1.09 s, all read late at 1.3 s
        d._handle(sample(k), 1.3)
    d._handle(Ack(1), 1.3)
    assert d.acks == 1 and d.acks_missed == 0 and not latch.tripped
    for seq, t in ((2, 1.11), (3, 1.12), (4, 1.13)):  # three SETs the board never acknowledges
        d._pending.append(_Pending(seq, t))
    for k in range(10, 20):
        d._handle(sample(k), 1.0005 + 0.01 * k)
    assert latch.tripped and "3 consecutive SETs without ACK within 50 ms" in latch.message
    assert d.acks_missed == 3


def test_board_watchdog_vents_a_silent_host():
    """The last line of defence: a host that stops talking (its supervisor stopped, no
    SETs) is vented by the board itself (the firmware's 250 ms watchdog); the host then
    reports it. The watchdog's exact trip time: test_rig_clock.py."""
    with Emulator(FirstOrderModel(seed=4), watchdog_s=EMULATED_WATCHDOG_S) as em, SerialRig(rig_config(em)) as rig:
        pressurise(rig)
        with em.lock:  # the firmware's watchdog from here on (a pause while arming is no fault)
            em.board.watchdog_s = WATCHDOG_S
        rig._supervisor.stop()
        assert wait_for(lambda: em.board.state == "TRIPPED")
        assert em.board.counts["watchdog"] == 1 and np.all(em.board.command_V == 0.0)
        assert wait_for(lambda: rig.fault is not None)
        assert "board watchdog fired" in rig.fault


@pytest.mark.parametrize(
    "line, words",
    [
        (encode_error(8, "brown-out"), ["reports a fault: brown-out"]),
        (encode_error(5, "range"), ["host/board channel mismatch or host bug"]),
        (encode_heartbeat(1.0, "TRIPPED"), ["reports state TRIPPED"]),
        (lambda em: encode_sensor_sample(em.board._board_time(em.clock()) + 0.002, 1, [2.5] * 3, [1.0, 0.2, 1.0]),
         ["connector 2 reads 0.200 V", "monitor wire broken"]),  # stamped now: a later stamp is refused
        (encode_sensor_sample(1e-6, 5, [2.5] * 3, [1.0] * 3), ["was reset"]),
    ],
)
def test_board_reports_and_bad_readings_vent(em, line, words):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig, duration=0.1)
        em.inject("board", line(em) if callable(line) else line)
        err, _ = run_until_fault(rig)
        for w in words:
            assert w in str(err)
        assert_vented(em)


def test_checksum_errors_from_the_board_are_only_counted(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig, duration=0.1)
        for _ in range(5):
            em.inject("board", encode_error(1, "checksum") + encode_error(2, "syntax"))
        pressurise(rig, duration=0.1)
        assert rig.fault is None and rig.board.errors == {1: 5, 2: 5}


def test_degraded_link_vents(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig, duration=0.3)
        t0 = rig.time()
        with pytest.raises(SafetyError, match=r"link degraded, \d+% of the last \d+ lines rejected"):
            for k in range(100):
                em.inject("board", b"$SENS,garbage*00\n" * 3)
                rig.wait_until(t0 + 0.01 * (k + 1))
                rig.send_pressures(np.full(3, 20e3))
        assert_vented(em)


# --------------------------------------------------------------------------- exceptions, Ctrl-C


def test_an_exception_in_the_controller_vents(em):
    with pytest.raises(ZeroDivisionError):
        with SerialRig(rig_config(em)) as rig:
            pressurise(rig)
            assert np.all(em.board.command_V > 0)
            1 / 0
    assert_vented(em)
    assert em.board.counts["VENT"] == 1


def test_ctrl_c_vents_and_propagates(em):
    rig = SerialRig(rig_config(em))
    with pytest.raises(KeyboardInterrupt):
        with vent_on_exit(rig):
            pressurise(rig)
            raise KeyboardInterrupt
    assert_vented(em)
    with pytest.raises(SafetyError, match="closed"):
        rig.read()
    rig.close()  # idempotent


def test_vent_resets_the_ramp(em):
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig, p=30e3, duration=0.4)
        assert rig.send_pressures(np.full(3, 30e3)).min() == 30e3  # ramped up
        before_vent = rig.time()
        rig.vent()
        assert wait_for(lambda: em.board.state == "VENTED")
        applied = rig.send_pressures(np.full(3, 30e3))
        after = rig.time()
        # ramps up again from 0 at the rate limit: the limiter's clock readings at the
        # vent and at this command lie within [before_vent, after]
        assert np.all(applied <= rig.limits.rate_Pa_per_s * (after - before_vent) + 1e-6)


# --------------------------------------------------------------------------- building blocks


def test_latch_keeps_the_first_fault_and_notes_the_vent():
    calls = []
    latch = SafetyLatch(on_trip=lambda reason: calls.append(reason) or "vented")
    assert latch.trip("first") and not latch.trip("second")
    assert latch.message == "first; vented" and calls == ["first"]
    with pytest.raises(SafetyError, match="first; vented"):
        latch.check()
    broken = SafetyLatch(on_trip=lambda reason: 1 / 0)
    broken.trip("x")
    assert "venting failed" in broken.message


def test_reject_rate_window():
    mon = RejectRateMonitor(max_fraction=0.1, window_s=1.0, min_lines=20)
    mon.record(0.0, 5, 2)
    assert not mon.degraded(0.0)  # too few lines to judge
    mon.record(0.5, 90, 5)
    assert not mon.degraded(0.5)  # 7 / 102
    mon.record(0.9, 0, 10)
    assert mon.degraded(0.9)  # 17 / 112
    mon.record(1.95, 100, 0)
    assert not mon.degraded(1.95)  # the bad chunks left the window


def test_experiment_setup_on_a_rig_stops_after_a_fault(em):
    """rig_setup: one SerialRig per run, the fault hook is called once (after VENT), and
    no further run starts once a run faulted."""
    import tomllib
    from pathlib import Path

    from ocm.experiments.rig import rig_setup

    cfg = emulated_rig_config(em)
    cfg["hall"] = tomllib.loads((Path(__file__).parents[1] / "examples" / "rig.toml").read_text())["hall"]
    faults, loads = [], []
    setup = rig_setup(load_rig(cfg), on_fault=faults.append, on_load=loads.append)
    assert len(setup.calibrations) == 3 and setup.limits.max_Pa == 40e3 and "rig" in setup.source
    plant = setup.make_plant("load-1")
    pressurise(plant, duration=0.1)
    em.set_silent("board")
    run_until_fault(plant)
    assert len(faults) == 1 and "no valid sensor sample" in faults[0] and "VENT sent" in faults[0]
    with pytest.raises(SafetyError, match="previous one faulted"):
        setup.make_plant("load-2")
    assert loads == ["load-1"]
    plant.close()
    with pytest.raises(DesignError, match="one \\[\\[hall\\]\\] calibration per column"):
        rig_setup(load_rig(emulated_rig_config(em)))


def test_a_device_disconnected_while_the_emulator_waits_on_it_is_not_a_model_failure(em, monkeypatch):
    """The emulator's loop builds its list of open ports, then waits on them outside the lock: a
    disconnect in between closes a descriptor it is about to wait on. That is the device leaving
    (the host sees imu[1] disappear), not the emulated board faulting ("emulator model failed"),
    which it had reported on a loaded machine."""
    import threading

    import ocm.hardware.emulator as emulator_module

    real_select = emulator_module.select.select
    state = {"armed": False, "hit": 0}

    def select_after_a_disconnect(r, w, x, timeout):
        if state["armed"] and threading.current_thread().name == "ocm-emulator":  # its wait, not the host's
            state["armed"] = False
            em.disconnect("imu1")  # lands between the list of open ports and the wait on them
            state["hit"] += 1
        return real_select(r, w, x, timeout)

    monkeypatch.setattr(emulator_module.select, "select", select_after_a_disconnect)
    with SerialRig(rig_config(em)) as rig:
        pressurise(rig)
        state["armed"] = True
        assert wait_for(lambda: state["hit"] == 1)  # the emulator's next wait (within its 5 ms)
        err, _ = run_until_fault(rig)
        assert em.error is None, em.error
        assert "imu[1]" in str(err) and "disappeared" in str(err) and "VENT sent" in str(err), str(err)
        assert_vented(em)
