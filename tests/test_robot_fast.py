"""The compiled production path of the manipulator model (ocm.robot.fast, fast_ik) against the numpy
reference of the same equations (tests/robot_oracle.py).

FK, IK, pressures_for, column forces and the payload check must give the same answers. Uses a
coarse LUT (built in about a second): the comparison is between the two implementations on the
same tables, not of the tables' accuracy.
"""

from __future__ import annotations

import numpy as np
import pytest

from ocm.design import PAPER
from ocm.errors import RangeError
from ocm.robot import fast
from ocm.robot import statics as st
from ocm.robot.config import BUILTIN
from ocm.robot.model import Robot
from ocm.robot.workspace import pressure_grid, sweep
from robot_oracle import Reference, coarse_lut


@pytest.fixture(scope="module")
def lut():
    return coarse_lut(PAPER)


def _pair(config, lut):
    robot = Robot(config, lut=lut)
    return robot, Reference(robot)


def _close(a, b, tol, rel=False):
    a, b = np.asarray(a), np.asarray(b)
    scale = max(1.0, float(np.abs(b).max())) if rel else 1.0
    assert a.shape == b.shape and np.abs(a - b).max(initial=0.0) <= tol * scale, np.abs(a - b).max()


def _close_q(a, b):
    """Quaternions equal up to the sign where w = 0 to rounding (a rotation by pi: the hanging robot)."""
    s = np.where(np.sum(a * b, axis=-1) < 0, -1.0, 1.0)[..., None]
    _close(a, s * b, 1e-9)


def _same_fk(a, b):
    _close(a.position, b.position, 1e-9)
    _close(a.su, b.su, 1e-9)
    _close(a.lengths, b.lengths, 1e-9)
    _close(a.transform, b.transform, 1e-9)
    for fa, fb in zip(a.forces, b.forces):
        _close(fa, fb, 1e-9, rel=True)
    for ea, eb in zip(a.strains, b.strains):
        _close(ea, eb, 1e-9)
    assert np.array_equal(a.saturated, b.saturated)
    _close_q(a.quaternion, b.quaternion)
    _close(a.jacobian_z, b.jacobian_z, 1e-7, rel=True)  # both analytic; at solutions 1e-12 apart
    _close(a.dG_dP, b.dG_dP, 1e-7 * np.abs(b.dG_dP).max())


# ----------------------------------------------------------------------------- LUT tables
def test_hermite_tables_is_a_read_only_view(lut):
    tables = lut.hermite_tables()
    lo, step, n, coef = tables["strain_inverse"]
    assert len(lo) == len(step) == len(n) == 2 and coef.shape == (int(np.prod(np.array(n) - 1)), 16)
    assert not coef.flags.writeable and np.shares_memory(coef, lut._t["strain_inverse"].coef)


# ----------------------------------------------------------------------------- load geometry
@pytest.mark.parametrize("name", ["paper", "tilted"])
def test_one_segment_loads_equal_the_frame_chain(name):
    cfg = BUILTIN["paper"]
    if name == "tilted":
        cfg = cfg.replace(tool_offset_m=(0.01, -0.02, 0.03), base_rpy_rad=(0.3, -0.2, 1.0), name="tilted")
    robot = Robot(cfg, lut=coarse_lut)
    rng = np.random.default_rng(1)
    N = 100
    z = np.stack([rng.uniform(0.15, 0.3, N), rng.normal(size=N) * 0.6, rng.normal(size=N) * 0.6], -1)[:, None, :]
    z[0, 0, 1:] = 0.0  # straight
    z[1, 0, 1:] = 1.5  # beyond the series range of the bending functions
    fe, me, mt = rng.normal(size=(N, 3)), rng.normal(size=(N, 3)) * 0.1, rng.uniform(0, 1, N)
    chain = st._loads_batch(z, mt, fe, me, robot._sg, robot._fr, True, True)
    one = st._loads_batch(z, mt, fe, me, robot._sg, robot._fr, True, False)
    _close(one[0], chain[0], 1e-13, rel=True)
    _close(one[1], chain[1], 1e-13, rel=True)


