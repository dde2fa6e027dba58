"""The digital twin behind the real firmware (simavr, Mega build): the host's rig driver
commands the twin through the AVR's PWM outputs and reads it through the AVR's ADC.

Both tests run in lockstep (host, twin and AVR on the AVR's clock: fwtwin.LockstepTwinRig),
so neither the simulation's speed (slower than real time on a loaded machine) nor the
host's can matter. At a steady state every command reaches the outputs as the nearest
step of the 14-bit PWM, and the board's averaged Hall and monitor readings equal the
voltages the twin put on its ADC pins within the ADC's half step (2.44 mV) and the wire's
1 mV. The circle experiment through the firmware against the direct twin is
`python firmware/sim/circle.py` (a benchmark: a minute or more of simulation;
docs/hardware.md section 11).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ocm.hardware.devices import twin_device_model
from ocm.hardware.rig import SerialRig, load_rig
from ocm.hardware.testrig import emulated_rig_config

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "firmware" / "sim"))
import fwsim  # noqa: E402
import fwtwin  # noqa: E402

pytestmark = pytest.mark.firmware

MEGA_TOP = 16383  # the sketch's timer-4 PWM TOP on the Mega
ADC_HALF_STEP_MV = 5000 / 1024 / 2
N_SAMPLES = 60


def test_twin_behind_the_firmware_within_the_board_resolution():
    """In lockstep (on the AVR's clock, whatever the machine's load), 10 ms ticks."""
    fwsim.build()  # a missing toolchain fails here (never a skip)
    model, calibrations = twin_device_model(0)
    p_max = model.regulator.p_max_Pa
    em = fwtwin.LockstepFirmwareEmulator(model).start()
    rig = SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=calibrations)), clock=em.clock)
    plant = fwtwin.LockstepTwinRig(em, rig)
    try:
        target = np.array([6e3, 2.5e3, 8e3])
        t0, k = plant.time(), 0
        while k < 150:  # 1.5 s: through the rate limit to the target, and settle
            plant.wait_until(t0 + 0.01 * k)
            plant.send_pressures(target)
            k += 1
        fw_hall, fw_mon, pushed_hall, pushed_mon = [], [], [], []
        while len(fw_hall) < N_SAMPLES:
            plant.wait_until(t0 + 0.01 * k)
            m = plant.read()
            plant.send_pressures(target)
            fw_hall.append(m.hall_V)
            fw_mon.append(cfg_monitor_V(rig, m.pressure_Pa))
            pushed_hall.append(em.inputs_V[0])
            pushed_mon.append(em.inputs_V[1])
            k += 1
        assert rig.fault is None, rig.fault
        sets = [e.text for e in em.sim.since(0, "RX") if e.text.startswith("$SET,")]
        last_mV = [int(v) for v in sets[-1].split("*")[0].split(",")[2:]]
        out = em.sim.outputs_mV()
    finally:
        plant.close()
    assert em.error is None and em.outputs_applied > 3
    # commands: the nearest PWM step of what the host sent, µV resolution
    for v, c in zip(out, last_mV):
        assert v == pytest.approx(math.floor(c * MEGA_TOP / 10000 + 0.5) / MEGA_TOP * 10000, abs=1.1e-3)
    assert np.allclose(np.array(last_mV) / 1e4 * p_max, target, atol=0.5e-3 * p_max / 10)  # 1 mV = 50 Pa
    # inputs: board readings against the voltages on the pins (the twin moves a little
    # between the two moments: its noise averages out over the samples)
    tol_V = (ADC_HALF_STEP_MV + 1.0) * 1e-3 + 3 * np.std(np.array(pushed_hall), axis=0) / math.sqrt(N_SAMPLES)
    diff_hall = np.mean(fw_hall, axis=0) - np.mean(pushed_hall, axis=0)
    print(f"Hall: firmware - pins {1e3 * diff_hall} mV (allowed {1e3 * tol_V} mV)")
    assert np.all(np.abs(diff_hall) <= tol_V)
    diff_mon = np.mean(fw_mon, axis=0) - np.mean(pushed_mon, axis=0)
    tol_mon = (ADC_HALF_STEP_MV + 1.0) * 1e-3 + 3 * np.std(np.array(pushed_mon), axis=0) / math.sqrt(N_SAMPLES)
    print(f"monitor: firmware - pins {1e3 * diff_mon} mV (allowed {1e3 * tol_mon} mV)")
    assert np.all(np.abs(diff_mon) <= tol_mon)


def cfg_monitor_V(rig, pressure_Pa) -> np.ndarray:
    """The monitor voltages behind the rig's pressure readings (its regulator scaling)."""
    return rig.config.regulator.monitor_V(np.asarray(pressure_Pa, float))


def test_lockstep_a_host_slower_than_the_avr_sees_the_board_as_a_fast_one():
    """Lockstep (fwtwin.LockstepTwinRig): the host sleeps 30 ms of wall time in every 10 ms
    control tick, three times its period, and still, on the AVR's clock, every SET line
    enters the AVR's UART at the very cycle its tick holds at (the line's bytes at 115200
    baud after it, exactly: 1 + bytes x 1389 cycles to the newline's RXC), and at every
    tick the host has the newest SENS the firmware wrote, none lost, no fault. Without
    lockstep such a host would act on samples 30 ms old and its SETs would arrive late."""
    fwsim.build()
    model, calibrations = twin_device_model(0, "paper")
    em = fwtwin.LockstepFirmwareEmulator(model).start()
    rig = SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=calibrations)), clock=em.clock)
    plant = fwtwin.LockstepTwinRig(em, rig)
    held, newest = [], []
    try:
        t0, mark = plant.time(), em.sim.mark()
        for k in range(40):
            plant.wait_until(t0 + 0.01 * k)
            plant.read()
            held.append(em._held)
            newest.append((rig.board.last_sample.seq, em.last_sens_seq))  # kept, not only seen
            time.sleep(0.03)
            plant.send_pressures(np.full(3, 4e3 * min(1.0, k / 20)))
        plant.wait_until(t0 + 0.4)
        sets = [e for e in em.sim.since(mark, "RX") if e.text.startswith("$SET,")]
        stats = rig.stats()["board"]
    finally:
        plant.close()
    byte_cycles = em.sim.f_cpu * 10 // 115200
    assert len(sets) == 40
    assert [e.cycle - h for e, h in zip(sets, held)] == [1 + (len(e.text) + 1) * byte_cycles for e in sets]
    assert all(host == avr for host, avr in newest)
    assert stats["lost_samples"] == 0 and stats["acks_missed"] == 0 and rig.fault is None
    # the ticks on the AVR's clock: each held at its tick time, or one simavr step past it (the
    # harness stops between steps; measured up to 30 cycles, in about one run of ten, before and
    # after this bound was 16; 32 cycles are 2 us at 16 MHz, 1/5000 of a tick)
    f = em.sim.f_cpu
    late = [h - math.ceil((rig.t0 + t0 + 0.01 * k) * f - 1e-6) for k, h in enumerate(held)]
    print(f"cycles past the tick: {min(late)}..{max(late)}")
    assert 0 <= min(late) and max(late) <= 32
