"""The dynamic model (ocm.dynamics): potential, inertia, energy, statics and small oscillations."""

import math

import numpy as np
import pytest

from ocm.dynamics.model import DynamicModel, DynamicsParams
from ocm.robot.segment import Geometry, RobotModel, tool_position


@pytest.fixture(scope="module")
def dyn():
    return DynamicModel(RobotModel("paper_fit"))


def test_gradient_of_the_potential_is_its_finite_difference(dyn):
    l = dyn.rest_lengths + np.array([0.004, -0.002, 0.001])
    for p, gas in (([8e3, 2e3, 0.0], False), (dyn.content(l, [8e3, 2e3, 0.0]), True)):
        _, g = dyn.potential(l, p, gas)
        h = 1e-6
        fd = [(dyn.potential(l + h * e, p, gas)[0] - dyn.potential(l - h * e, p, gas)[0]) / (2 * h)
              for e in np.eye(3)]
        assert np.allclose(g, fd, rtol=1e-6, atol=1e-7)
    # the chambers' pressure work: the column force is F0 + P A of the maps (affine in P)
    m = dyn.maps
    eps = (l[0] / dyn.floors - dyn.model.segment.spacer) / m.l0 - 1.0
    _, g_p = dyn.potential(l, [8e3, 2e3, 0.0])
    _, g_0 = dyn.potential(l, [0.0, 2e3, 0.0])
    assert g_0[0] - g_p[0] == pytest.approx(float(m.force(eps, 8e3) - m.force(eps, 0.0)), rel=1e-9)
    # ... and that is the LUT's force to the fitted affine error
    assert float(m.force(eps, 8e3)) == pytest.approx(float(dyn.model.ocm_force(np.array([eps]), 8e3)[0]),
                                                      abs=m.affine_error_N + 1e-6)


def test_mass_matrix_is_the_kinetic_energy_of_the_point_masses(dyn):
    """1/2 v.M v against the bodies' speeds by central differences of the segment's own
    tool-position function (eq. 26 arc, an independent implementation)."""
    seg, geo = dyn.model.segment, dyn.model.geometry
    flat = Geometry(d=geo.d, gamma1=geo.gamma1, base=tuple(map(tuple, np.eye(4).tolist())), tool_offset=(0.0, 0.0, 0.0))
    tool = Geometry(d=geo.d, gamma1=geo.gamma1, base=flat.base, tool_offset=geo.tool_offset)
    z0 = dyn.B @ dyn.rest_lengths
    v = np.array([0.03, -0.01, 0.02])  # column rates, m/s
    zdot = dyn.B @ v
    h = 1e-6

    def x(a, z, g):
        return np.array(tool_position((a * z[0], a * z[1], a * z[2]), g))

    ke = 0.0
    masses = list(seg.body_masses) + [dyn.model.config.tool_mass_kg + dyn.payload_kg]
    alphas = list(seg.alphas[1:]) + [1.0]
    for k, (a, m) in enumerate(zip(alphas, masses)):
        g = tool if k == len(masses) - 1 else flat
        xd = (x(a, z0 + h * zdot, g) - x(a, z0 - h * zdot, g)) / (2 * h)
        ke += 0.5 * m * xd @ xd
    assert 0.5 * v @ dyn.M @ v == pytest.approx(ke, rel=1e-7)