def test_load_derivatives_match_central_differences():
    robot = Reference(Robot("two_segment_gripper", lut=coarse_lut))
    rng = np.random.default_rng(2)
    z = np.stack([rng.uniform(0.2, 0.3, (20, 2)), rng.normal(size=(20, 2)) * 0.4, rng.normal(size=(20, 2)) * 0.4], -1)
    fe, me = rng.normal(size=3), rng.normal(size=3) * 0.1
    loads = robot._loads(z, 0.3, fe, me, jac=True)
    h = 1e-6
    for q in range(6):
        dz = np.zeros(6)
        dz[q] = h
        a = robot._loads(z + dz.reshape(2, 3), 0.3, fe, me)
        b = robot._loads(z - dz.reshape(2, 3), 0.3, fe, me)
        for k in range(2):
            _close(loads.dFz[k][..., q], (a.Fz[k] - b.Fz[k]) / (2 * h), 1e-7)
            _close(loads.dM[k][..., q], (a.M[k] - b.M[k]) / (2 * h), 1e-7)


# ----------------------------------------------------------------------------- FK
@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_compiled_fk_equals_numpy_fk(lut, name):
    fast_robot, numpy_robot = _pair(BUILTIN[name], lut)
    rng = np.random.default_rng(3)
    n = 3 * fast_robot.K
    P = rng.uniform(0, 6000, (60, n))
    fe, me, mass = rng.normal(size=(60, 3)) * 0.2, rng.normal(size=(60, 3)) * 0.005, rng.uniform(0, 0.2, 60)
    for kw in (dict(payload_kg=0.1), dict(payload_kg=mass, f_ext=fe, m_ext=me), dict(f_ext=fe[0])):
        _same_fk(fast_robot.fk(P, saturate=True, **kw), numpy_robot.fk(P, saturate=True, **kw))
    one = dict(payload_kg=0.05)
    _same_fk(fast_robot.fk(P[7], saturate=True, **one), numpy_robot.fk(P[7], saturate=True, **one))
    start = numpy_robot.fk(P[:5], saturate=True).su  # a warm start (the controllers' z0)
    _same_fk(fast_robot.fk(P[:5] + 50.0, saturate=True, z0=start), numpy_robot.fk(P[:5] + 50.0, saturate=True, z0=start))


@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_compiled_pressure_jacobian_equals_numpy(lut, name):
    """Robot.jacobian (fast.jacobian_batch: the passive terms' central differences added to the exact
    load derivatives) against the reference's, which differentiates its own numpy map."""
    robot, ref = _pair(BUILTIN[name], lut)
    P = np.array([1500.0, 400.0, 900.0, 300.0, 1100.0, 700.0])[:3 * robot.K]
    kw = dict(payload_kg=0.1, f_ext=[0.05, -0.1, 0.0])
    a, b = robot.jacobian(P, **kw), ref.jacobian(P, **kw)
    _close(a, b, 1e-6 * np.abs(b).max())
    batch = robot.jacobian(np.stack([P, P * 0.5]), **kw)
    _close(batch[0], a, 1e-15 * np.abs(a).max())


def test_compiled_workspace_equals_numpy_and_threaded_equals_serial(lut):
    fast_robot, numpy_robot = _pair("paper", lut)
    grid = np.ascontiguousarray(pressure_grid()[::3])  # 1366 points: the threaded kernel (contiguous, as Robot.fk passes them)
    a, b = sweep(fast_robot, grid, payload_kg=0.25), sweep(numpy_robot, grid, payload_kg=0.25)
    _close(a.position, b.position, 1e-9)
    _close(a.tilt, b.tilt, 1e-9)
    assert np.array_equal(a.saturated, b.saturated)
    B, LM = fast_robot._tables
    args = (grid, np.array([0.25]), np.zeros((1, 3)), np.zeros((1, 3)), fast_robot._rest.reshape(1, 1, 3), True,
            1e-9, 40, fast_robot._sg, fast_robot._fr, B, LM, fast_robot.base, 0.0, 40e3)
    serial, threaded = fast.fk_batch(*args), fast.fk_run(*args, parts=7)
    assert all(np.array_equal(x, y) for x, y in zip(serial, threaded))
    assert len(serial) == len(threaded) == 11


