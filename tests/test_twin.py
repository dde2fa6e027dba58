"""Digital twin: regulators, mechanics, mismatch, sensors and the Plant behind them."""

import math

import numpy as np
import pytest

from ocm.calibration.hall import fit_hall
from ocm.errors import DesignError
from ocm.plant import Plant, PressureLimits
from ocm.twin.mechanics import LoadSchedule, MechanicsParams, relax_step
from ocm.twin.mismatch import MismatchParams, draw, play_step, true_design
from ocm.twin.plant import DigitalTwin, TwinConfig
from ocm.twin.regulator import RegulatorParams, quantise, regulator_step
from ocm.twin.sensors import HallParams, ImuParams, SensorSuite, hall_calibration_data, hall_voltage, imu_quaternion

# ----------------------------------------------------------------------------- regulator

def test_regulator_quantises_and_clips():
    p = RegulatorParams(quantum_Pa=50.0, max_Pa=0.5e6)
    assert quantise(1234.0, p) == 1250.0
    assert quantise(-10.0, p) == 0.0
    assert quantise(1e9, p) == 0.5e6


def test_regulator_first_order_and_rate_limit():
    p = RegulatorParams(tau_s=0.1, rate_Pa_per_s=1e9, quantum_Pa=1.0)
    x = 0.0
    for _ in range(10):
        x = regulator_step(x, 1000.0, 0.01, p)
    assert x == pytest.approx(1000.0 * (1 - math.exp(-1.0)), rel=1e-9)
    slow = RegulatorParams(tau_s=0.01, rate_Pa_per_s=1e4, quantum_Pa=1.0)
    assert regulator_step(0.0, 1e5, 0.01, slow) == pytest.approx(100.0)


def test_regulator_params_validated():
    with pytest.raises(DesignError, match="tau_s"):
        RegulatorParams(tau_s=0.0)


# ----------------------------------------------------------------------------- mechanics

def test_relax_step_matches_second_order_and_converges():
    m = MechanicsParams(f_n_Hz=2.0, zeta=0.5)
    phi = m.transition(0.001)
    l, v = 0.0, 0.0
    ls = []
    for _ in range(3000):
        l, v = relax_step(l, v, 1.0, phi)
        ls.append(l)
    w = 2 * math.pi * 2.0
    wd = w * math.sqrt(1 - 0.25)
    t = 0.5
    exact = 1 - math.exp(-0.5 * w * t) * (math.cos(wd * t) + 0.5 * w / wd * math.sin(wd * t))
    assert ls[499] == pytest.approx(exact, abs=1e-9)
    assert ls[-1] == pytest.approx(1.0, abs=1e-6)
    assert max(ls) > 1.05  # underdamped: overshoot


def test_load_schedule_breakpoints_and_validation():
    t, w = LoadSchedule.vertical_ramp(1.0, 3.0, 0.5, 1.5).along_gravity((0, 0, -9.81))
    assert t == [1.0, 3.0] and w == pytest.approx([0.5, 1.5])
    assert LoadSchedule.constant(0.1).along_gravity((0, 0, -9.81))[1] == pytest.approx([0.981])
    with pytest.raises(DesignError, match="increasing"):
        LoadSchedule((0.0, 0.0), (0.0, 0.0), ((0, 0, 0), (0, 0, 0)))
    with pytest.raises(DesignError, match="payload"):
        LoadSchedule.constant(-1.0)


# ----------------------------------------------------------------------------- mismatch

def test_play_operator_band():
    h, travel = 0.002, 0.01
    z, x, out = 0.0, 0.0, []
    for dx in [0.001] * 100 + [-0.001] * 100:
        z = play_step(z, dx, h, travel)
        x += dx
        out.append(x - z)
    assert z == pytest.approx(-h, rel=1e-3)  # after a long fall the output leads by h
    up_at_half = out[49]
    down_at_half = out[149]
    assert up_at_half < 0.05 < down_at_half  # loading below, unloading above the input
    assert play_step(0.3, 0.1, 0.0, 1.0) == 0.0


def test_mismatch_draw_reproducible_and_design_perturbed(paper_design):
    p = MismatchParams()
    a = draw(p, 3, np.random.default_rng(5))
    b = draw(p, 3, np.random.default_rng(5))
    assert np.array_equal(a.l0_scale, b.l0_scale) and a.area_scale.shape == (3, 3)
    d = true_design(paper_design, p)
    assert d.k_b_N_per_m == pytest.approx(paper_design.k_b_N_per_m * p.k_b_scale)
    assert true_design(paper_design, MismatchParams.none()) is paper_design
    with pytest.raises(DesignError):
        MismatchParams(hysteresis=1.5)


