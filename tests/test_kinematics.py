"""Constant-curvature kinematics of three-actuator segments (ocm.robot.kinematics, paper eq. 26)."""

import importlib.util
import math
import re
import sys

import numpy as np
import pytest

from ocm.errors import DesignError, RangeError
from ocm.robot import kinematics as k

D = 0.06  # column radius, m
RNG_SEED = 20100601


def random_lengths(shape, seed=RNG_SEED):
    return np.random.default_rng(seed).uniform(0.06, 0.24, shape + (3,))


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def homogeneous(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def angular_velocity_fd(R_of, x, h):
    """Columns omega_j with [omega_j]x = (dR/dx_j) R^T, by central differences in x."""
    R0 = R_of(x)
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        W = (R_of(x + e) - R_of(x - e)) / (2 * h) @ R0.T
        cols.append([W[2, 1], W[0, 2], W[1, 0]])
    return np.array(cols).T


def pose_jacobian_fd(T_of, x, h=1e-6):
    """(6, n) Jacobian of position and base-frame angular velocity of T_of(x), central differences."""
    Jv = np.array([(T_of(x + h * e)[:3, 3] - T_of(x - h * e)[:3, 3]) / (2 * h) for e in np.eye(x.size)]).T
    return np.vstack([Jv, angular_velocity_fd(lambda y: T_of(y)[:3, :3], x, h)])


# ----------------------------------------------------------------------------- lengths <-> configuration

@pytest.mark.parametrize("gamma1", [0.0, 0.4, -2.0])
def test_lengths_config_lengths_round_trip(gamma1):
    l = random_lengths((2000,))
    S, theta, phi = k.lengths_to_config(l, D, gamma1)
    assert np.all(theta >= 0) and np.all(np.abs(phi) <= np.pi)
    np.testing.assert_allclose(S, l.mean(axis=-1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(k.config_to_lengths(S, theta, phi, D, gamma1), l, rtol=0, atol=1e-12)
    np.testing.assert_allclose(k.su_to_lengths(*k.lengths_to_su(l, D, gamma1), D, gamma1), l, rtol=0, atol=1e-12)


def test_config_lengths_config_round_trip():
    rng = np.random.default_rng(1)
    S = rng.uniform(0.08, 0.2, 500)
    theta = rng.uniform(0, 0.9, 500) * S / D  # keeps every column length > 0
    phi = rng.uniform(-np.pi, np.pi, 500)
    S2, theta2, phi2 = k.lengths_to_config(k.config_to_lengths(S, theta, phi, D, 0.7), D, 0.7)
    np.testing.assert_allclose(S2, S, rtol=0, atol=1e-14)
    np.testing.assert_allclose(theta2, theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.angle(np.exp(1j * (phi2 - phi))), 0, atol=1e-10)


def test_su_is_theta_times_direction_and_linear_in_lengths():
    l = random_lengths((50,))
    S, ux, uy = k.lengths_to_su(l, D, 0.3)
    _, theta, phi = k.lengths_to_config(l, D, 0.3)
    np.testing.assert_allclose(ux, theta * np.cos(phi), atol=1e-13)
    np.testing.assert_allclose(uy, theta * np.sin(phi), atol=1e-13)
    gamma = 0.3 + np.arange(3) * 2 * np.pi / 3
    np.testing.assert_allclose(ux, -2 / (3 * D) * l @ np.cos(gamma), atol=1e-12)
    np.testing.assert_allclose(uy, -2 / (3 * D) * l @ np.sin(gamma), atol=1e-12)


@pytest.mark.parametrize("gamma1", [0.0, 1.1, -0.5])
def test_column_on_bending_side_is_shortest(gamma1):
    for i in range(3):
        phi = gamma1 + i * 2 * np.pi / 3
        l = k.config_to_lengths(0.15, 0.8, phi, D, gamma1)
        assert np.argmin(l) == i
        np.testing.assert_allclose(l[i], 0.15 - 0.8 * D, atol=1e-15)
        p = k.segment_transform_from_lengths(l, D, gamma1)[:3, 3]
        np.testing.assert_allclose(np.arctan2(p[1], p[0]), np.angle(np.exp(1j * phi)), atol=1e-12)


# ----------------------------------------------------------------------------- transforms

@pytest.mark.parametrize("length", [0.06, 0.1, 0.1234567, 0.24])
def test_equal_lengths_are_exactly_straight(length):
    l = np.full(3, length)
    S, theta, phi = k.lengths_to_config(l, D, 0.3)
    assert S == length and theta == 0 and phi == 0
    T = k.segment_transform_from_lengths(l, D, 0.3)
    np.testing.assert_array_equal(T, homogeneous(np.eye(3), [0, 0, length]))
    Tb = k.segment_transform_from_lengths(np.full((4, 3), length), D)
    np.testing.assert_array_equal(Tb, np.broadcast_to(T, (4, 4, 4)))


def test_nearly_equal_lengths_finite_and_continuous():
    l0 = np.full(3, 0.1)
    T0 = k.segment_transform_from_lengths(l0, D)
    for dl in ([1e-12, 0, 0], [0, -1e-12, 1e-12], [3e-13, 1e-12, -7e-13]):
        T = k.segment_transform_from_lengths(l0 + dl, D)
        J = k.pose_jacobian(l0 + dl, D)
        assert np.all(np.isfinite(T)) and np.all(np.isfinite(J))
        assert np.abs(T - T0).max() < 1e-10  # theta ~ 1e-11 rad
        np.testing.assert_allclose(J, k.pose_jacobian(l0, D), atol=1e-9)


def test_continuous_across_series_switch():
    """theta^2 = T_SERIES is where the bending functions switch from series to closed form."""
    th = np.sqrt(k.T_SERIES)
    for phi in (0.0, 2.0):
        T = [k.segment_transform(0.15, t * np.cos(phi), t * np.sin(phi)) for t in (th - 1e-9, th, th + 1e-9)]
        assert np.abs(T[0] - T[1]).max() < 2e-9 and np.abs(T[2] - T[1]).max() < 2e-9
    # at the switch itself the series and the closed forms agree to rounding, and so do the scalar
    # (compiled kernels, control loop) and array forms on either side
    series = k.series12(k.T_SERIES) + k.series34(k.T_SERIES)
    f1, f2 = k.closed12(k.T_SERIES)
    np.testing.assert_allclose(series, (f1, f2) + k.closed34(k.T_SERIES, f1, f2), rtol=4e-15, atol=0)
    for t in (0.0, 1e-12, 0.3, k.T_SERIES, k.T_SERIES * (1 + 1e-12), 9.0):
        f1, f2 = k.bending_f12(t)
        scalar = (f1, f2) + k.bending_f34(t, f1, f2)
        np.testing.assert_allclose(np.array(k.bending_arrays(np.array([t, t]), high=True)).T, [scalar, scalar], rtol=1e-15, atol=0)
        assert [k.bending_function(n, t) for n in (1, 2, 3, 4)] == pytest.approx(scalar, rel=1e-15, abs=0)


@pytest.mark.parametrize("theta", [0.0, 0.4, 1.9, 2.1, 3.0])
def test_bending_functions_match_their_closed_forms_and_derivatives(theta):
    """f1..f4 against sin/cos written out (high precision by the series where those cancel), and
    bending_dt against central differences of f1, f2 in t = theta^2."""
    t = theta * theta
    f1, f2 = k.bending_f12(t)
    f3, f4 = k.bending_f34(t, f1, f2)
    if theta > 0.5:
        s, c = np.sin(theta), np.cos(theta)
        expected = (s / theta, (1 - c) / t, (theta - s) / theta ** 3, (c - 1 + t / 2) / t ** 2)
        np.testing.assert_allclose((f1, f2, f3, f4), expected, rtol=1e-13)
    else:
        exact = [sum((-t) ** j / math.factorial(2 * j + n) for j in range(30)) for n in (1, 2, 3, 4)]
        np.testing.assert_allclose((f1, f2, f3, f4), exact, rtol=1e-15)
    h = 1e-5
    dt = [(a - b) / (2 * h) for a, b in zip(k.bending_f12(t + h), k.bending_f12(abs(t - h)))] if t > h else None
    if dt is not None:
        np.testing.assert_allclose(k.bending_dt(f2, f3, f4), dt, rtol=1e-8)
    else:
        assert k.bending_dt(f2, f3, f4) == pytest.approx((-1 / 6, -1 / 24), rel=1e-15)


@pytest.mark.parametrize("theta", [1e-4, 0.3, 1.0, 2.5, np.pi])
def test_bend_in_xz_plane_matches_closed_form(theta):
    S = 0.15
    T = k.segment_transform_from_lengths(k.config_to_lengths(S, theta, 0.0, 0.03), 0.03)
    r = S / theta
    np.testing.assert_allclose(T[:3, 3], [r * (1 - np.cos(theta)), 0, r * np.sin(theta)], rtol=0, atol=1e-13)
    np.testing.assert_allclose(T[:3, :3], Ry(theta), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("theta", [0.3, 1.7])
def test_bend_in_yz_plane_matches_closed_form(theta):
    S = 0.12
    T = k.segment_transform_from_lengths(k.config_to_lengths(S, theta, np.pi / 2, D), D)
    r = S / theta
    np.testing.assert_allclose(T[:3, 3], [0, r * (1 - np.cos(theta)), r * np.sin(theta)], rtol=0, atol=1e-13)
    np.testing.assert_allclose(T[:3, :3], Rx(-theta), rtol=0, atol=1e-12)


def test_transform_is_conjugated_planar_bend():
    """T = Rz(phi) [Ry(theta), planar tip] Rz(-phi) for any direction (the defining formula)."""
    S, theta, phi = 0.13, 1.3, -2.4
    r = S / theta
    planar = homogeneous(Ry(theta), [r * (1 - np.cos(theta)), 0, r * np.sin(theta)])
    expected = homogeneous(Rz(phi), 0) @ planar @ homogeneous(Rz(-phi), 0)
    np.testing.assert_allclose(k.segment_transform(S, theta * np.cos(phi), theta * np.sin(phi)), expected, atol=1e-14)


def test_rotations_orthonormal_with_unit_determinant():
    R = k.segment_transform_from_lengths(random_lengths((3000,)), D)[..., :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1, rtol=0, atol=1e-12)


def test_batch_matches_scalar_calls():
    l = random_lengths((4, 5))
    T = k.segment_transform_from_lengths(l, D, 0.2)
    J = k.pose_jacobian(l, D, 0.2)
    assert T.shape == (4, 5, 4, 4) and J.shape == (4, 5, 6, 3)
    for idx in np.ndindex(4, 5):
        np.testing.assert_allclose(T[idx], k.segment_transform_from_lengths(l[idx], D, 0.2), rtol=0, atol=1e-15)
        np.testing.assert_allclose(J[idx], k.pose_jacobian(l[idx], D, 0.2), rtol=0, atol=1e-13)
        S, ux, uy = k.lengths_to_su(l[idx], D, 0.2)
        np.testing.assert_allclose(T[idx], k.segment_transform(float(S), float(ux), float(uy)), rtol=0, atol=1e-15)


def test_compose_equals_matrix_product():
    l1, l2 = random_lengths((2,))
    T1, T2 = k.segment_transform_from_lengths(l1, D), k.segment_transform_from_lengths(l2, 0.05, 0.5)
    np.testing.assert_allclose(k.compose(T1, T2), T1 @ T2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(k.chain_transform([l1, l2], [D, 0.05], [0.0, 0.5]), T1 @ T2, rtol=0, atol=1e-15)
    base = homogeneous(Rz(0.7) @ Rx(0.2), [0.1, -0.2, 0.3])
    tool = homogeneous(Ry(-0.4), [0.01, 0.0, 0.02])
    np.testing.assert_allclose(k.chain_transform([l1, l2], [D, 0.05], [0.0, 0.5], base=base, tool=tool),
                               base @ T1 @ T2 @ tool, rtol=0, atol=1e-15)


def test_two_equal_arcs_make_one_arc_of_double_length():
    S, theta, phi = 0.1, 0.9, 0.6
    l = k.config_to_lengths(S, theta, phi, D)
    T_double = k.segment_transform(2 * S, 2 * theta * np.cos(phi), 2 * theta * np.sin(phi))
    np.testing.assert_allclose(k.chain_transform([l, l], D), T_double, atol=1e-14)


def test_chain_batch_and_tool_offset_moves_tip():
    l = random_lengths((6, 2))
    T = k.chain_transform([l[:, 0], l[:, 1]], D, tool=homogeneous(np.eye(3), [0, 0, 0.05]))
    T_no_tool = k.chain_transform([l[:, 0], l[:, 1]], D)
    assert T.shape == (6, 4, 4)
    np.testing.assert_allclose(T[:, :3, 3], T_no_tool[:, :3, 3] + 0.05 * T_no_tool[:, :3, 2], atol=1e-15)


# ----------------------------------------------------------------------------- rotations and quaternions

def test_quaternion_rotation_round_trips():
    R = k.segment_transform_from_lengths(random_lengths((1000,)), D)[..., :3, :3]
    R = np.concatenate([R, [np.eye(3), Rx(np.pi), Ry(np.pi - 1e-9), Rz(-np.pi / 2) @ Rx(np.pi)]])
    q = k.rotation_to_quaternion(R)
    assert q.shape == (1004, 4) and np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1, atol=1e-15)
    np.testing.assert_allclose(k.quaternion_to_rotation(q), R, rtol=0, atol=1e-12)
    q_rand = np.random.default_rng(2).normal(size=(500, 4))
    q_unit = q_rand / np.linalg.norm(q_rand, axis=-1, keepdims=True) * np.sign(q_rand[:, :1])
    np.testing.assert_allclose(k.rotation_to_quaternion(k.quaternion_to_rotation(q_rand)), q_unit, atol=1e-12)


def test_quaternion_known_values_and_product():
    a = 0.8
    np.testing.assert_allclose(k.rotation_to_quaternion(Rz(a)), [np.cos(a / 2), 0, 0, np.sin(a / 2)], atol=1e-15)
    R1, R2 = Rx(0.3) @ Rz(1.2), Ry(-2.0) @ Rx(0.5)
    q1, q2 = k.rotation_to_quaternion(R1), k.rotation_to_quaternion(R2)
    np.testing.assert_allclose(k.quaternion_to_rotation(k.quaternion_multiply(q1, q2)), R1 @ R2, atol=1e-14)
    np.testing.assert_allclose(k.quaternion_multiply(q1, k.quaternion_conjugate(q1)), [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_array_equal(k.quat_wxyz_to_xyzw([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])


def test_quaternion_angle_error():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    np.testing.assert_allclose(k.quaternion_angle_error(q, -q), 0, atol=1e-15)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    for angle in (0.3, 1e-9, 3.0):
        dq = np.concatenate([np.full((200, 1), np.cos(angle / 2)), np.sin(angle / 2) * axes], axis=-1)
        tol = dict(rtol=1e-12, atol=1e-15)  # 1e-9 rad stays resolved (2 arccos(|q1.q2|) would give 0 there)
        np.testing.assert_allclose(k.quaternion_angle_error(q, k.quaternion_multiply(q, dq)), angle, **tol)
        np.testing.assert_allclose(k.quaternion_angle_error(k.quaternion_multiply(dq, q), -q), angle, **tol)
    p = rng.normal(size=(200, 4))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    eq42 = 2 * np.arccos(np.clip(np.abs(np.sum(p * q, axis=-1)), 0, 1))
    np.testing.assert_allclose(k.quaternion_angle_error(p, q), eq42, atol=1e-7)


def test_to_spatialmath_or_clear_import_error(monkeypatch):
    T = k.segment_transform(0.1, 0.4, -0.2)
    if importlib.util.find_spec("spatialmath") is not None:
        np.testing.assert_allclose(k.to_spatialmath(T).A, T, atol=1e-15)
        assert len(k.to_spatialmath(np.stack([T, T, T]))) == 3
        monkeypatch.setitem(sys.modules, "spatialmath", None)  # now exercise the missing-package branch too
    with pytest.raises(ImportError, match="pip install spatialmath-python"):
        k.to_spatialmath(T)


# ----------------------------------------------------------------------------- Jacobians

def straight_and_bent_states():
    return [np.full(3, 0.1), np.full(3, 0.2), *random_lengths((6,)), k.config_to_lengths(0.15, 1.0, 0.4, D)]


@pytest.mark.parametrize("gamma1", [0.0, 0.9])
def test_pose_jacobian_matches_finite_differences(gamma1):
    for l in straight_and_bent_states():
        J = k.pose_jacobian(l, D, gamma1)
        J_fd = pose_jacobian_fd(lambda x: k.segment_transform_from_lengths(x, D, gamma1), l)
        assert J.shape == (6, 3)
        assert np.linalg.norm(J - J_fd) <= 1e-6 * np.linalg.norm(J)


def test_pose_jacobian_straight_state_closed_form():
    """At u = 0, to first order p = (S ux / 2, S uy / 2, S) and R = I + [(-uy, ux, 0)]x."""
    S, gamma = 0.1, np.arange(3) * 2 * np.pi / 3
    J = k.pose_jacobian(np.full(3, S), D)
    du = -2 / (3 * D) * np.stack([np.cos(gamma), np.sin(gamma)])
    np.testing.assert_allclose(J[:2], S / 2 * du, atol=1e-15)
    np.testing.assert_allclose(J[2], 1 / 3, atol=1e-15)
    np.testing.assert_allclose(J[3:], np.vstack([-du[1], du[0], np.zeros(3)]), atol=1e-15)


def test_chain_jacobian_matches_finite_differences():
    base = homogeneous(Rz(0.4) @ Ry(0.3), [0.2, 0.0, -0.1])
    tool = homogeneous(Rx(0.3), [0.01, -0.02, 0.04])
    states = [np.full(6, 0.1), np.r_[np.full(3, 0.12), random_lengths(())], *random_lengths((4,), seed=5).reshape(-1, 6)]
    states += [np.r_[random_lengths((), seed=7), random_lengths((), seed=8)]]
    for x in states:
        def T_of(y):
            return k.chain_transform([y[:3], y[3:]], [D, 0.05], [0.0, 0.3], base=base, tool=tool)
        J = k.chain_jacobian([x[:3], x[3:]], [D, 0.05], [0.0, 0.3], base=base, tool=tool)
        assert J.shape == (6, 6)
        assert np.linalg.norm(J - pose_jacobian_fd(T_of, x)) <= 1e-6 * np.linalg.norm(J)


def test_chain_jacobian_batch_and_single_segment():
    l = random_lengths((3, 2))
    J = k.chain_jacobian([l[:, 0], l[:, 1]], D)
    assert J.shape == (3, 6, 6)
    for i in range(3):
        np.testing.assert_allclose(J[i], k.chain_jacobian([l[i, 0], l[i, 1]], D), atol=1e-13)
    np.testing.assert_allclose(k.chain_jacobian([l[:, 0]], D), k.pose_jacobian(l[:, 0], D), atol=1e-14)


# ----------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("d", [0.0, -0.06, float("nan"), float("inf")])
def test_bad_column_radius(d):
    with pytest.raises(DesignError, match=r"d = .* must be finite and > 0 m") as info:
        k.lengths_to_config(np.full(3, 0.1), d)
    assert isinstance(info.value, ValueError) and repr(d) in str(info.value)


@pytest.mark.parametrize("l", [np.full(2, 0.1), np.full((4, 2), 0.1), np.full((3, 4), 0.1), 0.1])
def test_lengths_wrong_trailing_shape(l):
    with pytest.raises(RangeError, match=re.escape(f"l has shape {np.shape(l)}: l must have shape (..., 3)")):
        k.segment_transform_from_lengths(l, D)


@pytest.mark.parametrize("bad, shown", [(float("nan"), "nan"), (0.0, "0.0"), (-0.1, "-0.1"), (float("inf"), "inf")])
def test_lengths_nan_or_non_positive(bad, shown):
    l = np.full((2, 3), 0.1)
    l[1, 2] = bad
    for fn in (k.lengths_to_config, k.segment_transform_from_lengths, k.pose_jacobian):
        with pytest.raises(RangeError, match=rf"l = .*{shown}.* at index \(1, 2\).*must be finite and > 0 m"):
            fn(l, D)


def test_bad_configurations():
    with pytest.raises(RangeError, match=r"theta = .*-0.1.*>= 0 rad"):
        k.config_to_lengths(0.1, -0.1, 0.0, D)
    with pytest.raises(RangeError, match=r"l \(from S, ux, uy\) = .*> 0 m"):
        k.config_to_lengths(0.1, 2.0, 0.0, D)  # theta d > S: a column would have negative length
    with pytest.raises(RangeError, match=r"S = .*-0.1.*finite and > 0 m"):
        k.segment_transform(-0.1, 0.0, 0.0)
    with pytest.raises(RangeError, match=r"uy = .*nan.*at index \(1,\).*finite"):
        k.segment_transform([0.1, 0.1], 0.0, [0.0, float("nan")])
    with pytest.raises(RangeError, match=r"R has shape \(3, 4\)"):
        k.rotation_to_quaternion(np.zeros((3, 4)))
    with pytest.raises(RangeError, match=r"det\(R\) = .*-1"):
        k.rotation_to_quaternion(-np.eye(3))
    with pytest.raises(RangeError, match=r"\|q1\| = .*0.0.*> 0"):
        k.quaternion_angle_error(np.zeros(4), [1.0, 0, 0, 0])
    with pytest.raises(DesignError, match=r"d_list has shape \(3,\).*\(2,\)"):
        k.chain_transform([np.full(3, 0.1)] * 2, [D, D, D])