def test_energy_is_conserved_with_damping_off_and_valves_shut(dyn):
    """10 s at 1 kHz, closed chambers of isothermal air, the default model (the potential pinned to
    eq. 35's equilibrium): |E - E0| <= 1e-6 of the oscillation energy, about an equilibrium that is
    eq. 35's."""
    dyn = DynamicModel(dyn.model, DynamicsParams(tol_m=1e-13), maps=dyn.maps)
    p = np.array([12e3, 4e3, 0.0])
    l_eq = dyn.static(p)
    c = dyn.content(l_eq, p)  # valves shut at the equilibrium's pressures
    l_star = dyn.static(c, gas=True, l0=l_eq)
    assert np.abs(l_star - l_eq).max() < 1e-9  # shut at rest, it stays there
    assert np.abs(dyn.eq35_force(l_star, c, gas=True)).max() < 1e-6  # N: eq. 35's equilibrium
    assert np.abs(dyn.bias(c, gas=True)).max() > 0.05  # N: which the bare potential's is not
    l = l_star + np.array([0.002, -0.001, 0.0005])
    v = np.array([0.02, 0.0, -0.01])
    e_min = dyn.energy(l_star, np.zeros(3), c, gas=True)
    e0 = dyn.energy(l, v, c, gas=True)
    scale = e0 - e_min
    worst, p_lo, p_hi = 0.0, math.inf, -math.inf
    for _ in range(10_000):
        it = dyn.step(l, v, c, gas=True, damping=False)
        assert it <= dyn.params.max_iter
        worst = max(worst, abs(dyn.energy(l, v, c, gas=True) - e0))
        P = dyn.pressure(l, c)[0]
        p_lo, p_hi = min(p_lo, P), max(p_hi, P)
    assert scale > 1e-4  # J: a real oscillation
    assert p_hi - p_lo > 200.0  # Pa: the gas is compressed and expanded (it stores energy)
    assert worst <= 1e-6 * scale


def _circulation(force, l_c, a=2e-3):
    """(work of ``force(l)`` around a square of side ``a`` in the (l1, l2) plane at ``l_c``, the work
    along its first side) J, Gauss-Legendre on every side."""
    x, w = np.polynomial.legendre.leggauss(8)
    e1, e2 = np.array([a, 0.0, 0.0]), np.array([0.0, a, 0.0])
    corners = [l_c, l_c + e1, l_c + e1 + e2, l_c + e2]
    works = []
    for k in range(4):
        s0, d = corners[k], corners[(k + 1) % 4] - corners[k]
        works.append(sum(0.5 * wk * force(s0 + 0.5 * (1 + xk) * d) @ d for xk, wk in zip(x, w)))
    return sum(works), abs(works[0])


def test_eq35_statics_are_not_conservative_and_the_pinned_potential_is(dyn):
    """Eq. 35's floor-by-floor force is not a gradient: its work around a closed 2 mm square is about
    1e-3 of the work along one side and its stiffness is unsymmetric by some 1e-4, which is why the
    model integrates the potential and takes from eq. 35 only where it rests. The model's force
    (the potential minus its constant bias): round-off around the loop, and zero where eq. 35's is."""
    p = np.array([12e3, 4e3, 0.0])
    c = dyn.content(dyn.static(p), p)
    l_star = dyn.static(c, gas=True)
    loop, side = _circulation(lambda x: dyn.eq35_force(x, c, True), l_star)
    assert 1e-4 < abs(loop) / side < 2e-2
    loop, side = _circulation(lambda x: dyn.force(x, c, True), l_star)
    assert abs(loop) / side < 1e-9
    h = 1e-7
    K = np.column_stack([(dyn.eq35_force(l_star + h * e, c, True) - dyn.eq35_force(l_star - h * e, c, True)) / (2 * h)
                         for e in np.eye(3)])
    assert 1e-4 < np.linalg.norm(K - K.T) / np.linalg.norm(K) < 1e-2
    # the model rests where eq. 35's force vanishes; their stiffnesses differ by the models' few per cent
    assert np.abs(dyn.eq35_force(l_star, c, True)).max() < 1e-6
    assert np.linalg.norm(dyn.hessian(l_star, c, True) - K) / np.linalg.norm(K) < 0.1


