"""Sensor models of the digital twin: Hall length sensors and the tip IMU (SI units).

Hall sensor (one per actuator column, paper Supplemental Information B): the voltage is
linear in the chamber length, ``V = offset_V + slope_V_per_m * l`` with a per-sensor gain and
offset that the controller does not know (it fits them from :func:`hall_calibration_data`
with :func:`ocm.calibration.hall.fit_hall`), white noise, and an ADC that quantises to
``adc_bits`` over ``0..adc_range_V``.

IMU (EBIMU class, 100 Hz): the tip-plate orientation in the base frame, disturbed by a
rotation vector ``b + n``: white noise ``n`` (``noise_rad`` per axis) and a bias ``b`` that
starts at ``N(0, bias0_rad)`` and drifts as a random walk (``bias_walk_rad_per_sqrt_s``).

Faults for testing the safety logic: NaN readings from a time on, or a sensor that stops
updating (the measurement and its ``seq`` freeze).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocm.errors import DesignError


def _positive(what: str, **values):
    for name, v in values.items():
        if not (math.isfinite(v) and v > 0):
            raise DesignError(f"{what}: {name} = {v!r} must be a finite number > 0")


@dataclass(frozen=True)
class HallParams:
    """Nominal Hall map and its imperfections (V, m). ``gain_spread``/``offset_spread_V`` are
    the standard deviations of each sensor's gain (fraction) and offset (V) around nominal.
    The offset puts a column's whole stroke (118-262 mm for the built-in robots) at 1.3-4.1 V,
    inside the 0-5 V ADC with 3 sigma of spread: a reading at the rail would bias the bench
    calibration's linear fit (docs/model.md section 11, "Default gains")."""

    slope_V_per_m: float = -20.0
    offset_V: float = 6.5
    gain_spread: float = 0.05
    offset_spread_V: float = 0.1
    noise_V: float = 0.002
    adc_bits: int = 12
    adc_range_V: float = 5.0

    def __post_init__(self):
        _positive("hall sensor", noise_V=self.noise_V, adc_range_V=self.adc_range_V)
        if self.slope_V_per_m == 0 or not math.isfinite(self.slope_V_per_m):
            raise DesignError(f"hall sensor: slope_V_per_m = {self.slope_V_per_m!r} must be finite and non-zero")
        if not 4 <= self.adc_bits <= 24:
            raise DesignError(f"hall sensor: adc_bits = {self.adc_bits!r} must be in 4..24")

    @property
    def adc_quantum_V(self) -> float:
        return self.adc_range_V / 2**self.adc_bits


@dataclass(frozen=True)
class ImuParams:
    """IMU orientation errors (rad) and its sample rate (Hz)."""

    rate_Hz: float = 100.0
    noise_rad: float = 0.003
    bias0_rad: float = 0.003
    bias_walk_rad_per_sqrt_s: float = 2e-4

    def __post_init__(self):
        _positive("imu", rate_Hz=self.rate_Hz, noise_rad=self.noise_rad)
        if self.bias0_rad < 0 or self.bias_walk_rad_per_sqrt_s < 0:
            raise DesignError("imu: bias0_rad and bias_walk_rad_per_sqrt_s must be >= 0")


@dataclass(frozen=True)
class SensorFaults:
    """Injected faults (plant time, s): readings become NaN from ``nan_from_s``; the
    measurement stops updating (same ``seq``) from ``freeze_from_s``. None: no fault."""

    nan_from_s: float | None = None
    freeze_from_s: float | None = None


def hall_voltage(l, gain, offset_V, params: HallParams, noise) -> np.ndarray:
    """ADC reading (V) of Hall sensors at column lengths ``l`` (m) with per-sensor ``gain``
    (fraction of the nominal slope) and ``offset_V``; ``noise`` (V) is added before the ADC."""
    v = offset_V + gain * params.slope_V_per_m * np.asarray(l, dtype=float) + noise
    q = params.adc_quantum_V
    return np.clip(q * np.round(v / q), 0.0, params.adc_range_V - q)


def hall_voltage_floats(l, gain_slope, offset_V, noise, params: HallParams) -> list[float]:
    """:func:`hall_voltage` on plain floats (the same operations in the same order, so the same
    numbers; tested): ``gain_slope`` the per-sensor gain times the nominal slope (V/m), lengths
    ``l`` (m) and ``noise`` (V) sequences. For the chain twin's tick, where numpy's per-call cost
    on six values outweighs the arithmetic."""
    q = params.adc_quantum_V
    top = params.adc_range_V - q
    return [min(max(q * round((o + gs * x + e) / q), 0.0), top) for x, gs, o, e in zip(l, gain_slope, offset_V, noise)]


