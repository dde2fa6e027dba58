"""The twin's sensor suites for any column count and the chain twin's bank of suites.

A suite of C columns draws Hall noise on every column (statistics of many samples: each
column's spread is the configured noise, the columns uncorrelated); a bank of K suites on one
generator gives exactly the samples of the suites sampled in turn (the chain twin's speed-up).
"""

from __future__ import annotations

import numpy as np

from ocm.robot.segment import su_to_quaternion
from ocm.twin.sensors import HallParams, ImuParams, SensorBank, SensorSuite


def test_hall_noise_on_every_column_of_a_five_column_suite():
    hp = HallParams(noise_V=0.01, gain_spread=0.0, offset_spread_V=0.0)  # noise >> ADC quantum 1.2 mV
    s = SensorSuite(5, hp, ImuParams(), np.random.default_rng(4))
    L = np.linspace(0.2, 0.24, 5)
    V = np.array([s.sample(L, (1.0, 0.0, 0.0, 0.0))[0] for _ in range(600)])  # (600, 5)
    assert V.shape == (600, 5)
    mean_expected = hp.offset_V + hp.slope_V_per_m * L
    np.testing.assert_allclose(V.mean(axis=0), mean_expected, atol=5 * hp.noise_V / np.sqrt(600))
    np.testing.assert_allclose(V.std(axis=0), hp.noise_V, rtol=0.15)  # every column noisy, none doubled
    corr = np.corrcoef(V.T)[np.triu_indices(5, 1)]
    assert np.max(np.abs(corr)) < 0.2  # independent draws per column


def test_sensor_bank_equals_the_suites_sampled_in_turn():
    def suites():
        rng = np.random.default_rng(7)
        return [SensorSuite(3, HallParams(), ImuParams(), rng) for _ in range(2)]

    one_by_one, bank = suites(), SensorBank(suites())
    rng = np.random.default_rng(1)
    for _ in range(25):
        L = 0.2 + 0.03 * rng.random(6)
        q = [su_to_quaternion(tuple(v)) for v in (0.2 + 0.02 * rng.standard_normal((2, 3))).tolist()]
        ref = [s.sample(L[3 * k:3 * k + 3], q[k]) for k, s in enumerate(one_by_one)]
        v, quats = bank.sample(L, q)
        np.testing.assert_array_equal(v, np.concatenate([r[0] for r in ref]))
        np.testing.assert_array_equal(np.array(quats), np.array([r[1] for r in ref]))
    np.testing.assert_array_equal(bank.bias, np.array([s.bias for s in one_by_one]))
    np.testing.assert_array_equal(bank.suites[1].bias, bank.bias[1])  # the suites see the bank's state


def test_hall_voltage_floats_equals_the_array_form():
    from ocm.twin.sensors import hall_voltage, hall_voltage_floats

    hp = HallParams(adc_bits=10)
    rng = np.random.default_rng(3)
    l = np.concatenate([0.2 + 0.05 * rng.random(200), [-1.0, 1.0]])  # the last two clip at 0 V and the top
    gain, off, noise = 1 + 0.05 * rng.standard_normal(202), 7.3 + 0.1 * rng.standard_normal(202), 0.002 * rng.standard_normal(202)
    ref = hall_voltage(l, gain, off, hp, noise)
    got = hall_voltage_floats(l.tolist(), (gain * hp.slope_V_per_m).tolist(), off.tolist(), noise.tolist(), hp)
    np.testing.assert_array_equal(np.array(got), ref)
    assert ref[-2] == hp.adc_range_V - hp.adc_quantum_V and ref[-1] == 0.0
