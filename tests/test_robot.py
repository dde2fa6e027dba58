"""Manipulator model: config, statics (eqs. 27-31), FK/IK (eqs. 35-36), Jacobian, bad input.

The robot is the production one (compiled FK/IK) on a coarse LUT (tests/robot_oracle.py, built
in about a second) so that the suite does not need the default LUT build; every check is a
physics property, a closed form or the numpy reference (robot_oracle.Reference) of the same
equations, and holds on any smooth tables.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocm.errors import DesignError, RangeError
from ocm.robot import kinematics as kin
from ocm.robot import statics as st
from ocm.robot.config import BUILTIN, load_robot, make_robot, robot_to_toml
from ocm.robot.model import Robot
from robot_oracle import Reference, coarse_lut

G = 9.81


@pytest.fixture(scope="module")
def paper():
    return Robot("paper", lut=coarse_lut)


@pytest.fixture(scope="module")
def two():
    return Robot("two_segment_gripper", lut=coarse_lut)


def _random_pressures(rng, n, hi=4000.0, k=1):
    return rng.uniform(0.0, hi, (n, 3 * k))


# ----------------------------------------------------------------------------- config

def test_paper_config_matches_table1():
    cfg = BUILTIN["paper"]
    assert cfg.n_segments == 1 and cfg.segments[0].d_m == 0.06 and cfg.segments[0].floors == 3
    assert cfg.mass_kg == pytest.approx(0.238, abs=1e-12)  # Table 1: 238 g
    seg = cfg.segments[0]
    assert seg.floors * (cfg.designs[0].l0_m + seg.spacer_m) == pytest.approx(0.210)  # s_c = 210 mm
    assert cfg.base_transform[2, 2] == pytest.approx(-1.0)  # hanging: base z axis points down


def test_config_toml_round_trip(tmp_path):
    cfg = BUILTIN["two_segment_gripper"]
    path = tmp_path / "r.toml"
    path.write_text(robot_to_toml(cfg))
    again = load_robot(path)
    assert again == cfg
    assert again.segments[1].gamma1_rad == pytest.approx(math.pi / 3)


@pytest.mark.parametrize("change, key", [
    ({"d_m": None}, "d_m"),          # missing dimension
    ({"d_m": -0.06}, "d_m"),         # negative dimension
    ({"floors": 0}, "floors"),
    ({"plate_mass_kg": -1.0}, "plate_mass_kg"),
    ({"spacer_m": float("nan")}, "spacer_m"),
])
def test_config_bad_dimension_names_key(change, key):
    seg = dict(d_m=0.06, floors=3, design="paper")
    seg.update(change)
    seg = {k: v for k, v in seg.items() if v is not None}
    with pytest.raises(DesignError, match=key):
        make_robot({"segments": [seg]})


def test_config_bad_pressure_range_and_unknown_key():
    with pytest.raises(DesignError, match="pressure_min_Pa"):
        make_robot({"segments": [dict(d_m=0.06, floors=3)], "pressure_min_Pa": 5e3, "pressure_max_Pa": 1e3})
    with pytest.raises(DesignError, match="unknown key"):
        make_robot({"segments": [dict(d_m=0.06, floors=3, radius=1)]})
    with pytest.raises(DesignError, match="segments"):
        make_robot({"segments": []})


# ----------------------------------------------------------------------------- statics

def test_share_reproduces_total_force_and_moments():
    rng = np.random.default_rng(1)
    Fz, Mx, My = rng.normal(size=(3, 200))
    for gamma1 in (0.0, 0.7, -2.0):
        F = st.share(Fz, Mx, My, 0.06, gamma1)
        Fz2, Mx2, My2 = st.resultant(F, 0.06, gamma1)
        assert np.allclose([Fz2, Mx2, My2], [Fz, Mx, My], atol=1e-13)
    # explicit: a moment about +y (load leaning to +x, standing robot) compresses column 1 at +x
    F = st.share(0.0, 0.0, 1.0, 0.06, 0.0)
    assert np.allclose(F, [2 / (3 * 0.06), -1 / (3 * 0.06), -1 / (3 * 0.06)], atol=1e-12)


def _brute_force_loads(robot, su, mass_tool):
    """Independent floor loads: every body placed with kinematics.segment_transform, moments summed."""
    seg = robot.segments[0]
    S, ux, uy = su
    g = robot.gravity @ robot.base[:3, :3]  # base frame
    bodies = []  # (arc fraction, mass)
    for j in range(seg.floors):
        bodies.append(((j + 0.5) / seg.floors, seg.lump_mass))
        bodies.append(((j + 1.0) / seg.floors, seg.plate_mass))
    T_tip = kin.segment_transform(S, ux, uy)
    p_tool = T_tip[:3, 3] + T_tip[:3, :3] @ robot.tool_offset
    out = []
    for j in range(seg.floors):
        a = j / seg.floors
        T = kin.segment_transform(a * S, a * ux, a * uy) if a > 0 else np.eye(4)
        o, R = T[:3, 3], T[:3, :3]
        f = mass_tool * g
        m = np.cross(p_tool - o, mass_tool * g)
        for b, mb in bodies:
            if b > a:
                pb = kin.segment_transform(b * S, b * ux, b * uy)[:3, 3]
                f = f + mb * g
                m = m + np.cross(pb - o, mb * g)
                # the three column OCMs individually (at d e_i) give the same moment as the lump
        out.append((-(R[:, 2] @ f), R[:, 0] @ m, R[:, 1] @ m))
    return np.array(out)


def test_floor_loads_match_brute_force(paper):
    su = np.array([0.22, 0.31, -0.42])
    loads = Reference(paper)._loads(su[None, None, :], np.array(0.3))
    got = np.stack([loads.Fz[0][0], loads.M[0][0][:, 0], loads.M[0][0][:, 1]], axis=-1)
    assert np.allclose(got, _brute_force_loads(paper, su, 0.3), atol=1e-12)


def test_straight_hanging_floor_forces_carry_weight_below(paper):
    """Straight and vertical: floor j carries the weight of everything below it (tension < 0)."""
    cfg = paper.config
    z = paper.rest_su[None]
    ref = Reference(paper)
    forces, loads = ref.column_forces(z, np.array(0.2))
    assert np.allclose(paper.column_forces(z, 0.2)[0], forces[0], rtol=1e-12, atol=1e-12)  # compiled = numpy
    fbb = ref.passive(z)[0][0]
    seg = paper.segments[0]
    for j in range(seg.floors):
        below = (seg.floors - j) * (seg.lump_mass + seg.plate_mass) + 0.2
        assert loads.Fz[0][0, j] == pytest.approx(-below * G, rel=1e-12)
        assert forces[0][0, j].sum() + fbb[0] == pytest.approx(-below * G, rel=1e-12)
        assert np.allclose(forces[0][0, j], forces[0][0, j, 0])  # symmetric
    assert cfg.mass_kg == pytest.approx(seg.floors * (seg.lump_mass + seg.plate_mass))


def test_upper_segment_weight_reaches_lower_segment(two):
    """Multi-segment: the lower segment's floors carry the whole upper segment, tool and payload."""
    z = two.rest_su[None]
    payload = 0.15
    ref = Reference(two)
    forces, loads = ref.column_forces(z, np.array(payload + two.config.tool_mass_kg))
    for a, b in zip(two.column_forces(z, payload + two.config.tool_mass_kg), forces):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12)  # compiled = numpy
    fbb = [p[0][0] for p in ref.passive(z)]
    m_upper = two.config.segment_mass(1) + two.config.tool_mass_kg + payload
    top_floor_lower = loads.Fz[0][0, -1]  # last floor of segment 1
    s0 = two.segments[0]
    assert top_floor_lower == pytest.approx(-(m_upper + s0.lump_mass + s0.plate_mass) * G, rel=1e-12)
    assert forces[0][0, -1].sum() + fbb[0] == pytest.approx(top_floor_lower, rel=1e-12)
    # bent upper segment: its weight acts at its own centre of mass, so the lower segment feels
    # a moment equal to the upper body's weight times its lever arm
    zb = z.copy()
    zb[0, 1] = [0.23, 0.0, 0.4]
    loads_b = ref._loads(zb, np.array(0.0 + two.config.tool_mass_kg))
    fr = loads_b.frames
    R, p = fr[1][0][0, 0], fr[1][1][0, 0]  # base plate of segment 2 = top of segment 1
    assert np.allclose(R, np.eye(3)) and np.allclose(p, [0, 0, 0.21])
    g_b = two.gravity @ two.base[:3, :3]
    s1 = two.segments[1]
    pts = fr[1][1][0, 1:]
    m_arm = np.cross((s1.body_masses[:, None] * (pts - p)).sum(0), g_b)
    T = kin.segment_transform(0.23, 0.0, 0.4)
    m_arm += np.cross(T[:3, 3] + T[:3, :3] @ two.tool_offset, two.config.tool_mass_kg * g_b)
    assert np.allclose(loads_b.M[1][0, 0], m_arm[:2], atol=1e-13)
    # the lower segment's top floor sees the same moment plus its own floor's contribution
    lower_top = loads_b.M[0][0, -1]
    o = fr[0][1][0, -3]
    own = np.cross(s0.lump_mass * (fr[0][1][0, -2] - o) + s0.plate_mass * (fr[0][1][0, -1] - o), g_b)
    arm = np.cross(p - o, (two.config.segment_mass(1) + two.config.tool_mass_kg) * g_b)
    assert np.allclose(lower_top, (m_arm + own + arm)[:2], atol=1e-13)