@pytest.fixture(scope="module")
def paper_design():
    from ocm.design import PAPER

    return PAPER


# ----------------------------------------------------------------------------- sensors

def test_hall_voltage_linear_quantised_and_calibratable():
    hp = HallParams()
    v = hall_voltage(np.array([0.15, 0.2]), 1.0, hp.offset_V, hp, 0.0)
    q = hp.adc_quantum_V
    assert np.allclose(v / q, np.round(v / q))
    assert (v[1] - v[0]) == pytest.approx(hp.slope_V_per_m * 0.05, abs=2 * q)
    s = SensorSuite(3, hp, ImuParams(), np.random.default_rng(0))
    V, L = hall_calibration_data(s, np.linspace(0.14, 0.28, 12))
    cal = fit_hall(V[1], L[1])
    assert cal.coefficients[1] == pytest.approx(1.0 / (s.gain[1] * hp.slope_V_per_m), rel=1e-3)
    assert cal.residual_rms_m < 1e-4


def test_the_bench_calibration_reads_the_whole_stroke_inside_the_adc_range():
    """Over a column's stroke (its OCMs' strain limits, `paper_fit`) no Hall reading of the bench
    calibration sits at an ADC rail, so the fitted slope is the sensor's own and the calibration reads
    the lengths back to 0.1 mm: for the sensors of seeds 0-19, drawn as DigitalTwin draws them (the
    seed's second stream). (At the old 7.3 V offset seed 0's sensors 2 and 3, gains 0.90 and 0.83,
    saturated at the short end: slopes 7 % off, 2 mm of error at a 255 mm column.)"""
    from ocm.robot.config import load_robot

    robot = load_robot("paper_fit")
    seg, d = robot.segments[0], robot.designs[0]
    stroke = seg.floors * (d.l0_m * (1 + np.array([d.strain_min, d.strain_max])) + seg.spacer_m)
    hp = HallParams()
    for seed in range(20):
        s = SensorSuite(3, hp, ImuParams(), np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[1]))
        V, L = hall_calibration_data(s, np.linspace(*stroke, 12))
        assert V.min() > 0.2 and V.max() < hp.adc_range_V - 0.2, seed
        for i in range(3):
            cal = fit_hall(V[i], L[i])
            assert cal.coefficients[1] == pytest.approx(1.0 / (s.gain[i] * hp.slope_V_per_m), rel=2e-3)
            lengths = np.linspace(*stroke, 7)
            v = s.offset_V[i] + s.gain[i] * hp.slope_V_per_m * lengths
            assert np.abs(np.polynomial.polynomial.polyval(v, cal.coefficients) - lengths).max() < 1e-4


def test_imu_quaternion_is_unit_and_small_rotation():
    q = np.array(imu_quaternion((1.0, 0.0, 0.0, 0.0), (0.01, 0.0, 0.0)))
    assert np.linalg.norm(q) == pytest.approx(1.0)
    assert 2 * math.atan2(np.linalg.norm(q[1:]), q[0]) == pytest.approx(0.01)


# ----------------------------------------------------------------------------- the twin as a Plant

@pytest.fixture(scope="module")
def twin_factory():
    def make(**kw):
        seed = kw.pop("seed", 0)
        load = kw.pop("load", None)
        return DigitalTwin("paper", TwinConfig(**kw), seed, load)

    return make


def _run(tw, p, seconds):
    tw.send_pressures(np.asarray(p, float))
    t0 = tw.time()
    for k in range(1, int(round(seconds * 100)) + 1):
        tw.wait_until(t0 + k * 0.01)
    return tw.read()


def test_twin_is_a_plant_and_reproducible(twin_factory):
    a, b, c = twin_factory(seed=1), twin_factory(seed=1), twin_factory(seed=2)
    assert isinstance(a, Plant)
    ma, mb, mc = (_run(x, [2e3, 1e3, 0.0], 0.5) for x in (a, b, c))
    assert np.array_equal(ma.hall_V, mb.hall_V) and np.array_equal(ma.quat_wxyz, mb.quat_wxyz)
    assert not np.array_equal(ma.hall_V, mc.hall_V)
    assert ma.seq == 51 and ma.t == pytest.approx(0.5)
    assert a.truth.t.size == 51 and a.truth.position.shape == (51, 3)