@pytest.mark.parametrize("p", [(15e3, 5e3, 0.0), (0.0, 0.0, 0.0), (5e3, 20e3, 12e3)])
def test_motion_settles_to_the_fk_pose_at_constant_pressure(dyn, p):
    """Damped motion from rest length at held pressures ends within 1e-6 m of Robot.fk's
    equilibrium (eq. 35): column lengths and tool position (the same model as the energy test)."""
    p = np.array(p)
    l, v = dyn.rest_lengths.copy(), np.zeros(3)
    for _ in range(2500):
        dyn.step(l, v, p)
    fk = dyn.model.equilibrium(p)
    assert not fk.saturated
    assert np.abs(l - fk.lengths).max() < 1e-6
    _, pos = dyn.pose(l)
    assert np.abs(pos - fk.position).max() < 1e-6
    assert np.abs(v).max() < 1e-5  # at rest, not passing through
    # the potential's virtual-work statics (uniform floors) are a different static model
    pot = DynamicModel(dyn.model, DynamicsParams(statics="potential"), maps=dyn.maps)
    assert np.linalg.norm(pot.pose(pot.static(p))[1] - fk.position) > 5e-5


def test_with_a_tool_force_and_a_payload_the_model_rests_at_the_fk_pose_and_conserves_energy(dyn):
    """Eq. 35's equilibrium with a payload and a tool force (``RobotModel.equilibrium``) is the
    model's rest point; with the force held the undamped motion conserves ``v.M v/2 + W - f.x_tool -
    b.l`` (the tool force inside the discrete gradient)."""
    d = DynamicModel(dyn.model, DynamicsParams(tol_m=1e-13), maps=dyn.maps, payload_kg=0.1)
    p, f_world = np.array([10e3, 2e3, 6e3]), np.array([1.5, -0.5, -3.0])
    fb = d.tool_force(f_world)
    fk = d.model.equilibrium(p, payload_kg=0.1, f_ext=f_world)
    l_eq = d.static(p, f_base=fb)
    assert np.abs(l_eq - fk.lengths).max() < 1e-9
    d.set_payload(0.3)  # a new payload: a new equilibrium, not the cached one
    assert np.abs(d.static(p, f_base=fb) - d.model.equilibrium(p, payload_kg=0.3, f_ext=f_world).lengths).max() < 1e-9
    l, v = d.static(p, f_base=fb) + np.array([0.002, -0.001, 0.0]), np.array([0.0, 0.01, 0.0])
    e0 = d.energy(l, v, p, f_base=fb)
    worst = 0.0
    for _ in range(2000):
        d.step(l, v, p, f_base=fb, damping=False)
        worst = max(worst, abs(d.energy(l, v, p, f_base=fb) - e0))
    assert worst <= 1e-6 * (e0 - d.energy(d.static(p, f_base=fb), np.zeros(3), p, f_base=fb))


def test_a_failed_pin_is_refused_and_leaves_no_stale_or_nan_bias(dyn):
    from ocm.errors import DesignError

    d = DynamicModel(dyn.model, maps=dyn.maps)
    p = np.array([8e3, 0.0, 3e3])
    good = d.bias(p)
    with pytest.raises(DesignError, match="equilibrium not found"):
        d.bias([np.nan, 0.0, 0.0])
    assert np.array_equal(d.bias(p), good)  # recomputed, not the failed call's
    assert np.isfinite(d.static(p)).all()


def test_filling_through_the_tubes_the_bias_tracks_eq35_right_after_a_held_static(dyn):
    """After a held-pressure static (the twin's reset and settle) the tube-fed steps track eq. 35's
    equilibrium for each step's contents: through a 25/0/10 -> 0 kPa step the carried bias stays
    within 0.02 N of a fresh solve at every step (a chord Jacobian left from the held solve, where
    the trapped air's stiffness is missing, diverged to 3.9 N here)."""
    d = DynamicModel(dyn.model, maps=dyn.maps)
    fresh = DynamicModel(dyn.model, maps=dyn.maps)
    p0 = np.array([25e3, 0.0, 10e3])
    l, v = d.static(p0), np.zeros(3)
    c = d.content(l, p0)
    worst = 0.0
    for _ in range(100):
        d.advance(l, v, c, np.zeros(3), np.zeros(3), 1)
        worst = max(worst, np.abs(d._bias - fresh.bias(c, gas=True)).max())
    assert worst < 0.02, worst
    assert np.abs(fresh.bias(c, gas=True)).max() > 0.05  # N: the bias tracked is not nothing