# ----------------------------------------------------------------------------- FK

def test_fk_is_an_equilibrium(paper):
    """At the FK solution, loads -> forces -> strains -> lengths reproduce the FK lengths."""
    rng = np.random.default_rng(2)
    P = _random_pressures(rng, 50)
    fk = paper.fk(P, payload_kg=0.1, saturate=True)
    assert fk.step < 1e-9 and fk.iterations < 15
    z = fk.su.reshape(-1, 1, 3)
    forces = paper.column_forces(z, np.full(len(P), 0.1))
    np.testing.assert_allclose(forces[0], fk.forces[0], rtol=1e-12, atol=1e-12)
    seg = paper.segments[0]
    e, *_ = Reference(paper)._strains(0, forces[0], P)  # the LUT's own numpy strain query
    lengths = (seg.l0 * (1 + e) + seg.spacer).sum(-2)
    assert np.abs(lengths - fk.lengths[:, 0]).max() < 1e-9
    # the lengths -> configuration -> lengths round trip of the model's state (kinematics eq. 26)
    S, th, ph = kin.lengths_to_config(fk.lengths[:, 0], seg.d, seg.gamma1)
    assert np.abs(kin.config_to_lengths(S, th, ph, seg.d, seg.gamma1) - fk.lengths[:, 0]).max() < 1e-12
    # pose = chain transform of those lengths with base and tool
    T = kin.chain_transform([fk.lengths[:, 0]], seg.d, seg.gamma1, base=paper.base, tool=paper.tool)
    assert np.allclose(T, fk.transform, atol=1e-15)