def rotvec_quaternion(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of the rotation vector (rx, ry, rz) (rad)."""
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    s = math.sin(0.5 * a) / a if a > 1e-12 else 0.5
    return math.cos(0.5 * a), s * rx, s * ry, s * rz


def imu_quaternion(q_true, error_rotvec) -> tuple[float, float, float, float]:
    """Measured orientation: the true quaternion ``q_true`` (w, x, y, z) turned by a small error
    rotation (rotation vector, rad) in the base frame, ``q_err * q_true`` (Hamilton product)."""
    w1, x1, y1, z1 = rotvec_quaternion(*error_rotvec)
    w2, x2, y2, z2 = q_true
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


class SensorSuite:
    """The twin's Hall sensors and IMU with their drawn imperfections and random state."""

    def __init__(self, n_columns: int, hall: HallParams, imu: ImuParams, rng: np.random.Generator):
        self.hall, self.imu, self.rng = hall, imu, rng
        self.gain = 1.0 + hall.gain_spread * rng.standard_normal(n_columns)
        self.offset_V = hall.offset_V + hall.offset_spread_V * rng.standard_normal(n_columns)
        self.bias = imu.bias0_rad * rng.standard_normal(3)
        self._walk = imu.bias_walk_rad_per_sqrt_s / math.sqrt(imu.rate_Hz)

    def sample(self, lengths, q_true) -> tuple[np.ndarray, np.ndarray]:
        """One sample: Hall voltages (V) of the C columns and the IMU quaternion (4,); advances the
        IMU bias by one period. Draws C + 6 normals: C Hall noises, 3 bias steps, 3 IMU noises."""
        C = self.gain.size
        n = self.rng.standard_normal(C + 6)
        v = hall_voltage(lengths, self.gain, self.offset_V, self.hall, self.hall.noise_V * n[:C])
        self.bias = self.bias + self._walk * n[C:C + 3]
        e = (self.bias + self.imu.noise_rad * n[C + 3:]).tolist()
        return v, np.array(imu_quaternion(q_true, e))


class SensorBank:
    """K :class:`SensorSuite` s sharing one random generator (one per trunk of a chain), sampled in
    one call: the same numbers as sampling each suite in turn (one draw of K (C + 6) normals is
    the K draws of C + 6 in a row), with one array operation per step instead of K. The suites'
    ``bias`` are rows of the bank's (K, 3) ``bias``, advanced in place."""

    def __init__(self, suites):
        self.suites = list(suites)
        s0 = self.suites[0]
        if any(s.rng is not s0.rng or s.hall != s0.hall or s.imu != s0.imu or s.gain.size != s0.gain.size
               for s in self.suites):
            raise DesignError("sensor bank: the suites must share one generator, their parameters and column count")
        self.rng, self.hall, self.imu = s0.rng, s0.hall, s0.imu
        self.K, self.C = len(self.suites), s0.gain.size
        self.gain = np.concatenate([s.gain for s in self.suites])
        self.offset_V = np.concatenate([s.offset_V for s in self.suites])
        self.bias = np.array([s.bias for s in self.suites])
        for k, s in enumerate(self.suites):
            s.bias = self.bias[k]
        self._walk = s0._walk
        self._gs = (self.gain * self.hall.slope_V_per_m).tolist()
        self._off = self.offset_V.tolist()

    def sample(self, lengths, q_true) -> tuple[np.ndarray, list]:
        """Hall voltages (K C,) (V) at column lengths (K C floats, m) and the K IMU quaternions (list of
        (w, x, y, z) tuples) for the true tip orientations ``q_true`` (K quaternions). On floats (the
        same operations as on the (K, C + 6) draw's rows, so the same numbers; tested)."""
        C, w = self.C, self.C + 6
        n = self.rng.standard_normal(self.K * w).tolist()  # the (K, C + 6) draw, row by row
        nv = self.hall.noise_V
        noise = [nv * n[k * w + c] for k in range(self.K) for c in range(C)]
        v = np.array(hall_voltage_floats(lengths, self._gs, self._off, noise, self.hall))
        walk, ni = self._walk, self.imu.noise_rad
        bias, quats = self.bias.tolist(), []
        for k, (b, q) in enumerate(zip(bias, q_true)):
            o = k * w + C
            b[0], b[1], b[2] = b[0] + walk * n[o], b[1] + walk * n[o + 1], b[2] + walk * n[o + 2]
            quats.append(imu_quaternion(q, (b[0] + ni * n[o + 3], b[1] + ni * n[o + 4], b[2] + ni * n[o + 5])))
        self.bias[...] = bias  # in place: the suites' rows
        return v, quats


def hall_calibration_data(sensors: SensorSuite, lengths, reference_noise_m: float = 5e-5, n_average: int = 16):
    """Calibration pairs as a bench measurement gives them: for each column, the mean of
    ``n_average`` ADC readings at each reference length (m) and the reference length read by
    a length gauge with ``reference_noise_m`` error. Returns (voltages (C, K), lengths (C, K))."""
    l = np.asarray(lengths, dtype=float)
    rng, p = sensors.rng, sensors.hall
    C = sensors.gain.size
    noise = p.noise_V * rng.standard_normal((n_average, C, l.size))
    v = hall_voltage(l[None, None, :], sensors.gain[None, :, None], sensors.offset_V[None, :, None], p, noise)
    ref = l[None, :] + reference_noise_m * rng.standard_normal((C, l.size))
    return v.mean(axis=0), ref
