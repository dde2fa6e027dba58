"""Metrics of the paper (eqs. 37-43) and step-response times, on hand-computed cases."""

import math

import numpy as np
import pytest

from ocm.errors import DataError, RangeError
from ocm.metrics import (
    force_error,
    hysteresis_error,
    mean_curve,
    normalized_position_error,
    normalized_quaternion_error,
    quaternion_error,
    rmse,
    rom_size,
    step_response_times,
)


# ----------------------------------------------------------------- eq. 37
def test_hysteresis_hand_computed():
    # F+ = [1, 3, -4], F- = [0, 2, -5]: differences [1, 1, 1], max|F| over both = 5
    # pointwise = [20, 20, 20] %, mean |diff| = 1 N, mean % = 1/5*100 = 20 %
    h = hysteresis_error([1.0, 3.0, -4.0], [0.0, 2.0, -5.0])
    assert h.scale == 5.0
    assert h.mean_abs == pytest.approx(1.0)
    assert h.mean_percent == pytest.approx(20.0)
    np.testing.assert_allclose(h.pointwise_percent, [20.0, 20.0, 20.0])


def test_hysteresis_mean_uses_absolute_difference():
    # F+ = [2, 0], F- = [0, 4]: diff [2, -4]; signed mean would be -1, |diff| mean = 3 N
    # max|F| = 4 -> mean % = 3/4*100 = 75 %, pointwise signed = [50, -100] %
    h = hysteresis_error([2.0, 0.0], [0.0, 4.0])
    assert h.mean_abs == pytest.approx(3.0)
    assert h.mean_percent == pytest.approx(75.0)
    np.testing.assert_allclose(h.pointwise_percent, [50.0, -100.0])


def test_hysteresis_errors():
    with pytest.raises(DataError, match="shape"):
        hysteresis_error([1.0, 2.0], [1.0])
    with pytest.raises(DataError, match="max"):
        hysteresis_error([0.0, 0.0], [0.0, 0.0])
    with pytest.raises(DataError, match="non-finite"):
        hysteresis_error([1.0, np.nan], [1.0, 2.0])


# ----------------------------------------------------------------- eq. 38
def test_mean_curve():
    # ([1, 3] + [3, 5]) / 2 = [2, 4]
    np.testing.assert_allclose(mean_curve([1.0, 3.0], [3.0, 5.0]), [2.0, 4.0])
    with pytest.raises(DataError):
        mean_curve([1.0], [1.0, 2.0])


# ----------------------------------------------------------------- eq. 39
def test_force_error_hand_computed():
    # model [1.1, 1.8, 0.5], measured [1, 2, 0.01]; max|F| = 2, floor 5 % -> 0.1 N
    # the third point (0.01 < 0.1) is excluded from the relative mean:
    # relative = (0.1/1 + 0.2/2)/2 = 0.1 -> 10 %; absolute = (0.1 + 0.2 + 0.49)/3 = 0.79/3 N
    e = force_error([1.1, 1.8, 0.5], [1.0, 2.0, 0.01])
    assert e.mean_percent == pytest.approx(10.0)
    assert e.mean_abs == pytest.approx(0.79 / 3)
    assert (e.n_used, e.n_excluded) == (2, 1)
    assert e.floor == pytest.approx(0.1)


def test_force_error_floor_argument_and_nan():
    # floor 0: all three points used: (0.1 + 0.1 + 49)/3 * 100 %
    e = force_error([1.1, 1.8, 0.5], [1.0, 2.0, 0.01], eps_floor=0.0)
    assert e.n_excluded == 0
    assert e.mean_percent == pytest.approx((0.1 + 0.1 + 49.0) / 3 * 100)
    # an all-zero measurement has no point for the relative mean: NaN, not an exception
    z = force_error([0.1, 0.2], [0.0, 0.0])
    assert math.isnan(z.mean_percent) and z.n_used == 0 and z.mean_abs == pytest.approx(0.15)
    with pytest.raises(RangeError):
        force_error([1.0], [1.0], eps_floor=1.5)