def test_fk_scalar_and_batch_agree(paper):
    P = np.array([[1500.0, 200.0, 900.0], [0.0, 0.0, 0.0]])
    fk = paper.fk(P)
    one = paper.fk(P[0])
    assert np.allclose(one.position, fk.position[0], atol=1e-12)
    assert fk.position.shape == (2, 3) and one.position.shape == (3,)
    # equal pressures: straight, hanging straight down from the base
    assert np.allclose(fk.position[1][:2], 0.0, atol=1e-15) and fk.position[1][2] < -0.21


def test_bending_direction_convention(paper):
    """Column 1 (gamma = 0, base +x) pressurised: longest column 1, bend away from it (phi = pi)."""
    fk = paper.fk([3000.0, 0.0, 0.0])
    S, theta, phi = fk.config
    assert theta[0] > 0.1 and abs(abs(phi[0]) - math.pi) < 1e-9
    assert fk.lengths[0, 0] > fk.lengths[0, 1] == pytest.approx(fk.lengths[0, 2], abs=1e-12)
    assert fk.position[0] < -0.01  # base +x is world +x (rotation about x by pi)


def test_heavier_payload_never_raises_the_tip(paper):
    rng = np.random.default_rng(3)
    P = _random_pressures(rng, 40, hi=3500)
    payloads = np.linspace(0.0, 0.5, 11)
    z = []
    for m in payloads:
        fk = paper.fk(P, payload_kg=m, saturate=True)
        z.append(fk.position @ -paper.gravity / G)  # height against gravity
    z = np.array(z)
    assert np.all(np.diff(z, axis=0) <= 1e-12)
    assert np.all(z[-1] < z[0] - 1e-3)  # and it does sink


def test_standing_robot_payload_also_sinks():
    cfg = BUILTIN["paper"].replace(base_rpy_rad=(0.0, 0.0, 0.0), name="standing")
    robot = Robot(cfg, lut=coarse_lut)
    P = np.array([[6000.0, 5000.0, 5500.0], [7000.0, 6000.0, 6000.0]])
    z = [robot.fk(P, payload_kg=m, saturate=True).position[:, 2] for m in (0.0, 0.05, 0.1)]
    assert np.all(np.diff(np.array(z), axis=0) < 0)


