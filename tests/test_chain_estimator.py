"""Two-trunk configuration from six Hall sensors and two IMUs (Fig. 8C) against true states.

Truth: the FK of the calibrated two-segment robot (`two_segment_gripper_fit`) at random pressures;
sensors: the twin's Hall and IMU models (ocm.twin.sensors: gain/offset spread, noise, ADC, IMU
bias and noise), one sensor suite per trunk; the Hall maps are calibrated on the bench as the
experiments do (ocm.calibration.hall.fit_hall). The column radius is exact here (the twin's
2 % radius mismatch is a model error, not sensor noise).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocm.calibration.hall import fit_hall
from ocm.control.chain_estimator import ChainEstimator
from ocm.lut import default_lut
from ocm.robot.config import BUILTIN
from ocm.robot.kinematics import quaternion_conjugate, quaternion_multiply, su_to_lengths
from ocm.robot.model import Robot
from ocm.robot.segment import quaternion_product, su_to_quaternion
from ocm.twin.sensors import HallParams, ImuParams, SensorSuite, hall_calibration_data

CFG = BUILTIN["two_segment_gripper_fit"]


@pytest.fixture(scope="module")
def truth():
    r = Robot(CFG, lut=default_lut)
    P = np.random.default_rng(5).uniform(0.0, 30e3, (3, 6))
    return r.fk(P).su  # (3, 2, 3)


def _true_signals(su):
    L = np.array([su_to_lengths(*su[k], s.d_m, s.gamma1_rad) for k, s in enumerate(CFG.segments)])
    q1 = su_to_quaternion(tuple(su[0]))
    q2 = tuple(quaternion_multiply(q1, su_to_quaternion(tuple(su[1]))))
    return L, (q1, q2)


def _suites(hall, imu, seed):
    rng = np.random.default_rng(seed)
    suites = [SensorSuite(3, hall, imu, rng) for _ in range(2)]
    seg = CFG.segments[0]
    d = CFG.designs[0]
    grid = np.linspace(seg.floors * (d.l0_m * 0.4 + seg.spacer_m), seg.floors * (d.l0_m * 1.6 + seg.spacer_m), 12)
    cals = []
    for s in suites:
        V, Lr = hall_calibration_data(s, grid)
        cals += [fit_hall(V[i], Lr[i]) for i in range(3)]
    return suites, cals


def test_scalar_relative_rotation_is_the_quaternion_product():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 4))
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    np.testing.assert_allclose(quaternion_product(tuple(quaternion_conjugate(a)), tuple(b)),
                               quaternion_multiply(quaternion_conjugate(a), b), atol=1e-15)


def test_imu_alone_recovers_both_trunks_exactly(truth):
    """Noise-free IMUs, IMU weight 1: u of both trunks from the tip orientations to 1e-9 rad (the
    second trunk's from the relative rotation of the two IMUs)."""
    quiet = ImuParams(noise_rad=1e-12, bias0_rad=0.0, bias_walk_rad_per_sqrt_s=0.0)
    suites, cals = _suites(HallParams(), quiet, 1)
    est = ChainEstimator(cals, CFG.segments, imu_weight=1.0)
    for su in truth:
        L, qs = _true_signals(su)
        hall = np.concatenate([s.sample(L[k], qs[k])[0] for k, s in enumerate(suites)])
        e = est.update(0.0, 0, hall, np.array(qs))
        np.testing.assert_allclose(e.su[:, 1:], su[:, 1:], atol=1e-9)
        assert np.all(np.abs(e.su[:, 0] - su[:, 0]) < 1e-3)  # S from the Hall sensors


def test_estimate_is_within_the_sensor_noise(truth):
    hall, imu = HallParams(), ImuParams()
    suites, cals = _suites(hall, imu, 2)
    a = 0.3
    est = ChainEstimator(cals, CFG.segments, imu_weight=a)
    d = CFG.segments[0].d_m
    sigma_l = math.hypot(hall.noise_V, hall.adc_quantum_V / math.sqrt(12)) / abs(hall.slope_V_per_m)
    s_S = sigma_l / math.sqrt(3)
    s_uh = 2 / (3 * d) * sigma_l * math.sqrt(1.5)
    s_imu = math.hypot(imu.noise_rad, imu.bias0_rad)  # per component, a fixed bias draw + noise
    s_u = [math.hypot((1 - a) * s_uh, a * s_imu), math.hypot((1 - a) * s_uh, a * s_imu * math.sqrt(2))]
    err = []
    for su in truth:
        L, qs = _true_signals(su)
        for _ in range(60):
            out = [s.sample(L[k], qs[k]) for k, s in enumerate(suites)]
            e = est.update(0.0, 0, np.concatenate([o[0] for o in out]), np.array([o[1] for o in out]))
            err.append(e.su - su)
    err = np.array(err)  # (n, 2, 3)
    rms = np.sqrt(np.mean(err**2, axis=0))
    for k in range(2):
        assert rms[k, 0] < 3 * s_S + 2e-4  # + the bench calibration's reference error (5e-5 m per point)
        assert np.all(rms[k, 1:] < 3 * s_u[k])
    # and the IMUs help: the fused u is closer than the Hall-only estimate would be on average
    assert np.mean(rms[:, 1:]) < 3 * s_uh