# ----------------------------------------------------------------- eq. 40
def test_rom_size():
    # extents (3, 4, 12) m -> l_max = sqrt(9 + 16 + 144) = 13 m
    pts = np.array([[0.0, 0.0, 0.0], [3.0, -4.0, 2.0], [1.0, 0.0, -10.0]])
    r = rom_size(pts)
    np.testing.assert_allclose(r.extents, [3.0, 4.0, 12.0])
    assert r.l_max == pytest.approx(13.0)
    l_max, extents = r  # unpacks as a tuple
    assert l_max == r.l_max
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        rom_size(np.zeros((4, 2)))


# ----------------------------------------------------------------- eq. 41, RMSE
def test_normalized_position_error():
    # distances 5 m (3-4-0 triangle) and 0 m, l_max = 10 m -> [50 %, 0 %]
    est = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]])
    meas = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    np.testing.assert_allclose(normalized_position_error(est, meas, 10.0), [50.0, 0.0])
    with pytest.raises(RangeError, match="l_max"):
        normalized_position_error(est, meas, 0.0)


def test_rmse():
    # squared distances 25 and 0 -> sqrt(25/2)
    a = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0]])
    b = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    assert rmse(a, b) == pytest.approx(math.sqrt(12.5))
    # scalars: errors [1, -1, 2, 0] -> sqrt((1 + 1 + 4 + 0)/4) = sqrt(1.5)
    assert rmse([1.0, 2.0, 3.0, 4.0], [0.0, 3.0, 1.0, 4.0]) == pytest.approx(math.sqrt(1.5))
    with pytest.raises(DataError):
        rmse(a, b[:1])


# ----------------------------------------------------------------- eqs. 42-43
def _q_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def test_quaternion_error_identity_and_sign_symmetry():
    q = _q_axis_angle([1.0, 2.0, 3.0], 0.7)
    assert quaternion_error(q, q) == pytest.approx(0.0, abs=1e-7)
    assert quaternion_error(q, -q) == pytest.approx(0.0, abs=1e-7)  # same rotation
    assert isinstance(quaternion_error(q, q), float)