# ----------------------------------------------------------------------------- IK

def _reachable_targets(robot, rng, n, payload):
    P = _random_pressures(rng, int(1.6 * n), hi=4000)
    fk = robot.fk(P, payload_kg=payload, saturate=True)
    keep = ~fk.saturated
    assert keep.sum() >= n
    return fk.position[keep][:n], P[keep][:n]


@pytest.mark.parametrize("payload", [0.0, 0.25])
def test_fk_of_ik_is_identity_on_1000_targets(paper, payload):
    rng = np.random.default_rng(4)
    targets, P_true = _reachable_targets(paper, rng, 1000, payload)
    ik = paper.ik(targets, payload_kg=payload)
    assert ik.reachable.all()
    assert np.abs(ik.position - targets).max() < 1e-12  # closed-form configuration
    fk = paper.fk(ik.pressures, payload_kg=payload)
    err = np.linalg.norm(fk.position - targets, axis=-1)
    assert err.max() < 1e-6
    # the pressures are unique: IK recovers the pressures that made the targets
    assert np.abs(ik.pressures - P_true).max() < 1e-3


def test_ik_with_tool_offset_and_external_force():
    cfg = BUILTIN["paper"].replace(tool_offset_m=(0.01, 0.0, 0.03), tool_mass_kg=0.02, name="tool")
    robot = Robot(cfg, lut=coarse_lut)
    f_ext = np.array([0.2, -0.1, 0.0])
    P = np.array([[800.0, 2500.0, 1200.0], [2000.0, 100.0, 1500.0]])
    fk = robot.fk(P, f_ext=f_ext)
    ik = robot.ik(fk.position, f_ext=f_ext)
    assert np.abs(ik.pressures - P).max() < 1e-3
    assert np.abs(robot.fk(ik.pressures, f_ext=f_ext).position - fk.position).max() < 1e-9


def test_multi_segment_ik_config_round_trip(two):
    rng = np.random.default_rng(5)
    P = rng.uniform(0, 2500, (20, 6))
    fk = two.fk(P, payload_kg=0.1, saturate=True)
    keep = ~fk.saturated
    S, theta, phi = fk.config
    res = two.ik_config(S[keep], theta[keep], phi[keep], payload_kg=0.1)
    assert res.reachable.all()
    assert np.abs(res.pressures - P[keep]).max() < 1e-3
    back = two.fk(res.pressures, payload_kg=0.1)
    assert np.abs(back.position - fk.position[keep]).max() < 1e-6
    # the result's pose is the configuration's: the FK's tool point and tip orientation
    assert np.abs(res.position - fk.position[keep]).max() < 1e-6
    assert kin.quaternion_angle_error(res.quaternion, fk.quaternion[keep]).max() < 1e-6


def test_multi_segment_pose_ik(two):
    P = np.array([1800.0, 300.0, 900.0, 200.0, 1200.0, 600.0])
    fk = two.fk(P)
    res = two.ik_pose(fk.position, fk.quaternion)
    assert res.reachable and np.all((res.pressures >= 0) & (res.pressures <= 40e3))
    back = two.fk(res.pressures)
    assert np.linalg.norm(back.position - fk.position) < 1e-6
    assert kin.quaternion_angle_error(back.quaternion, fk.quaternion) < 1e-5
    assert np.abs(res.su - back.su).max() < 1e-9 and res.clamp_distance < 1e-6


# ----------------------------------------------------------------------------- Jacobian

def _fd_pose_jacobian(robot, P, payload, h=2.0):
    cols = []
    for i in range(len(P)):
        dP = np.zeros_like(P)
        dP[i] = h
        a, b = robot.fk(P + dP, payload_kg=payload, tol=1e-13), robot.fk(P - dP, payload_kg=payload, tol=1e-13)
        dp = (a.position - b.position) / (2 * h)
        Rd = a.transform[:3, :3] @ b.transform[:3, :3].T
        w = np.array([Rd[2, 1] - Rd[1, 2], Rd[0, 2] - Rd[2, 0], Rd[1, 0] - Rd[0, 1]]) / 2 / (2 * h)
        cols.append(np.concatenate([dp, w]))
    return np.array(cols).T


