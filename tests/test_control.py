"""Controllers: estimator, inverse table, limiter, PD, force estimation, the safe-state loop."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocm.calibration.hall import fit_hall
from ocm.control.estimator import Estimator
from ocm.control.force_estimation import tool_force
from ocm.control.inverse import Box, InverseTable
from ocm.control.loop import SafetyParams, run
from ocm.control.openloop import OpenLoopController
from ocm.control.pd import Gains, PDController
from ocm.control.reference import configuration_reference, position_reference
from ocm.errors import DataError, RangeError
from ocm.plant import Limiter, Measurement, PressureLimits
from ocm.robot import kinematics as kin
from ocm.robot.segment import RobotModel, bending_from_quaternion, lengths_to_su, su_to_quaternion, tool_position
from ocm.twin.plant import DigitalTwin, TwinConfig
from ocm.twin.sensors import SensorFaults


@pytest.fixture(scope="module")
def model():
    return RobotModel("paper")


@pytest.fixture(scope="module")
def calibrations():
    V, L = DigitalTwin("paper", TwinConfig(), 0).hall_calibration_data()
    return [fit_hall(V[i], L[i]) for i in range(3)]


@pytest.fixture(scope="module")
def hold_ref(model):
    """A 3 s reference holding a bent configuration (after a 1 s ramp from rest)."""
    t = np.arange(300) * 0.01
    rest = model.equilibrium(np.zeros(3)).su
    target = np.array([0.245, 0.15, -0.1])
    a = np.clip(t / 1.0, 0, 1)[:, None]
    return configuration_reference(model, t, rest + a * (target - rest), lead_s=0.1, limits=TwinConfig().limits)


@pytest.fixture(scope="module")
def table(model, hold_ref):
    lo = hold_ref.su.min(0) - np.array([0.04, 0.45, 0.45])
    hi = hold_ref.su.max(0) + np.array([0.04, 0.45, 0.45])
    return InverseTable(model, Box(tuple(lo), tuple(hi)))


def _pd(model, calibrations, table, gains=Gains(), limits=TwinConfig().limits):
    return PDController(Estimator(calibrations, model.geometry), table, gains, limits, 0.01)


# ----------------------------------------------------------------------------- estimator

def test_estimator_kinematics_match_the_robot_kinematics(model):
    g = model.geometry
    rng = np.random.default_rng(1)
    for _ in range(20):
        l = 0.22 + 0.03 * rng.standard_normal(3)
        su = lengths_to_su(l, g.directions, g.d)
        assert np.allclose(su, kin.lengths_to_su(l, g.d, g.gamma1), atol=1e-14)
        T = kin.chain_transform([l], g.d, g.gamma1, base=model.base)
        assert np.allclose(tool_position(su, g), T[:3, 3], atol=1e-12)
        q = su_to_quaternion(su)
        assert np.allclose(kin.quaternion_angle_error(q, kin.rotation_to_quaternion(
            kin.segment_transform_from_lengths(l, g.d, g.gamma1)[:3, :3])), 0.0, atol=1e-9)
        assert np.allclose(bending_from_quaternion(q), su[1:], atol=1e-12)
    assert lengths_to_su((0.2, 0.2, 0.2), g.directions, g.d) == (0.2, 0.0, 0.0)


def test_estimator_rejects_bad_sensors(model, calibrations):
    est = Estimator(calibrations, model.geometry)
    with pytest.raises(DataError, match="Hall sensor 2"):
        est.update(Measurement(0.0, 1, hall_V=np.array([3.0, np.nan, 3.0])))
    with pytest.raises(DataError, match="calibrated range"):
        est.update(Measurement(0.0, 1, hall_V=np.array([3.0, 9.0, 3.0])))
    with pytest.raises(DataError, match="quaternion"):
        est.update(Measurement(0.0, 1, hall_V=np.array([3.0, 3.0, 3.0]), quat_wxyz=np.zeros((1, 4))))


# ----------------------------------------------------------------------------- inverse model

def test_inverse_table_matches_the_exact_inverse(model, table, hold_ref):
    rng = np.random.default_rng(2)
    su = hold_ref.su[rng.integers(0, len(hold_ref), 30)] + rng.uniform(-1, 1, (30, 3)) * [0.01, 0.05, 0.05]
    P, ok, _ = model.pressures_for(su)
    inner = ok & (P.min(axis=1) > 300.0)  # away from the kink where the table clips at 0 Pa
    assert inner.sum() > 10
    for s, p in zip(su[inner].tolist(), P[inner]):
        q, sat = table(*s, 0.0)
        assert np.allclose(q, p, atol=50.0) and not sat  # Pa: one regulator quantum


def test_command_limiter_clamps_rate_and_nan():
    lim = Limiter(PressureLimits(max_Pa=10e3, rate_Pa_per_s=1e5), 3)
    p, clipped = lim.step((5e3, -1.0, float("nan")), 0.01)
    assert p == (1e3, 0.0, 0.0) and clipped
    p, _ = lim.step((5e3, 100.0, 200.0), 0.01)
    assert p == (2e3, 100.0, 200.0)
    assert lim.clipped == 2  # both commands were changed


def test_plant_side_limiter_rate_limits_the_first_command_too():
    lim = Limiter(PressureLimits(max_Pa=10e3, rate_Pa_per_s=1e5), 3, t0=0.0)
    np.testing.assert_allclose(lim((9e3, 9e3, 9e3), 0.02), [2e3, 2e3, 2e3])
    held = Limiter(PressureLimits(max_Pa=10e3), 3)  # no start time: the first call is held
    np.testing.assert_allclose(held((9e3, 0.0, 5e3), 5.0), [0.0, 0.0, 0.0])


# ----------------------------------------------------------------------------- force estimation

def test_tool_force_recovers_a_model_consistent_load(model):
    P = np.array([[2.5e3, 1.5e3, 2.0e3], [3e3, 3e3, 1e3]])
    for w in (0.5, 1.5):
        eq = model.equilibrium(P, 0.0, w * model.down)
        w_hat, resid = tool_force(model, eq.lengths, P)
        assert np.allclose(w_hat, w, atol=0.05)
        assert np.all(resid < 0.05)


# ----------------------------------------------------------------------------- references

def test_unreachable_trajectory_is_refused_before_running(model):
    t = np.arange(100) * 0.01
    xyz = np.stack([0.2 * np.ones(100), np.zeros(100), -0.24 * np.ones(100)], -1)  # 200 mm sideways
    with pytest.raises(RangeError, match="not reachable at t = 0.000 s"):
        position_reference(model, t, xyz, limits=TwinConfig().limits)
    above = np.stack([np.zeros(100), np.zeros(100), 0.05 * np.ones(100)], -1)  # above the base
    with pytest.raises(RangeError, match="not reachable"):
        position_reference(model, t, above)


# ----------------------------------------------------------------------------- loop and safety

def test_closed_loop_holds_the_target(model, calibrations, table, hold_ref):
    tw = DigitalTwin("paper", TwinConfig(), 0)
    res = run(tw, _pd(model, calibrations, table), hold_ref)
    assert res.completed, res.message
    err = np.linalg.norm(tw.truth.at(res.log["t"][-50:])["position"] - hold_ref.position[-50:], axis=1)
    assert err.max() < 2e-3


def test_nan_measurement_ends_vented(model, calibrations, table, hold_ref):
    tw = DigitalTwin("paper", TwinConfig(faults=SensorFaults(nan_from_s=1.5)), 0)
    res = run(tw, _pd(model, calibrations, table), hold_ref)
    assert res.status == "tripped" and res.kind == "sensor"
    assert "non-finite measurement" in res.message and "vented" in res.message
    assert res.t_trip == pytest.approx(1.5)
    assert tw.setpoint == [0.0, 0.0, 0.0]


def test_stale_sensor_ends_in_a_safe_state(model, calibrations, table, hold_ref):
    tw = DigitalTwin("paper", TwinConfig(faults=SensorFaults(freeze_from_s=1.0)), 0)
    res = run(tw, _pd(model, calibrations, table), hold_ref, SafetyParams(stale_s=0.1))
    assert res.status == "tripped" and res.kind == "stale" and "seq stuck" in res.message
    # frozen at 1.0 s (simulated time); the tick at 1.10 s sees a sample exactly 0.1 s old (not
    # older than the limit) and runs; the next, 1.11 s, trips
    assert res.t_trip == pytest.approx(1.11, abs=1e-9) and res.log["t"][-1] == pytest.approx(1.10, abs=1e-9)
    assert "no new sample for 0.110 s (seq stuck at 101, limit 0.1 s)" in res.message
    held = DigitalTwin("paper", TwinConfig(faults=SensorFaults(freeze_from_s=1.0)), 0)
    res = run(held, _pd(model, calibrations, table), hold_ref, SafetyParams(sensor_fault_action="hold"))
    assert "holding the last good command" in res.message and max(held.setpoint) > 0


def test_unstable_gains_are_detected_and_vented(model, calibrations, table, hold_ref):
    tw = DigitalTwin("paper", TwinConfig(), 0)
    res = run(tw, _pd(model, calibrations, table, Gains(kp=(6.0,) * 3, ki=(30.0,) * 3, kd=(0.0,) * 3)), hold_ref)
    assert res.status == "tripped" and res.kind == "instability" and "vented" in res.message
    assert tw.setpoint == [0.0, 0.0, 0.0]


def test_plant_failure_is_a_safe_state_not_a_crash(model, calibrations, table, hold_ref):
    class Broken(DigitalTwin):
        def read(self):
            if self.time() > 0.5:
                raise OSError("serial port gone")
            return super().read()

    tw = Broken("paper", TwinConfig(), 0)
    res = run(tw, _pd(model, calibrations, table), hold_ref)
    assert res.kind == "error" and "serial port gone" in res.message


class _Recorder(DigitalTwin):
    """A twin that records every command it is sent (before its own limiter)."""

    def send_pressures(self, p_Pa):
        self.sent.append(np.array(p_Pa, dtype=float))
        return super().send_pressures(p_Pa)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kp=st.floats(0.0, 20.0), ki=st.floats(0.0, 100.0), kd=st.floats(0.0, 1.0),
       offset=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)),
       fault=st.sampled_from([None, "nan", "freeze"]), fault_at=st.floats(0.1, 2.5),
       max_kPa=st.floats(3.0, 20.0), open_loop=st.booleans())
def test_pressure_commands_never_leave_the_limits(model, calibrations, hold_ref, kp, ki, kd, offset, fault,
                                                  fault_at, max_kPa, open_loop):
    limits = PressureLimits(max_Pa=max_kPa * 1e3, rate_Pa_per_s=1e5)
    faults = SensorFaults(**({"nan_from_s": fault_at} if fault == "nan" else
                             {"freeze_from_s": fault_at} if fault == "freeze" else {}))
    tw = _Recorder("paper", TwinConfig(limits=limits, faults=faults), 0)
    tw.sent = []
    su = hold_ref.su + np.asarray(offset)  # references anywhere, reachable or not
    ref = dataclasses.replace(hold_ref, su=su, su_ff=su)
    box = Box(tuple(su.min(0) - 0.5), tuple(su.max(0) + 0.5), (3, 5, 5))
    ctrl = (OpenLoopController(limits, 0.01) if open_loop else
            PDController(Estimator(calibrations, model.geometry), InverseTable(model, box), Gains(
                kp=(kp,) * 3, ki=(ki,) * 3, kd=(kd,) * 3, max_correction=(1.0, 5.0, 5.0),
                integral_limit=(1.0, 5.0, 5.0)), limits, 0.01))
    res = run(tw, ctrl, ref)
    cmds = np.array(res.log["p_cmd"]).reshape(-1, 3)
    applied = np.array(res.log["p_applied"]).reshape(-1, 3)
    sent = np.array(tw.sent).reshape(-1, 3)
    for a in (cmds, applied, sent):
        assert np.all(np.isfinite(a))
        assert np.all(a >= limits.min_Pa) and np.all(a <= limits.max_Pa)
    assert np.all(np.abs(np.diff(applied, axis=0)) <= limits.rate_Pa_per_s * 0.01 + 1e-6)
    # the regulator rounds a set-point to its 50 Pa resolution: at most half a step above the limit
    assert np.all(tw.truth.pressure <= limits.max_Pa + 0.5 * TwinConfig().regulator.quantum_Pa + 1e-6)
    if fault is not None and fault_at < 2.8:
        assert res.status == "tripped" and not math.isnan(res.t_trip)


class _Fixed:
    """Estimator stand-in: always the same configuration."""

    def __init__(self, su):
        self.su = su

    def update(self, m):
        from ocm.control.estimator import Estimate

        return Estimate(m.t, m.seq, (0.2, 0.2, 0.2), self.su, (0.0, 0.0, -0.2), (1.0, 0.0, 0.0, 0.0))


def _const_ref(su, n=50):
    t = np.arange(n) * 0.01
    s = np.tile(su, (n, 1))
    from ocm.control.reference import Reference

    return Reference(t=t, su=s, position=np.zeros((n, 3)), quat_base=np.tile([1.0, 0, 0, 0], (n, 1)),
                     tool_force_N=np.zeros(n), su_ff=s, pressures=np.zeros((n, 3)), payload_kg=0.0, lead_s=0.0)


def test_integrator_does_not_wind_up_while_saturated():
    limits = PressureLimits(max_Pa=5e3)

    def table(saturated):
        return lambda S, ux, uy, w: ((1e3, 1e3, 1e3), saturated)

    ref = _const_ref(np.array([0.25, 0.0, 0.0]))
    m = Measurement(0.0, 1, hall_V=np.zeros(3))
    gains = Gains(kp=(0.0,) * 3, ki=(5.0,) * 3, kd=(0.0,) * 3, response_tau_s=0.0)
    free = PDController(_Fixed((0.24, 0.0, 0.0)), table(False), gains, limits, 0.01)
    stuck = PDController(_Fixed((0.24, 0.0, 0.0)), table(True), gains, limits, 0.01)
    for k in range(50):
        free.step(k, m, ref)
        stuck.step(k, m, ref)
    assert free.integral[0] == pytest.approx(50 * 5.0 * 0.01 * 0.01)  # ki e dt per tick
    assert stuck.integral[0] == 0.0  # conditional integration: no growth while saturated
    assert free.integral[1] == 0.0


class _ComputeClock:
    """An injected compute clock: each controller step takes exactly ``steps[k % len]`` s."""

    def __init__(self, *steps: float):
        self.steps, self.calls = steps, 0

    def __call__(self) -> float:
        self.calls += 1
        k = (self.calls - 1) // 2
        return 0.0 if self.calls % 2 else self.steps[k % len(self.steps)]  # (start, end) of step k


def test_deadline_misses_trip_the_loop_at_the_exact_tick(model, calibrations, table, hold_ref):
    """On simulated time (the twin: never late) and an injected compute clock: steps of
    15.625 ms overrun the 10 ms period, and the third consecutive miss (tick 2, t = 20 ms)
    trips; steps of exactly 10 ms do not miss; misses broken by an on-time tick never trip."""
    limits = TwinConfig().limits
    res = run(DigitalTwin("paper", TwinConfig(), 0), OpenLoopController(limits, 0.01), hold_ref,
              SafetyParams(max_deadline_misses=3), clock=_ComputeClock(2.0**-6))
    assert res.kind == "deadline" and res.t_trip == pytest.approx(0.02, abs=1e-12) and res.deadline_misses == 3
    assert res.message.endswith("3 consecutive ticks missed the 10.0 ms deadline (last: compute 15.62 ms, late 0.00 ms)")
    assert res.log["t"].size == 2
    on_time = run(DigitalTwin("paper", TwinConfig(), 0), OpenLoopController(limits, 0.01), hold_ref,
                  SafetyParams(max_deadline_misses=3), clock=_ComputeClock(0.01))
    assert on_time.completed and on_time.deadline_misses == 0
    broken = run(DigitalTwin("paper", TwinConfig(), 0), OpenLoopController(limits, 0.01), hold_ref,
                 SafetyParams(max_deadline_misses=3), clock=_ComputeClock(0.02, 0.02, 0.005))
    assert broken.completed and broken.deadline_misses == 200  # 2 of every 3 of the 300 ticks


def test_growing_error_is_detected():
    from ocm.control.loop import _Watch

    w = _Watch(SafetyParams(error_bound=(1.0, 1.0, 1.0), growth_window_s=0.1, bound_grace_s=100.0),
               PressureLimits(), 0.01)
    reason = None
    for k in range(100):
        reason = reason or w.check(k * 0.01, [0.001 * 2.7 ** (k / 10), 0.0, 0.0], (0.0, 0.0, 0.0))
    assert reason is not None and "growing" in reason
