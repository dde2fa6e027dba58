"""Device models: what sits behind an emulated board's connectors and IMUs, in SI and volts.

:class:`DeviceModel` is the interface the emulator (:mod:`ocm.hardware.emulator`), the
direct reference plant (:mod:`ocm.hardware.reference`) and the firmware harness
(``firmware/sim``) drive. :class:`FirstOrderModel` is a small dependency-free stand-in
(regulators as first-order lags, linear Hall sensors, a tilt IMU); :class:`TwinDeviceModel`
drives the digital twin (:mod:`ocm.twin`), and :func:`twin_device_model` builds one as the
experiments build their twins (:func:`chain_twin_device_model`: the two-segment chain twin,
7 channels and 2 IMUs). Every model converts volts <-> Pa with its
:class:`~ocm.hardware.regulator.RegulatorConfig` (``regulator``, default
:data:`~ocm.hardware.regulator.ITV2030`), the scaling a rig config for it must name.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol, runtime_checkable

import numpy as np

from ocm.errors import DesignError
from ocm.hardware.regulator import ITV2030, RegulatorConfig
from ocm.plant import PressureLimits

__all__ = ["DeviceModel", "FirstOrderModel", "TwinDeviceModel", "twin_device_model", "chain_twin_device_model"]


@runtime_checkable
class DeviceModel(Protocol):
    """What sits behind the board's connectors and the IMUs, in SI and volts.

    ``apply_command_V(v)``: regulator command voltages (``0..regulator.command_V_max``,
    one per regulator); ``step(dt)``: advance the physics by ``dt`` s; ``hall_V()`` /
    ``monitor_V()``: the analog inputs (0-5 V) now; ``imu_quat()``: (n_imu, 4)
    orientations (w, x, y, z); ``regulator``: the volts <-> Pa scaling of the regulators.
    """

    n_pressure: int
    n_hall: int
    n_imu: int
    regulator: RegulatorConfig

    def apply_command_V(self, v: np.ndarray) -> None: ...

    def step(self, dt: float) -> None: ...

    def hall_V(self) -> np.ndarray: ...

    def monitor_V(self) -> np.ndarray: ...

    def imu_quat(self) -> np.ndarray: ...


def _rotvec_quat(r: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(r))
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * r / angle])


class FirstOrderModel:
    """A small stand-in rig: ``n`` regulators, ``n`` Hall sensors, one tip IMU.

    Each regulator's pressure follows its set-point (command V -> Pa by ``regulator``,
    default ITV2030) as an exact first-order lag ``tau_s``; its monitor reads
    ``regulator.monitor_V(p)``. The
    Hall voltage of column ``i`` is ``hall_V0 + hall_V_per_Pa * p_i`` plus white noise
    ``noise_V``; the IMU tilts the tip by ``tilt_rad_per_Pa`` times the pressure
    imbalance of columns spread at 120 deg, plus ``imu_noise_rad`` per axis. Seeded.
    """

    def __init__(
        self,
        n: int = 3,
        *,
        tau_s: float = 0.05,
        regulator: RegulatorConfig = ITV2030,
        hall_V0: float = 2.5,
        hall_V_per_Pa: float = -2e-5,
        noise_V: float = 0.002,
        tilt_rad_per_Pa: float = 1e-5,
        imu_noise_rad: float = 0.002,
        seed: int = 0,
    ) -> None:
        if not 1 <= n <= 9:
            raise DesignError(f"FirstOrderModel: n = {n!r} must be in 1..9")
        self.n_pressure = self.n_hall = n
        self.n_imu = 1
        self.tau_s, self.regulator = tau_s, regulator
        self.hall_V0, self.hall_V_per_Pa, self.noise_V = hall_V0, hall_V_per_Pa, noise_V
        self.tilt_rad_per_Pa, self.imu_noise_rad = tilt_rad_per_Pa, imu_noise_rad
        self.rng = np.random.default_rng(seed)
        self.p = np.zeros(n)
        self.setpoint = np.zeros(n)
        angles = 2 * np.pi * np.arange(n) / n
        self._axes = np.stack([-np.sin(angles), np.cos(angles), np.zeros(n)], axis=1)

    def apply_command_V(self, v: np.ndarray) -> None:
        self.setpoint = self.regulator.setpoint_Pa(v)

    def step(self, dt: float) -> None:
        if dt > 0:
            self.p = self.p + (self.setpoint - self.p) * -np.expm1(-dt / self.tau_s)

    def hall_V(self) -> np.ndarray:
        v = self.hall_V0 + self.hall_V_per_Pa * self.p + self.noise_V * self.rng.standard_normal(self.n_hall)
        return np.clip(v, 0.0, 5.0)

    def monitor_V(self) -> np.ndarray:
        return self.regulator.monitor_V(self.p)

    def imu_quat(self) -> np.ndarray:
        r = self.tilt_rad_per_Pa * (self._axes.T @ (self.p - self.p.mean()))
        r = r + self.imu_noise_rad * self.rng.standard_normal(3)
        return _rotvec_quat(r)[None, :]

    def hall_pressures_Pa(self, hall_V: np.ndarray) -> np.ndarray:
        """Pressures the Hall voltages stand for (the 'calibration' of this toy model, Pa)."""
        return (np.asarray(hall_V) - self.hall_V0) / self.hall_V_per_Pa


class TwinDeviceModel:
    """The digital twin (:class:`ocm.twin.plant.DigitalTwin`) as a :class:`DeviceModel`.

    Regulator commands become twin set-points (V -> Pa by ``regulator``), the twin's
    measurement supplies the Hall voltages, the regulator pressures (as monitor voltages,
    ``regulator.monitor_V``) and the IMU orientation(s). ``step(dt)`` advances the
    twin's own clock by ``dt``, tracking the total so that many small steps add up (the
    twin simulates in substeps of ``twin.dt``). The twin's own limiter should not bind
    before the rig's: :func:`twin_device_model` gives it a rate limit it never reaches.
    """

    def __init__(self, twin, *, regulator: RegulatorConfig = ITV2030) -> None:
        self.twin = twin
        self.regulator = regulator
        self.n_pressure = int(twin.n_channels)
        m = twin.read()
        self._m = m
        self.n_hall = int(np.size(m.hall_V)) if m.hall_V is not None else self.n_pressure
        self.n_imu = 0 if m.quat_wxyz is None else int(np.reshape(m.quat_wxyz, (-1, 4)).shape[0])
        self._setpoint = np.zeros(self.n_pressure)
        self._target = float(twin.time())
        #: age of the twin's sample each time the board read it (twin time - sample time), s
        self.sample_age_s: deque[float] = deque(maxlen=100_000)

    def apply_command_V(self, v: np.ndarray) -> None:
        self._setpoint = self.regulator.setpoint_Pa(v)
        self.twin.send_pressures(self._setpoint)

    def step(self, dt: float) -> None:
        if dt > 0:
            self._target += dt
            self.twin.wait_until(self._target)
            self._m = self.twin.read()

    def hall_V(self) -> np.ndarray:
        self.sample_age_s.append(float(self.twin.time() - self._m.t))
        return np.clip(np.nan_to_num(np.asarray(self._m.hall_V, float), nan=0.0), 0.0, 5.0)

    def monitor_V(self) -> np.ndarray:
        p = self._m.pressure_Pa if self._m.pressure_Pa is not None else self._setpoint
        return self.regulator.monitor_V(p)

    def imu_quat(self) -> np.ndarray:
        if self._m.quat_wxyz is None:
            return np.zeros((0, 4))
        return np.reshape(np.asarray(self._m.quat_wxyz, float), (-1, 4))



def twin_device_model(seed: int = 0, robot="paper_fit", config=None, load=None):
    """(TwinDeviceModel, Hall calibration dicts) of a digital twin for emulation.

    The twin is built as the experiments build theirs (``robot``, ``config`` =
    :class:`ocm.twin.plant.TwinConfig`, ``seed``, ``load``), with its rate limit lifted
    (the rig's driver limits the commands; the emulated hardware has only its range).
    Its Hall sensors are calibrated on a separate bench twin of the same seed, as
    :func:`ocm.experiments.common.twin_setup` does, so the twin behind the terminals
    draws exactly the noise a direct twin of that seed draws. Its ``regulator`` is an
    ITV2030 with the twin's regulator range (``config.regulator.max_Pa``).
    """
    from ocm.calibration.hall import fit_hall
    from ocm.twin.plant import DigitalTwin, TwinConfig

    cfg = config or TwinConfig()
    lim = cfg.limits
    emulated = cfg.with_(limits=PressureLimits(lim.min_Pa, lim.max_Pa, 1e12, lim.hardware_max_Pa))
    bench = DigitalTwin(robot, cfg, seed)
    V, L = bench.hall_calibration_data()
    calibrations = [fit_hall(V[i], L[i]).to_dict() for i in range(V.shape[0])]
    twin = DigitalTwin(robot, emulated, seed, load)
    model = TwinDeviceModel(twin, regulator=RegulatorConfig(p_max_Pa=float(cfg.regulator.max_Pa)))
    model.limits = lim  # what a rig config for this twin should enforce
    return model, calibrations


def chain_twin_device_model(seed: int = 0, robot="two_segment_gripper_fit", faults=None):
    """(TwinDeviceModel, Hall calibration dicts) of the chain twin (:class:`ocm.twin.chain.ChainTwin`:
    3K column channels and the gripper channel last, K IMUs) for emulation.

    The twin is the one ``ocm experiment pick-place`` builds (``robot``, ``seed``), its column
    rate limit lifted (the rig's driver limits the commands); ``faults`` its
    :class:`ocm.twin.sensors.SensorFaults`. Its Hall sensors are calibrated on
    itself before it runs, as the direct experiment does, so it then draws the noise a direct
    twin of that seed draws. ``limits`` (what the rig config should enforce) are the twin's;
    the regulators are ITV2030s of the twin's range (0.5 MPa).
    """
    from ocm.calibration.hall import fit_hall
    from ocm.twin.chain import ChainTwin
    from ocm.twin.plant import TwinConfig

    lim = PressureLimits(max_Pa=35e3)  # the chain twin's default limits
    emulated = PressureLimits(lim.min_Pa, lim.max_Pa, 1e12, lim.hardware_max_Pa)
    twin = ChainTwin(robot, seed=seed, faults=faults, limits=emulated)
    calibrations = [fit_hall(V[i], L[i]).to_dict() for V, L in twin.hall_calibration() for i in range(V.shape[0])]
    model = TwinDeviceModel(twin, regulator=RegulatorConfig(p_max_Pa=float(TwinConfig().regulator.max_Pa)))
    model.limits = lim
    return model, calibrations