@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_pressure_jacobian_matches_finite_differences(name, paper, two):
    robot = paper if name == "paper" else two
    P = np.array([1500.0, 400.0, 900.0] * robot.K)[: 3 * robot.K]
    if robot.K == 2:
        P[3:] = [300.0, 1100.0, 700.0]
    J = robot.jacobian(P, payload_kg=0.1)
    J_fd = _fd_pose_jacobian(robot, P, 0.1)
    scale = np.abs(J_fd).max()
    assert np.abs(J - J_fd).max() < 2e-5 * scale
    # the fixed-force Jacobian misses the load redistribution (different, same order)
    J0 = robot.jacobian(P, payload_kg=0.1, exact=False)
    assert np.abs(J0 - J_fd).max() > 1e-3 * scale


# ----------------------------------------------------------------------------- bad input

def test_pressures_outside_regulator_range(paper):
    with pytest.raises(RangeError, match=r"outside the regulator range \[0, 40000\] Pa"):
        paper.fk([1000.0, -5.0, 0.0])
    with pytest.raises(RangeError, match="regulator range"):
        paper.fk([1000.0, 45000.0, 0.0])
    with pytest.raises(RangeError, match=r"45000 Pa of segment 1 column 3 of point \[1\] is outside"):
        paper.fk([[0.0, 0.0, 0.0], [0.0, 0.0, 45000.0]])
    with pytest.raises(RangeError, match=r"expected \(\.\.\., 3\)"):
        paper.fk([1000.0, 0.0])
    with pytest.raises(RangeError):
        paper.fk([np.nan, 0.0, 0.0])


def test_strain_limit_is_an_error_unless_saturating(paper):
    with pytest.raises(RangeError, match=r"strain .* outside the operating range \[-0.6, 0.6\]"):
        paper.fk([20000.0, 0.0, 0.0])
    fk = paper.fk([20000.0, 0.0, 0.0], saturate=True)
    assert fk.saturated and fk.strains[0].max() == pytest.approx(0.6)


def test_target_outside_workspace_names_nearest_point(paper):
    with pytest.raises(RangeError, match=r"outside the workspace.*nearest reachable point \[") as exc:
        paper.ik([0.15, 0.0, -0.2])
    # the named point is reachable: its own IK succeeds
    text = str(exc.value)
    pt = [float(v) for v in text.split("nearest reachable point [")[1].split("]")[0].split(",")]
    assert np.linalg.norm(np.array(pt) - [0.15, 0.0, -0.2]) > 0.01
    fk = paper.fk(paper.nearest_reachable([0.15, 0.0, -0.2])[0], saturate=True)
    assert np.allclose(fk.position, pt, atol=2e-6)
    with pytest.raises(RangeError, match="no constant-curvature arc"):
        paper.ik([0.0, 0.0, 0.3], nearest=False)  # above the (hanging) base
    soft = paper.ik(np.array([[0.0, 0.0, -0.22], [0.5, 0.0, -0.1]]), strict=False)
    assert soft.reachable.tolist() == [True, False] and soft.reason[1]


def test_payload_beyond_what_the_robot_can_hold(paper):
    with pytest.raises(RangeError, match="beyond what robot 'paper' can hold"):
        paper.fk([0.0, 0.0, 0.0], payload_kg=3.0)
    with pytest.raises(RangeError, match="beyond what"):
        paper.ik([0.0, 0.0, -0.25], payload_kg=3.0)
    with pytest.raises(RangeError, match="payload_kg"):
        paper.fk([0.0, 0.0, 0.0], payload_kg=-0.1)


def test_lut_for_another_design_or_without_tables_is_refused(paper):
    other = coarse_lut(BUILTIN["paper"].designs[0].replace(l0_m=0.05, name="other"))
    with pytest.raises(DesignError, match="LUT is for design 'other'"):
        Robot("paper", lut=other)

    class QueriesOnly:  # the LUT's query methods without its tables
        design = paper.config.designs[0]

        def strain(self, *a, **k):
            return paper.luts[0].strain(*a, **k)

    with pytest.raises(DesignError, match=r"needs an ocm.lut.ActuatorLUT with bending tables"):
        Robot("paper", lut=QueriesOnly())


def test_a_robot_without_a_lut_is_refused_and_a_callable_lut_is_called_per_design(paper):
    with pytest.raises(TypeError, match=r"LUT is required. Pass lut=ocm.default_lut"):
        Robot("paper")
    asked = []
    robot = Robot("paper", lut=lambda design: asked.append(design.name) or paper.luts[0])
    assert asked == ["paper"] and robot.luts[0] is paper.luts[0]