@pytest.mark.parametrize("gas", [False, True])
def test_small_oscillations_have_the_frequencies_of_the_linearised_model(dyn, gas):
    p = np.array([12e3, 4e3, 0.0])
    l_eq = dyn.static(p)
    q = dyn.content(l_eq, p) if gas else p
    l_eq = dyn.static(q, gas=gas, l0=l_eq)
    f_lin, shapes = dyn.modes(l_eq, q, gas)
    dt = dyn.params.dt_s
    for k in range(3):
        shape = shapes[:, k] / np.abs(shapes[:, k]).max()
        l, v = l_eq + 1e-6 * shape, np.zeros(3)
        n = int(round(6.0 / f_lin[k] / dt))
        # the modal coordinate: M-orthogonal projection on the mode
        w = dyn.M @ shape
        y = np.empty(n)
        off = 0.0  # the largest part of the motion outside the mode's shape (m)
        for i in range(n):
            dyn.step(l, v, q, gas, damping=False)
            x = l - l_eq
            y[i] = w @ x
            off = max(off, np.abs(x - (x @ shape) / (shape @ shape) * shape).max())
        s = np.sign(y)
        idx = np.flatnonzero(s[1:] != s[:-1])
        tz = (idx + y[idx] / (y[idx] - y[idx + 1])) * dt  # interpolated zero crossings
        assert len(tz) >= 11  # six periods simulated: twelve crossings, one may fall on the ends
        period = 2.0 * (tz[-1] - tz[0]) / (len(tz) - 1)
        assert abs(1.0 / period / f_lin[k] - 1.0) < 0.01
        # started on the mode's shape, the motion stays on it (a wrong or mixed shape would not: the
        # two bending modes are 0.3 % apart, and six periods shift them by 0.1 rad): below 1 % of 1e-6 m
        assert off < 1e-8, off
    # the modes are eigenpairs of K x = (2 pi f)^2 M x with the finite-difference Hessian K
    K = dyn.hessian(l_eq, q, gas)
    for k in range(3):
        x = shapes[:, k]
        np.testing.assert_allclose(K @ x, (2 * np.pi * f_lin[k]) ** 2 * (dyn.M @ x), rtol=1e-6,
                                   atol=1e-9 * np.abs(K).max() * np.abs(x).max())
    assert np.all(np.diff(f_lin) > 0) and f_lin[0] > 0  # three distinct positive frequencies


def test_a_chamber_fills_through_the_tube_as_the_isothermal_laminar_closed_form():
    """Fixed volume: dP/dt = kappa (Pr^2 - P^2)/(2V), so P(t) = Pr tanh(Pr kappa t/(2V) + atanh(P0/Pr))."""
    from ocm.dynamics.pneumatics import PneumaticParams, fill

    pn = PneumaticParams()
    kappa, V, Pr, P0 = pn.conductance, 1.4e-4, 130e3, 101_325.0
    dt, c = 1e-5, P0 * V
    t_end = 0.05
    for _ in range(int(round(t_end / dt))):
        c = fill(c, V, Pr, kappa, 1e9, dt)
    exact = Pr * math.tanh(Pr * kappa * t_end / (2 * V) + math.atanh(P0 / Pr))
    assert c / V == pytest.approx(exact, rel=1e-4)  # implicit Euler, first order in dt
    assert c / V - P0 > 0.5 * (Pr - P0)  # it did fill: the check is not at a fixed point
    # the regulator's rated flow caps the rate
    q = pn.flow_limit(101_325.0)
    assert fill(P0 * V, V, 400e3, kappa, q, 1e-3) - P0 * V == pytest.approx(q * 1e-3, rel=1e-12)


