"""The calibrated two-segment robot `two_segment_gripper_fit` and the two-segment statics.

The statics of a chain pass each segment the loads of everything above it (the interaction force
and moment of the paper's Supplemental F). Two reductions to the one-segment robot check them:
with gravity off the upper segment is unloaded, stays straight at its rest length and does not
load the base segment (which then bends exactly as the one-segment robot); with gravity on and
the base columns at one pressure the base segment carries the upper segment's and the tool's
weight as an axial load, as the one-segment robot does with that mass as its payload.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocm.lut import default_lut
from ocm.robot.config import BUILTIN
from ocm.robot.model import Robot
from ocm.robot.workspace import pressure_grid, sweep


@pytest.fixture(scope="module")
def robots():
    two = BUILTIN["two_segment_gripper_fit"]
    one = BUILTIN["paper_fit"]
    return two, one


def test_built_on_the_calibrated_segment(robots):
    two, one = robots
    assert two.n_segments == 2
    for k, seg in enumerate(two.segments):
        assert seg.design == "paper_fit" and seg.spacer_m == one.segments[0].spacer_m
        assert seg.gamma1_rad == pytest.approx(k * math.pi / 3)
    assert two.tool_mass_kg == BUILTIN["two_segment_gripper"].tool_mass_kg


def test_base_segment_sweep_is_not_saturated(robots):
    """The literal-paper two-segment robot sits at a strain stop over 99 % of this sweep; the
    calibrated one nowhere (5 levels of 0-30 kPa on the base segment, the upper one at 0)."""
    ws = sweep(Robot(robots[0], lut=default_lut), pressure_grid(2, 0.0, 30e3, 7.5e3))
    assert ws.saturated.mean() == 0.0
    assert np.ptp(ws.position[:, 0]) > 0.2  # the upper segment amplifies the base's swing


def test_unloaded_upper_segment_reduces_to_one_segment(robots):
    two, one = robots
    g0 = dict(gravity_m_per_s2=(0.0, 0.0, 0.0), tool_mass_kg=0.0, tool_offset_m=(0.0, 0.0, 0.0))
    r2, r1 = Robot(two.replace(**g0), lut=default_lut), Robot(one.replace(**g0), lut=default_lut)
    rng = np.random.default_rng(3)
    P = rng.uniform(0.0, 30e3, (6, 3))
    fk2 = r2.fk(np.concatenate([P, np.zeros((6, 3))], axis=1))
    fk1 = r1.fk(P)
    np.testing.assert_allclose(fk2.su[:, 0], fk1.su[:, 0], atol=1e-9)
    rest = r2.rest_su[1]
    np.testing.assert_allclose(fk2.su[:, 1], np.broadcast_to(rest, (6, 3)), atol=1e-9)
    # the tool point: the one-segment tip pose carried along the straight upper segment
    axis = np.array([kin_axis(q) for q in fk1.quaternion])
    np.testing.assert_allclose(fk2.position, fk1.position + rest[0] * axis, atol=1e-9)


def kin_axis(q):
    """The z axis of the frame with quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def test_upper_segment_weight_is_the_base_segments_axial_load(robots):
    two, one = robots
    r2 = Robot(two, lut=default_lut)
    upper = two.segment_mass(1) + two.tool_mass_kg
    r1 = Robot(one.replace(tool_mass_kg=0.0, payload_kg=upper), lut=default_lut)
    for p in (0.0, 12e3, 30e3):
        fk2 = r2.fk(np.array([p, p, p, 0.0, 0.0, 0.0]))
        fk1 = r1.fk(np.array([p, p, p]))
        assert fk2.su[0, 0] == pytest.approx(fk1.su[0, 0], abs=1e-9)
        assert abs(fk2.su[0, 1]) < 1e-9 and abs(fk2.su[0, 2]) < 1e-9