def test_twin_without_mismatch_settles_at_the_model_equilibrium(twin_factory):
    from ocm.robot.segment import RobotModel

    tw = twin_factory(mismatch=MismatchParams.none())
    _run(tw, [3e3, 1e3, 0.5e3], 3.0)
    eq = RobotModel("paper").equilibrium(tw.truth.pressure[-1])
    assert np.allclose(tw.truth.lengths[-1], eq.lengths, atol=2e-4)
    assert np.allclose(tw.truth.position[-1], eq.position, atol=5e-4)


def test_paper_fit_twin_covers_the_paper_range_and_settles_at_the_model_equilibrium():
    """The default limit and equilibrium grid reach the paper's 30 kPa regime of paper_fit."""
    from ocm.robot.segment import RobotModel

    assert TwinConfig().limits.max_Pa >= 30e3
    tw = DigitalTwin("paper_fit", TwinConfig(mismatch=MismatchParams.none()), 0)
    assert tw.table.p_top >= 30e3  # no saturation below the limit without mismatch
    _run(tw, [28e3, 12e3, 2e3], 3.0)
    eq = RobotModel("paper_fit").equilibrium(tw.truth.pressure[-1])
    assert not eq.saturated and np.allclose(tw.truth.lengths[-1], eq.lengths, atol=2e-4)
    assert np.allclose(tw.truth.position[-1], eq.position, atol=5e-4)


def test_twin_mismatch_moves_the_equilibrium(twin_factory):
    from ocm.robot.segment import RobotModel

    tw = twin_factory()
    _run(tw, [3e3, 1e3, 0.5e3], 3.0)
    eq = RobotModel("paper").equilibrium(tw.truth.pressure[-1])
    assert np.linalg.norm(tw.truth.position[-1] - eq.position) > 1e-3


def test_twin_enforces_limits_and_vents(twin_factory):
    tw = twin_factory(limits=PressureLimits(max_Pa=8e3, rate_Pa_per_s=1e5))
    applied = tw.send_pressures(np.array([1e6, -5.0, np.nan]))
    assert np.all(applied >= 0) and np.all(applied <= 8e3)
    _run(tw, [8e3, 8e3, 8e3], 1.0)
    assert np.all(tw.truth.pressure[-1] <= 8e3 + 1e-9)
    tw.vent()
    for _ in range(1, 101):
        tw.wait_until(tw.time() + 0.01)
    assert np.all(tw.truth.pressure[-1] < 50.0)


def test_twin_faults_nan_and_freeze(twin_factory):
    from ocm.twin.sensors import SensorFaults

    tw = twin_factory(faults=SensorFaults(nan_from_s=0.2))
    assert np.all(np.isnan(_run(tw, [1e3] * 3, 0.3).hall_V))
    tw = twin_factory(faults=SensorFaults(freeze_from_s=0.2))
    m = _run(tw, [1e3] * 3, 0.5)
    assert m.seq == 21 and m.t == pytest.approx(0.2)


def test_twin_follows_a_load_ramp(twin_factory):
    tw = twin_factory(load=LoadSchedule.vertical_ramp(0.5, 1.5, 0.0, 2.0))
    _run(tw, [2e3] * 3, 2.0)
    w = tw.truth.tool_load_N
    assert w[0] == 0.0 and w[50] == pytest.approx(0.0) and w[75] == pytest.approx(0.5)
    assert w[100] == pytest.approx(1.0) and w[150] == pytest.approx(2.0) and w[-1] == pytest.approx(2.0)
    assert tw.truth.su[-1, 0] > tw.truth.su[40, 0] + 5e-3


def test_twin_rejects_lateral_loads():
    with pytest.raises(DesignError, match="along gravity"):
        DigitalTwin("paper", TwinConfig(), 0, LoadSchedule.constant(0.0, (0.1, 0.0, 0.0)))


def test_twin_payload_stretches_it(twin_factory):
    light, heavy = twin_factory(), twin_factory(load=LoadSchedule.constant(0.25))
    for tw in (light, heavy):
        _run(tw, [2e3] * 3, 2.0)
    assert heavy.truth.su[-1, 0] > light.truth.su[-1, 0] + 5e-3
    assert heavy.truth.position[-1, 2] < light.truth.position[-1, 2]


def test_twin_settle_jumps_to_the_static_state(twin_factory):
    a, b = twin_factory(), twin_factory()
    _run(a, [2e3, 1e3, 0.0], 4.0)
    b.send_pressures(np.array([2e3, 1e3, 0.0]))
    b.settle(4.0)
    assert b.time() == pytest.approx(4.0)
    assert np.allclose(a.truth.lengths[-1], b.truth.lengths[-1], atol=2e-4)
