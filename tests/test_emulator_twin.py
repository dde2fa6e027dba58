"""The circle experiment through the emulated twin over pseudo-terminals.

Both controllers run the experiment's circle (reference, controllers and evaluation of
:mod:`ocm.experiments`, shortened to a 3 s lap so a test stays under 10 s) on the digital
twin behind an in-process emulator, with a test rig's limits (:mod:`ocm.hardware.testrig`:
a loaded machine pauses threads; a 0.1 s stale limit once tripped this test). Asserted:
every tick runs (no stale, deadline or link fault), the ground truth is evaluated on every
tick, and feedback through the wire works -- the closed loop tracks the circle better
than the open loop.

Whether the serial metric equals the direct twin's within the noise depends on the
timing the controller met (sensor age, late ticks): on an idle machine it does, on a
loaded one the spread of delays changes the closed loop's metric. That comparison is a
real-time figure: ``benchmarks/serial.py --circle`` prints it with its band
(docs/hardware.md, "Emulator comparison").
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ocm.twin.plant")
pytest.importorskip("ocm.experiments.common")

from ocm.control.reference import positions_to_su  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, PLANE_Z_M, circle  # noqa: E402
from ocm.hardware.emulator import (  # noqa: E402
    EmulatedTwinRig,
    Emulator,
    emulated_rig_config,
    twin_device_model,
)
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.hardware.testrig import EMULATED_WATCHDOG_S, emulated_loop_safety  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from ocm.twin.plant import TwinConfig  # noqa: E402

SEED = 0
PERIOD_S = 3.0
BOARD_RATE_HZ = 100.0  # the emulated board's SENS rate


@pytest.fixture(scope="module")
def runs():
    """Open and closed loop along a 3 s circle lap through the emulated twin: {name: (Run, rig)}."""
    setup = common.twin_setup("paper", SEED)
    dt = setup.dt
    t_main = np.arange(int(round(PERIOD_S / dt))) * dt
    xyz = circle(t_main, CIRCLE_RADIUS_M, PLANE_Z_M, period=PERIOD_S)
    su_main = positions_to_su(setup.model, t_main, xyz, "circle")
    t, su, start = common.with_approach(t_main, su_main, common.rest_su(setup.model), ramp_s=0.7, hold_s=0.3, dt=dt)
    ref = common.build_reference(setup, t, su, what="circle")
    rigs = []

    def emulated(load):
        model, calibrations, p_max = twin_device_model(SEED, load=load)
        em = Emulator(model, sample_rate_Hz=BOARD_RATE_HZ, watchdog_s=EMULATED_WATCHDOG_S).start()
        cfg = emulated_rig_config(em, hall_calibrations=calibrations, p_max_Pa=p_max)  # a test rig's limits
        rigs.append(EmulatedTwinRig(em, SerialRig(load_rig(cfg))))
        return rigs[-1]

    # the loop's stale and deadline limits of a test rig, from the board and control rates
    serial = common.Setup(**{**setup.__dict__, "make_plant": emulated,
                             "safety": emulated_loop_safety(BOARD_RATE_HZ, setup.rate_Hz)})
    out = common.run_controllers(serial, ref, LoadSchedule.constant(), which=("open_loop", "closed_loop"),
                                 table=common.inverse_table(setup, ref))
    return {name: (run, rig) for (name, run), rig in zip(out.items(), rigs)}, ref, start


def test_circle_runs_through_the_emulator_on_every_tick(runs):
    by_name, ref, start = runs
    for name, (run, rig) in by_name.items():
        assert run.result.completed, (name, run.result.message)
        assert run.log["t"].size == len(ref) and run.truth["position"].shape == (len(ref), 3)
        assert rig.rig.fault is None
        print(f"{name}: RMSE {common.position_rmse(run, ref, start) * 1e3:.3f} mm, mean sensor delay "
              f"{rig.mean_delay_s() * 1e3:.1f} ms")


def test_feedback_through_the_wire_beats_the_open_loop(runs):
    """Closed loop over the ptys reads the twin's Hall and IMU lines, estimates and corrects:
    its tracking error is below the open loop's on the same twin (about 1.7-2.0 against
    5.3 mm on a 3 s lap). A broken sensor path (wrong channel, stale or scrambled data)
    loses that."""
    by_name, ref, start = runs
    rmse = {name: common.position_rmse(run, ref, start) for name, (run, _) in by_name.items()}
    assert np.isfinite(rmse["closed_loop"]) and rmse["closed_loop"] < rmse["open_loop"]


def test_emulated_twin_rig_config_carries_the_twin_settings():
    model, calibrations, p_max = twin_device_model(SEED)
    with Emulator(model) as em:
        cfg = load_rig(emulated_rig_config(em, hall_calibrations=calibrations, p_max_Pa=p_max))
    twin_limits = TwinConfig().limits
    assert cfg.limits.max_Pa == twin_limits.max_Pa and cfg.limits.rate_Pa_per_s == twin_limits.rate_Pa_per_s
    assert len(cfg.hall_calibrations()) == 3 and cfg.imu[0].mode == "quaternion"
    # the twin behind the terminals never binds before the rig: its rate limit is lifted
    assert model.twin.limits.rate_Pa_per_s > 1e9
    # a test rig's silence limits (the pause allowance + 2 periods), not a real rig's 0.25 s
    assert cfg.safety.sensor_timeout_s == pytest.approx(1.02) and cfg.safety.imu_timeout_s == pytest.approx(1.02)
