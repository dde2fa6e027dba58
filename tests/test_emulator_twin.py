"""The circle experiment through the emulated twin over pseudo-terminals gives the direct
twin's metrics within the noise.

How we compare (docs/hardware.md, "Emulator comparison"): the same twin (same seed, so
the same mismatch draw and the same sensor-noise sequence) runs the experiment's circle
(reference, controllers and evaluation of :mod:`ocm.experiments`, shortened to a 3 s lap
so a test stays under 10 s) directly and behind the emulator. The serial path acts on
older sensor data: the twin's 100 Hz sample is re-sampled by the emulated board, read
by the controller some time later, on ticks that wake slightly late; its mean delay
``mu`` is measured in the run. The direct twin runs with fixed sensor delays
(``SensorDelay``, in steps of the twin's 10 ms period) just below and just above ``mu``;
the serial metric must lie within [min, max] of those two, widened by 4 standard
deviations of the direct metric over sensor-noise seeds plus the tool speed times 1 ms
(command timing).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ocm.twin.plant")
pytest.importorskip("ocm.experiments.common")

from ocm.control.reference import positions_to_su  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, circle  # noqa: E402
from ocm.hardware.emulator import (  # noqa: E402
    EmulatedTwinRig,
    Emulator,
    SensorDelay,
    emulated_rig_config,
    twin_device_model,
)
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from ocm.twin.plant import DigitalTwin, TwinConfig  # noqa: E402

SEED = 0
PERIOD_S = 3.0
TWIN_PERIOD_S = 0.01  # the twin samples every 10 ms: delays are in these steps
TIMING_ALLOWANCE_S = 0.001
PLANE_Z_M = -0.245  # the `paper` robot's circle plane (its 0-5 kPa regime; the experiments now run on paper_fit)


class Circle:
    """The circle experiment's pieces, built once."""

    def __init__(self):
        self.setup = common.twin_setup("paper", SEED)
        dt = self.setup.dt
        t_main = np.arange(int(round(PERIOD_S / dt))) * dt
        xyz = circle(t_main, CIRCLE_RADIUS_M, PLANE_Z_M, period=PERIOD_S)
        su_main = positions_to_su(self.setup.model, t_main, xyz, "circle")
        t, su, self.start = common.with_approach(
            t_main, su_main, common.rest_su(self.setup.model), ramp_s=0.7, hold_s=0.3, dt=dt
        )
        self.ref = common.build_reference(self.setup, t, su, what="circle")
        self.table = common.inverse_table(self.setup, self.ref)
        self.speed = float(np.max(np.linalg.norm(np.diff(xyz, axis=0), axis=1)) / dt)

    def rmse(self, make_plant, which: str) -> float:
        setup = common.Setup(**{**self.setup.__dict__, "make_plant": make_plant})
        (run,) = common.run_controllers(setup, self.ref, LoadSchedule.constant(), which=(which,),
                                        table=self.table).values()
        assert run.result.completed, run.result.message
        return common.position_rmse(run, self.ref, self.start)

    def direct_band(self, which: str, mean_delay_s: float) -> tuple[float, float, dict]:
        cfg = TwinConfig()
        k = int(np.floor(mean_delay_s / TWIN_PERIOD_S))
        delays = [TWIN_PERIOD_S * k, TWIN_PERIOD_S * (k + 1)]
        by_delay = [self.rmse(lambda load, d=d: SensorDelay(DigitalTwin("paper", cfg, SEED, load), d), which)
                    for d in delays]

        def noisy(load, k):
            twin = DigitalTwin("paper", cfg, SEED, load)
            twin.sensors.rng = np.random.default_rng(1000 + k)  # same twin, other noise
            return twin

        by_noise = [self.rmse(lambda load, k=k: SensorDelay(noisy(load, k), delays[0]), which) for k in range(4)]
        sigma = float(np.std(by_noise + [by_delay[0]], ddof=1))
        tol = 4 * sigma + self.speed * TIMING_ALLOWANCE_S
        return min(by_delay) - tol, max(by_delay) + tol, {"delays": delays, "by_delay": by_delay,
                                                          "by_noise": by_noise, "tol": tol}

    def emulated(self, load):
        model, calibrations, p_max = twin_device_model(SEED, load=load)
        em = Emulator(model).start()
        cfg = emulated_rig_config(em, hall_calibrations=calibrations, p_max_Pa=p_max)
        cfg["safety"] = {"sensor_timeout_s": 1.0, "imu_timeout_s": 1.0}  # a loaded CI machine
        self.last_rig = EmulatedTwinRig(em, SerialRig(load_rig(cfg)))
        return self.last_rig

    def serial_delay(self) -> float:
        return self.last_rig.mean_delay_s()


@pytest.fixture(scope="module")
def experiment():
    return Circle()


@pytest.mark.parametrize("which", ["closed_loop", "open_loop"])
def test_circle_through_the_emulator_matches_the_direct_twin(experiment, which):
    serial = experiment.rmse(experiment.emulated, which)
    delay = experiment.serial_delay()
    lo, hi, info = experiment.direct_band(which, delay)
    print(f"{which}: serial {serial * 1e3:.3f} mm (mean sensor delay {delay * 1e3:.1f} ms), direct "
          f"{[round(v * 1e3, 3) for v in info['by_delay']]} mm at {info['delays']} s, band "
          f"{lo * 1e3:.3f}..{hi * 1e3:.3f} mm (tol {info['tol'] * 1e3:.3f} mm)")
    assert lo <= serial <= hi


def test_emulated_twin_rig_config_carries_the_twin_settings():
    model, calibrations, p_max = twin_device_model(SEED)
    with Emulator(model) as em:
        cfg = load_rig(emulated_rig_config(em, hall_calibrations=calibrations, p_max_Pa=p_max))
    twin_limits = TwinConfig().limits
    assert cfg.limits.max_Pa == twin_limits.max_Pa and cfg.limits.rate_Pa_per_s == twin_limits.rate_Pa_per_s
    assert len(cfg.hall_calibrations()) == 3 and cfg.imu[0].mode == "quaternion"
    # the twin behind the terminals never binds before the rig: its rate limit is lifted
    assert model.twin.limits.rate_Pa_per_s > 1e9
