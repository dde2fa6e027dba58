"""Pick-and-place through the emulator over pseudo-terminals: the chain twin (7 channels, 2 IMUs)
behind an in-process emulated board and two IMUs, a SerialRig to it with a test rig's limits,
and the same controller as the direct run (``run_pick_place(serial=True)``).

Asserted: the rig config takes 7 pressure channels, 6 Hall channels and 2 IMUs; every tick runs
in order on the rig's clock; no fault; the gripper command reaches the emulated twin (its
regulated gripper pressure rises from 0 to the grasp pressure within the grasp) and the grasp
state reaches the truth (payload). Not asserted: how the errors compare with the direct twin's,
which depends on the timing the loop met on the machine (a real-time figure:
``benchmarks/pick_place.py --serial``).
"""

from __future__ import annotations

import numpy as np
import pytest

from ocm.experiments.pick_place import run_pick_place
from ocm.hardware.devices import chain_twin_device_model

STEP_S, GRASP_S, RATE_HZ = 0.2, 0.6, 100.0


@pytest.fixture(scope="module")
def run():
    return run_pick_place(step_s=STEP_S, grasp_s=GRASP_S, rate_Hz=RATE_HZ, serial=True)


def test_chain_twin_device_model_has_seven_channels_and_two_imus():
    model, cals = chain_twin_device_model(0)
    assert (model.n_pressure, model.n_hall, model.n_imu) == (7, 6, 2) and len(cals) == 6
    assert model.imu_quat().shape == (2, 4) and model.hall_V().shape == (6,)
    assert model.twin.limits.rate_Pa_per_s > 1e9  # the rig limits the commands, not the twin
    model.apply_command_V(np.full(7, 0.2))  # 0.2 V of 10 V on a 0.5 MPa regulator: 10 kPa each
    model.step(1.0)
    np.testing.assert_allclose(model.twin.pressure, 10e3, rtol=1e-4)  # columns and the gripper


def test_pick_place_runs_through_the_emulator_on_every_tick(run):
    n_step, n_grasp = int(round(STEP_S * RATE_HZ)), int(round(GRASP_S * RATE_HZ))
    assert run["status"] == "completed", run["status"]
    assert run["ticks"] == 5 * n_step + n_grasp == run["series"].shape[0]
    t = run["series"][:, 0]
    k = np.arange(1, t.size + 1)
    assert np.all(np.diff(t) > 0) and np.all(t >= k / RATE_HZ - 1e-9)  # each tick after its period
    assert np.all(np.isfinite(run["series"]))
    assert [s["step"] for s in run["steps"]] == [1, 2, 3, 4, 5]


def test_the_grasp_command_and_state_reach_the_emulated_twin(run):
    n_step, n_grasp = int(round(STEP_S * RATE_HZ)), int(round(GRASP_S * RATE_HZ))
    gripper = run["series"][:, -1]  # the emulated twin's regulated gripper pressure (truth), Pa
    before = gripper[:3 * n_step]
    during = gripper[3 * n_step:3 * n_step + n_grasp]
    assert np.all(before == 0.0)
    assert np.all(np.diff(during) >= -1e-6) and during[-1] == pytest.approx(run["grasp_pressure_Pa"], rel=0.02)
    assert run["steps"][2]["gripper_pressure_Pa"] == pytest.approx(during[-1])
    assert run["truth_payload_kg"] == (run["object_mass_kg"] if run["grasp_success"] else 0.0)