def test_channels_filled_through_the_tubes_settle_at_the_regulator_pressure(dyn):
    p = np.array([10e3, 3e3, 0.0])
    l, v = dyn.rest_lengths.copy(), np.zeros(3)
    c = dyn.content(l, np.zeros(3))
    chamber = dyn.advance(l, v, c, p, p, 3000)
    assert np.abs(chamber - p).max() < 0.01
    assert np.abs(l - dyn.static(p)).max() < 1e-6


def test_fit_dynamics_recovers_the_damping_and_tube_of_a_twin_log(dyn, tmp_path):
    """A step response of the dynamic truth with known damping and tube and a payload that drops,
    written as ocm simulate writes it (the tool load a column), read back and fitted: both within 5 %."""
    from ocm.dynamics.identify import fit_dynamics, read_log
    from ocm.dynamics.pneumatics import PneumaticParams
    from ocm.twin.simulate import simulate, write_csv

    truth = dict(dynamics=DynamicsParams(column_damping_Ns_per_m=6.0),
                 pneumatics=PneumaticParams(tube_inner_diameter_m=1.8e-3))
    sim = simulate("paper_fit", (0.0, 0.0, 0.0), 1.2, "dynamic", step_at_s=0.1,
                   step_pressures=(12e3, 0.0, 4e3), payload_kg=0.25, drop_at_s=0.7, **truth)
    write_csv(sim, tmp_path / "trajectory.csv")
    log = read_log(tmp_path / "trajectory.csv")
    assert log.tool_load[0] == pytest.approx(0.25 * 9.81, rel=1e-3) and log.tool_load[-1] == 0.0
    model = DynamicModel(dyn.model, maps=dyn.maps)
    fit = fit_dynamics(model, log)
    assert fit.column_damping_Ns_per_m == pytest.approx(6.0, rel=0.05)
    assert fit.tube_inner_diameter_m == pytest.approx(1.8e-3, rel=0.05)
    assert fit.rmse_position_m < 1e-4


def test_a_step_log_without_the_regulator_pressures_is_refused_naming_them(tmp_path):
    from ocm.dynamics.identify import read_log
    from ocm.errors import DataError

    f = tmp_path / "log.csv"
    f.write_text("t_s,x_world_m,y_world_m,z_world_m\n0,0,0,-0.2\n0.01,0,0,-0.2\n0.02,0,0,-0.2\n")
    with pytest.raises(DataError, match="p1_regulator_Pa"):
        read_log(f)


def test_the_shipped_step_example_is_fitted_back_to_its_damping_and_tube(tmp_path):
    """`ocm fit dynamics` on src/ocm/data/step_example.csv (examples/make_fit_examples.py: damping
    6 N s/m, tube 1.8 mm, noise 0.05 mm and 50 Pa) recovers both within 5 %, down to the noise."""
    import tomllib
    from pathlib import Path

    from click.testing import CliRunner

    from ocm.cli import cli

    data = Path(__file__).resolve().parents[1] / "src" / "ocm" / "data" / "step_example.csv"
    out = tmp_path / "dynamics.toml"
    r = CliRunner().invoke(cli, ["fit", "dynamics", str(data), "--out", str(out)])
    assert r.exit_code == 0, r.output
    fit = tomllib.loads(out.read_text())["dynamics"]
    assert fit["column_damping_Ns_per_m"] == pytest.approx(6.0, rel=0.05)
    assert fit["tube_inner_diameter_m"] == pytest.approx(1.8e-3, rel=0.05)
    assert 0.8 * 5e-5 < fit["rmse_position_m"] < 1.2 * 5e-5  # the residual is the position noise