def test_fk_errors_name_what_is_wrong(lut):
    robot = Robot("paper", lut=lut)
    for call, message in (
            (lambda r: r.fk([20000.0, 0.0, 0.0]), r"column 1 floor \d would reach strain .* outside the operating"),
            (lambda r: r.fk([0.0, 0.0, 0.0], payload_kg=3.0), "payload 3 kg is beyond what robot 'paper' can hold"),
            (lambda r: r.fk([1000.0, -5.0, 0.0]), r"pressure -5 Pa of segment 1 column 2 is outside the regulator range"),
            (lambda r: r.fk([np.nan, 0.0, 0.0], payload_kg=-1.0), "pressure nan Pa of segment 1 column 1"),  # pressures first
            (lambda r: r.fk([0.0, 0.0, 0.0], f_ext=[0.0, 0.0, -30.0]), "beyond what robot 'paper' can hold"),
            (lambda r: r.fk([0.0, 0.0, 0.0], f_ext=[1.0, 0.0]), r"f_ext has shape \(2,\)"),
            (lambda r: r.fk([1000.0, 0.0]), r"pressures have shape \(2,\): expected \(\.\.\., 3\)"),
            (lambda r: r.fk([[0.0, 0.0, 0.0], [9000.0, 0.0, 0.0]]), "at batch index 1")):
        with pytest.raises(RangeError, match=message):
            call(robot)


# ----------------------------------------------------------------------------- IK
def test_compiled_ik_equals_numpy_ik(lut):
    fast_robot, numpy_robot = _pair("paper", lut)
    rng = np.random.default_rng(4)
    targets = fast_robot.fk(rng.uniform(0, 5000, (80, 3)), payload_kg=0.2, saturate=True).position
    targets[::4] += rng.normal(size=(20, 3)) * 0.03  # some unreachable
    targets[5] = [0.0, 0.0, 0.3]  # no arc reaches it
    for kw in (dict(payload_kg=0.2), dict(f_ext=[0.1, -0.2, 0.0], m_ext=[0.0, 0.01, 0.0])):
        a, b = fast_robot.ik(targets, strict=False, **kw), numpy_robot.ik(targets, **kw)
        assert a.reachable.tolist() == b.reachable.tolist() and a.reason.tolist() == b.reason.tolist()
        assert 0 < a.reachable.sum() < len(targets)
        _close(a.pressures, b.pressures, 1e-6)
        for x, y in ((a.su, b.su), (a.lengths, b.lengths), (a.position, b.position), (a.forces[0], b.forces[0]),
                     (a.strains[0], b.strains[0])):
            _close(x, y, 1e-9)
        _close_q(a.quaternion, b.quaternion)
    one_a, one_b = fast_robot.ik(targets[1], payload_kg=0.2), numpy_robot.ik(targets[1], payload_kg=0.2)
    _close(one_a.pressures, one_b.pressures, 1e-6)
    assert one_a.position.shape == (3,) and one_a.reachable.shape == () and one_a.reason.shape == ()


def test_compiled_ik_with_tool_offset_and_two_segment_pressures(lut):
    cfg = BUILTIN["paper"].replace(tool_offset_m=(0.01, 0.0, 0.03), tool_mass_kg=0.02, name="tool")
    fast_robot, numpy_robot = _pair(cfg, lut)
    targets = fast_robot.fk(np.array([[800.0, 2500.0, 1200.0], [2000.0, 100.0, 1500.0]]), f_ext=[0.2, -0.1, 0.0]).position
    a, b = fast_robot.ik(targets, f_ext=[0.2, -0.1, 0.0]), numpy_robot.ik(targets, f_ext=[0.2, -0.1, 0.0])
    _close(a.pressures, b.pressures, 1e-6)
    _close(a.su, b.su, 1e-12)
    two_fast, two_numpy = _pair("two_segment_gripper", lut)
    fk = two_fast.fk(np.random.default_rng(5).uniform(0, 2500, (10, 6)), payload_kg=0.1, saturate=True)
    a, b = two_fast._pressures(fk.su, 0.1), two_numpy.pressures_for(fk.su, 0.1)
    _close(a[0], b[0], 1e-6)
    assert a[3].tolist() == b[3].tolist() and a[4].tolist() == b[4].tolist()


def test_ik_errors_name_what_is_wrong(lut):
    robot = Robot("paper", lut=lut)
    for call, message in (
            (lambda r: r.ik([0.0, 0.0, -0.25], payload_kg=3.0), "beyond what robot 'paper' can hold"),
            (lambda r: r.ik([0.0, 0.0, 0.3], nearest=False), "no constant-curvature arc of the segment reaches it"),
            (lambda r: r.ik([0.5, 0.0, -0.1], nearest=False), r"target \[0.5, 0.0, -0.1\] m is outside the workspace"),
            (lambda r: r.ik([np.inf, 0.0, -0.2]), "target must be finite")):
        with pytest.raises(RangeError, match=message):
            call(robot)
