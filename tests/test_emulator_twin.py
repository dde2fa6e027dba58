"""The experiment pipeline through the emulated twin over pseudo-terminals.

Both controllers run the circle experiment's approach (the move from rest to the circle's
first point, 0.7 s ramp + 0.3 s hold: 100 ticks at 100 Hz; references, controllers and
evaluation of :mod:`ocm.experiments`) on the digital twin behind an in-process emulator,
with a test rig's limits (:mod:`ocm.hardware.testrig`: a loaded machine pauses threads; a
0.1 s stale limit once tripped this test). Asserted: every tick runs (no stale, deadline
or link fault: 100 ticks cannot make the 102 consecutive deadline misses of a test rig)
and the twin's ground truth is evaluated on every tick, on the rig's clock.

How the metrics through the wire compare with the direct twin's depends on the timing
the controller met (sensor age, late ticks, back-to-back ticks after a pause): on an idle
machine they agree within the noise; on a loaded one the in-process twin cannot keep real
time and the closed loop meets long, varying delays. That comparison is a real-time
figure: ``benchmarks/serial.py --circle`` prints it with its band (docs/hardware.md,
"Emulator comparison"). Feedback through the wire is tested with the small first-order
model (test_rig_serial.py).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ocm.twin.plant")
pytest.importorskip("ocm.experiments.common")

from ocm.control.reference import positions_to_su  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.experiments.rig import emulated_loop_safety  # noqa: E402
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, circle  # noqa: E402
from ocm.hardware.devices import twin_device_model  # noqa: E402
from ocm.hardware.emulator import Emulator  # noqa: E402
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.hardware.testrig import EMULATED_WATCHDOG_S, EmulatedTwinRig, emulated_rig_config  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from ocm.twin.plant import TwinConfig  # noqa: E402

SEED = 0
# The Table 1 robot on its own circle plane: this test is about the pipeline through the
# emulator on every tick. On a loaded machine the paper_fit closed loop, fed samples delayed
# by the pauses, once tripped its oscillation check (6 reversals of 3.5 kPa): a real-time
# verdict, which benchmarks/serial.py --circle reports; paper's commands are a few kPa.
ROBOT = "paper"
PLANE_Z_M = -0.245  # the paper robot's plane (docs/model.md section 8); paper_fit's is -0.220
PERIOD_S = 3.0
BOARD_RATE_HZ = 100.0  # the emulated board's SENS rate


@pytest.fixture(scope="module")
def runs():
    """Open and closed loop along the circle's approach through the emulated twin:
    ({name: (Run, EmulatedTwinRig)}, reference)."""
    setup = common.twin_setup(ROBOT, SEED)
    dt = setup.dt
    t_main = np.arange(int(round(PERIOD_S / dt))) * dt
    xyz = circle(t_main, CIRCLE_RADIUS_M, PLANE_Z_M, period=PERIOD_S)
    su_main = positions_to_su(setup.model, t_main, xyz, "circle")
    t, su, start = common.with_approach(t_main, su_main, common.rest_su(setup.model), ramp_s=0.7, hold_s=0.3, dt=dt)
    ref = common.build_reference(setup, t[:start], su[:start], what="circle approach")
    rigs = []

    def emulated(load):
        model, calibrations = twin_device_model(SEED, robot=ROBOT, load=load)
        em = Emulator(model, sample_rate_Hz=BOARD_RATE_HZ, watchdog_s=EMULATED_WATCHDOG_S).start()
        cfg = emulated_rig_config(em, hall_calibrations=calibrations)  # a test rig's limits
        rigs.append(EmulatedTwinRig(em, SerialRig(load_rig(cfg))))
        return rigs[-1]

    # the loop's stale and deadline limits of a test rig, from the board and control rates
    serial = common.Setup(**{**setup.__dict__, "make_plant": emulated,
                             "safety": emulated_loop_safety(BOARD_RATE_HZ, setup.rate_Hz)})
    out = common.run_controllers(serial, ref, LoadSchedule.constant(), which=("open_loop", "closed_loop"),
                                 table=common.inverse_table(setup, ref))
    return {name: (run, rig) for (name, run), rig in zip(out.items(), rigs)}, ref


def test_approach_runs_through_the_emulator_on_every_tick(runs):
    by_name, ref = runs
    assert len(ref) == 100 < emulated_loop_safety(BOARD_RATE_HZ, 1 / ref.dt).max_deadline_misses
    for name, (run, rig) in by_name.items():
        assert run.result.completed, (name, run.result.message)
        assert rig.rig.fault is None
        np.testing.assert_allclose(run.log["t"], ref.t - ref.t[0], atol=1e-12)  # every tick, in order
        assert run.truth["position"].shape == (len(ref), 3) and np.all(np.isfinite(run.truth["position"]))
        err = np.linalg.norm(run.truth["position"] - ref.position, axis=1)
        print(f"{name}: position error at the end of the approach {err[-1] * 1e3:.2f} mm, mean sensor delay "
              f"{rig.mean_delay_s() * 1e3:.1f} ms, {run.result.deadline_misses} late ticks")


def test_emulated_twin_rig_config_carries_the_twin_settings():
    model, calibrations = twin_device_model(SEED, robot=ROBOT)
    with Emulator(model) as em:
        cfg = load_rig(emulated_rig_config(em, hall_calibrations=calibrations))
    twin_limits = TwinConfig().limits
    assert cfg.limits.max_Pa == twin_limits.max_Pa and cfg.limits.rate_Pa_per_s == twin_limits.rate_Pa_per_s
    assert len(cfg.hall_calibrations()) == 3 and cfg.imu[0].mode == "quaternion"
    # the twin behind the terminals never binds before the rig: its rate limit is lifted
    assert model.twin.limits.rate_Pa_per_s > 1e9
    # a test rig's silence limits (the pause allowance + 2 periods), not a real rig's 0.25 s
    assert cfg.safety.sensor_timeout_s == pytest.approx(1.02) and cfg.safety.imu_timeout_s == pytest.approx(1.02)