def test_quaternion_error_known_angle():
    # identity vs 90 deg about z: q = (cos 45, 0, 0, sin 45): dot = cos 45 -> 2*45 deg = pi/2
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    q90 = np.array([math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    assert quaternion_error(q0, q90) == pytest.approx(math.pi / 2)
    # un-normalised inputs are normalised first: 2*q0 vs 3*q90 gives the same
    assert quaternion_error(2 * q0, 3 * q90) == pytest.approx(math.pi / 2)
    # relative rotation of 0.3 rad about x composed onto an arbitrary orientation
    qa = _q_axis_angle([0.0, 1.0, 1.0], 1.1)
    qb = _quat_mul(qa, _q_axis_angle([1.0, 0.0, 0.0], 0.3))
    assert quaternion_error(qa, qb) == pytest.approx(0.3, rel=1e-9)
    # 180 deg (dot = 0) is the largest error, pi
    assert quaternion_error(q0, [0.0, 1.0, 0.0, 0.0]) == pytest.approx(math.pi)


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def test_quaternion_error_vectorised_and_errors():
    q0 = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    qe = np.array([_q_axis_angle([0, 0, 1], a) for a in (0.0, 0.2, 0.4)])
    np.testing.assert_allclose(quaternion_error(q0, qe), [0.0, 0.2, 0.4], atol=1e-7)
    with pytest.raises(DataError, match="zero quaternion"):
        quaternion_error([0.0, 0.0, 0.0, 0.0], q0[0])
    with pytest.raises(DataError, match=r"\(\.\.\., 4\)"):
        quaternion_error([1.0, 0.0, 0.0], [1.0, 0.0, 0.0])


def test_normalized_quaternion_error():
    # 0.394 rad / 0.788 rad = 50 %
    assert normalized_quaternion_error(0.394, 0.788) == pytest.approx(50.0)
    np.testing.assert_allclose(normalized_quaternion_error([0.0, 0.788], 0.788), [0.0, 100.0])
    with pytest.raises(RangeError, match="theta_max"):
        normalized_quaternion_error(0.1, -1.0)


# ----------------------------------------------------------------- step response
TAU = 0.7


def _first_order(t):
    return 1.0 - np.exp(-t / TAU)


def test_first_order_rise_and_settling():
    t = np.linspace(0.0, 10 * TAU, 5001)
    r = step_response_times(t, _first_order(t), 0.0, 1.0)
    # 10 % at -tau ln 0.9, 90 % at tau ln 10 -> tau ln 9
    assert r.rise_time == pytest.approx(TAU * math.log(9.0), rel=1e-3)
    # |y - 1| = exp(-t/tau) = 0.05 -> t = tau ln 20
    assert r.settling_time == pytest.approx(TAU * math.log(20.0), rel=1e-3)


def test_first_order_scaled_offset_and_falling():
    # y from 2 to -1 (falling step of size 3), starting at t = 5 s: same times
    t = 5.0 + np.linspace(0.0, 10 * TAU, 5001)
    y = 2.0 - 3.0 * _first_order(t - 5.0)
    r = step_response_times(t, y, 2.0, -1.0)
    assert r.rise_time == pytest.approx(TAU * math.log(9.0), rel=1e-3)
    assert r.settling_time == pytest.approx(TAU * math.log(20.0), rel=1e-3)
    assert r.t_rise_start == pytest.approx(5.0 - TAU * math.log(0.9), rel=1e-3)


def test_vector_response_uses_distance_fraction():
    # straight-line motion from (0,0,0) to (0.03, 0.04, 0) m along a first-order profile:
    # the covered distance fraction is the scalar first-order response
    t = np.linspace(0.0, 10 * TAU, 5001)
    target = np.array([0.03, 0.04, 0.0])
    y = _first_order(t)[:, None] * target
    r = step_response_times(t, y, np.zeros(3), target)
    assert r.rise_time == pytest.approx(TAU * math.log(9.0), rel=1e-3)
    assert r.settling_time == pytest.approx(TAU * math.log(20.0), rel=1e-3)


def test_hand_computed_samples():
    # y = [0, 0.5, 1, 1, 1] at t = [0, 1, 2, 3, 4]: 10 % at t = 0.2, 90 % at t = 1.8
    # -> rise 1.6 s; |y - 1| <= 0.05 first holds (interpolated) at t = 1.9, never left
    r = step_response_times([0, 1, 2, 3, 4], [0, 0.5, 1, 1, 1], 0.0, 1.0)
    assert r.rise_time == pytest.approx(1.6)
    assert r.settling_time == pytest.approx(1.9)
    # overshoot to 1.2 at t = 2 then back to 1 at t = 3: |y - 1| = 0.2 at t = 2,
    # 0 at t = 3 -> leaves the band for the last time at 2 + 0.15/0.2 = 2.75 s
    r = step_response_times([0, 1, 2, 3, 4], [0, 0.5, 1.2, 1, 1], 0.0, 1.0)
    assert r.settling_time == pytest.approx(2.75)


def test_never_rises_or_settles_gives_nan():
    t = np.linspace(0.0, 1.0, 11)
    # reaches only 50 %: rise time and settling time undefined
    r = step_response_times(t, 0.5 * t, 0.0, 1.0)
    assert math.isnan(r.rise_time) and math.isnan(r.settling_time)
    # rises, but oscillates out of the band at the last sample: rise defined, settling NaN
    y = np.where(t < 0.5, 2 * t, 1.0)
    y[-1] = 1.2
    r = step_response_times(t, y, 0.0, 1.0)
    assert not math.isnan(r.rise_time) and math.isnan(r.settling_time)
    # inside the band all along: settling time 0
    r = step_response_times(t, np.full_like(t, 0.99), 0.0, 1.0)
    assert r.settling_time == 0.0


def test_step_response_input_errors():
    with pytest.raises(RangeError, match="zero step"):
        step_response_times([0, 1], [0, 0], 1.0, 1.0)
    with pytest.raises(DataError, match="increasing"):
        step_response_times([0, 0], [0, 1], 0.0, 1.0)
    with pytest.raises(DataError, match="samples"):
        step_response_times([0, 1, 2], [0, 1], 0.0, 1.0)
    with pytest.raises(RangeError, match="rise"):
        step_response_times([0, 1], [0, 1], 0.0, 1.0, rise=(0.9, 0.1))
