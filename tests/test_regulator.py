"""Regulator scaling (ocm.hardware.regulator, docs/protocol.md section 10): the host-side
strict maps, the device-side saturating maps, and that each pair inverts the other."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ocm.errors import DesignError, RangeError
from ocm.hardware.regulator import (
    ITV2030,
    RegulatorConfig,
    command_V_to_pressure,
    monitor_V_to_pressure,
    monitor_V_to_pressure_float,
    pressure_to_command_V,
    pressure_to_monitor_V,
)

# --------------------------------------------------------------------------- regulator scaling


def test_pressure_to_command_voltage():
    assert pressure_to_command_V(0.25e6) == pytest.approx(5.0)
    assert pressure_to_command_V(0.0) == 0.0
    assert pressure_to_command_V(0.5e6) == pytest.approx(10.0)
    assert pressure_to_command_V(0.45e6, p_max_Pa=0.9e6, v_max=5.0) == pytest.approx(2.5)
    assert np.allclose(pressure_to_command_V(np.array([0.1e6, 0.2e6])), [2.0, 4.0])


@pytest.mark.parametrize("p_Pa", [-1.0, 0.5e6 + 1.0, math.nan, math.inf, np.array([0.1e6, 0.6e6])])
def test_pressure_outside_the_regulator_range_is_refused(p_Pa):
    with pytest.raises(RangeError, match="0..500000 Pa"):
        pressure_to_command_V(p_Pa)


def test_monitor_voltage_to_pressure():
    assert monitor_V_to_pressure(3.0) == pytest.approx(0.25e6)
    assert monitor_V_to_pressure(1.0) == 0.0
    assert monitor_V_to_pressure(5.0) == pytest.approx(0.5e6)
    assert monitor_V_to_pressure(0.95) == 0.0  # inside the 0.1 V tolerance: clipped
    assert monitor_V_to_pressure(5.05) == pytest.approx(0.5e6)
    assert np.allclose(monitor_V_to_pressure(np.array([2.0, 4.0])), [0.125e6, 0.375e6])


@pytest.mark.parametrize("v", [0.0, 0.85, 5.2, -1.0, math.nan, np.array([3.0, 0.0])])
def test_monitor_voltage_outside_1_to_5_V_is_refused(v):
    with pytest.raises(RangeError, match="1..5 V"):
        monitor_V_to_pressure(v)


def test_scaling_parameters_are_checked():
    with pytest.raises(DesignError):
        pressure_to_command_V(0.1e6, p_max_Pa=0.0)
    with pytest.raises(DesignError):
        monitor_V_to_pressure(3.0, v_lo=5.0, v_hi=1.0)
    with pytest.raises(DesignError):
        monitor_V_to_pressure(3.0, tol_V=-0.1)


# --------------------------------------------------------------------------- inverse pairs

#: A non-default regulator: 0.9 MPa, 0-5 V command, 0.5-4.5 V monitor.
OTHER = RegulatorConfig(p_max_Pa=0.9e6, command_V_max=5.0, monitor_V_lo=0.5, monitor_V_hi=4.5)
ULP_RTOL = 4 * np.finfo(float).eps


@pytest.mark.parametrize("reg", [ITV2030, OTHER], ids=["ITV2030", "other"])
@pytest.mark.parametrize("forward, inverse", [("command_V", "setpoint_Pa"), ("monitor_V", "pressure_Pa")],
                         ids=["command", "monitor"])
@given(fraction=st.floats(0.0, 1.0))
def test_each_pair_inverts_the_other(reg, forward, inverse, fraction):
    """Pa -> V -> Pa and V -> Pa -> V return what went in, to a few ulps, on the whole range."""
    to_V, to_Pa = getattr(reg, forward), getattr(reg, inverse)
    p = fraction * reg.p_max_Pa
    v = to_V(np.array([p]))
    np.testing.assert_allclose(to_Pa(v), [p], rtol=ULP_RTOL, atol=1e-9)
    np.testing.assert_allclose(to_V(to_Pa(v)), v, rtol=ULP_RTOL, atol=1e-15)


def test_non_default_scaling_end_points_and_midpoint():
    # 0.9 MPa over 0-5 V command and 0.5-4.5 V monitor: 0.45 MPa is 2.5 V command, 2.5 V monitor
    assert OTHER.command_V(np.array([0.45e6]))[0] == pytest.approx(2.5)
    assert OTHER.monitor_V(np.array([0.0, 0.45e6, 0.9e6])) == pytest.approx([0.5, 2.5, 4.5])
    assert OTHER.pressure_Pa(np.array([0.5, 2.5, 4.5])) == pytest.approx([0.0, 0.45e6, 0.9e6])
    assert OTHER.setpoint_Pa(np.array([0.0, 2.5, 5.0])) == pytest.approx([0.0, 0.45e6, 0.9e6])


def test_device_side_saturates_where_the_host_side_refuses():
    # a regulator holds 0..p_max whatever its command; its monitor stays in v_lo..v_hi
    assert command_V_to_pressure(np.array([-1.0, 12.0])) == pytest.approx([0.0, 0.5e6])
    assert pressure_to_monitor_V(np.array([-1e3, 0.6e6])) == pytest.approx([1.0, 5.0])
    with pytest.raises(RangeError):
        pressure_to_command_V(0.6e6)
    with pytest.raises(RangeError):
        monitor_V_to_pressure(5.2)
    with pytest.raises(DesignError):
        command_V_to_pressure(1.0, v_max=0.0)
    with pytest.raises(DesignError):
        pressure_to_monitor_V(1.0, v_lo=4.0, v_hi=4.0)


def test_float_path_equals_the_array_path_with_clipping():
    # in range, and inside the tolerance band at both ends (clipped to 0 and p_max)
    monitor = [0.45, 0.49, 4.51, 4.55] + [float(v) for v in np.random.default_rng(1).uniform(0.5, 4.5, 40)]
    floats = [monitor_V_to_pressure_float(v, 0.9e6, 0.5, 4.5) for v in monitor]
    np.testing.assert_array_equal(floats, monitor_V_to_pressure(np.array(monitor), 0.9e6, 0.5, 4.5))
    assert OTHER.pressure_Pa_floats(monitor) == floats
    assert min(floats) == 0.0 and max(floats) == 0.9e6


def test_regulator_config_refuses_an_inverted_monitor_range():
    from ocm.hardware.rig_config import load_rig

    with pytest.raises(DesignError, match="monitor_V_hi"):
        load_rig({"board": {"port": "/dev/null"}, "regulator": {"monitor_V_lo": 4.0, "monitor_V_hi": 2.0}})
