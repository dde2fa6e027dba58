"""The per-layer OCM model: geometry, energies, F_A and M, each against an
independent value."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from ocm import elements as el
from ocm import kernels
from ocm.actuator import Actuator
from ocm.design import PAPER
from ocm.energy import evaluate
from ocm.layer import LayerGeometry


@pytest.fixture(scope="module")
def act():
    return Actuator(PAPER)


@pytest.fixture(scope="module")
def pres():
    return Actuator(PAPER, inner="prescribed")


def design_n(n, theta_d=None):
    """A design with n sides whose rest height fits (l0/N < h_max)."""
    theta_d = math.pi / (2 * n) if theta_d is None else theta_d
    h_max = PAPER.L_m * math.tan(theta_d)
    return PAPER.replace(name=f"n{n}", n=n, theta_d_rad=theta_d, l0_m=0.3 * h_max * PAPER.N, strain_max=0.6)


# --- geometry ---------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 4, 6])
def test_counts(n):
    g = LayerGeometry(design_n(n))
    assert (g.mesh.n_nodes, len(g.bars), len(g.hinges), len(g.facets)) == (4 * n, 10 * n, 8 * n, 6 * n)
    # every facet edge is a bar; every bar but the 2n end-ring edges has exactly one hinge
    bars = {tuple(sorted(b)) for b in g.bars}
    edges = {tuple(sorted((f[c], f[(c + 1) % 3]))) for f in g.facets for c in range(3)}
    assert edges == bars
    assert len({tuple(sorted(h[1:3])) for h in g.hinges}) == 8 * n


@pytest.mark.parametrize("n", [3, 4, 5, 6, 8])
@pytest.mark.parametrize("theta_d", [0.25, 0.6, 1.1])
def test_deployed_prism_is_stress_free_at_h_max(n, theta_d):
    """At h = L tan(theta_d) the layer is a prism with every bar at its pattern length."""
    d = PAPER.replace(n=n, theta_d_rad=theta_d, l0_m=0.5 * PAPER.N * PAPER.L_m * math.tan(theta_d), strain_max=0.6)
    g = LayerGeometry(d)
    assert d.h_max == pytest.approx(d.L_m * math.tan(theta_d), rel=1e-15)
    r, rho = g.prescribed_radii(d.h_max)
    assert r == pytest.approx(d.ring_radius * math.cos(math.pi / n), rel=1e-12)
    X = g.nodes(d.h_max, r, rho)
    lengths, _ = el.bar(X[g.bars[:, 0]], X[g.bars[:, 1]])
    np.testing.assert_allclose(lengths, g.pattern_lengths, rtol=1e-12)


def _min_flat_misfit(design):
    """Smallest sum of squared pattern-length misfits at h = 0 over the inner radii (m^2)."""
    g = LayerGeometry(design)

    def misfit(x):
        X = g.nodes(0.0, x[0], x[1])
        with np.errstate(invalid="ignore", divide="ignore"):  # a virtual crease may reach zero length at h = 0
            lengths, _ = el.bar(X[g.bars[:, 0]], X[g.bars[:, 1]])
        return np.sum((lengths - g.pattern_lengths) ** 2) / design.L_m**2

    R = design.ring_radius
    best = min(
        (minimize(misfit, x0, method="Nelder-Mead", options=dict(xatol=1e-12, fatol=1e-16, maxiter=4000))
         for x0 in ([R, R * 0.9], [1.1 * R, R], [0.9 * R, 0.8 * R])),
        key=lambda res: res.fun,
    )
    return best.fun


@pytest.mark.parametrize("n", [3, 4, 6])
def test_flat_folded_state_exists_exactly_when_theta_d_is_pi_over_2n(n):
    base = math.pi / (2 * n)
    assert design_n(n).flat_foldable
    assert _min_flat_misfit(design_n(n)) < 1e-14
    for off in (-0.05, 0.05):
        d = design_n(n, base + off)
        assert not d.flat_foldable
        assert _min_flat_misfit(d) > 1e-6


def test_end_ring_bars_keep_their_length(act, pres):
    """End rings are inextensible in every kinematics; the prescribed path also keeps the
    diagonals and middle half-edges at pattern length."""
    g = act.geometry
    st = act.axial(np.linspace(-0.9, 2.0, 7), 2.5e4)
    h = PAPER.h0 * (1 + st.strain)
    X = g.nodes(h, st.r, st.rho)
    lengths, _ = el.bar(X[..., g.bars[:, 0], :], X[..., g.bars[:, 1], :])
    ring = np.isin(np.arange(len(g.bars)) % 10, [0, 1])
    np.testing.assert_allclose(lengths[:, ring], PAPER.L_m, rtol=1e-12)
    # bent layers too
    Xb = g.nodes(PAPER.h0, st.r[2], st.rho[2], psi=0.15)
    lb, _ = el.bar(Xb[g.bars[:, 0]], Xb[g.bars[:, 1]])
    np.testing.assert_allclose(lb[ring], PAPER.L_m, rtol=1e-12)
    # prescribed path: diagonals and half-edges at pattern length over the whole range
    hp = np.linspace(1e-4, PAPER.h_max, 9)
    r, rho = g.prescribed_radii(hp)
    Xp = g.nodes(hp, r, rho)
    lp, _ = el.bar(Xp[..., g.bars[:, 0], :], Xp[..., g.bars[:, 1], :])
    keep = np.isin(np.arange(len(g.bars)) % 10, [0, 1, 2, 3, 4, 5, 6, 7])
    np.testing.assert_allclose(lp[:, keep], np.broadcast_to(g.pattern_lengths[keep], lp[:, keep].shape), rtol=1e-12)


def test_volume_two_methods_agree(act):
    g = act.geometry
    h = np.array([0.5e-3, 4e-3, 9e-3, 12e-3])
    r = np.array([0.0226, 0.0209, 0.0195, 0.0160])
    rho = np.array([0.0150, 0.0174, 0.0200, 0.0215])
    tet = evaluate(g.nodes(h, r, rho), g.mesh, act.reference, 1.0, 1.0, 0.0).volume
    np.testing.assert_allclose(tet, g.section_volume(h, r, rho), rtol=1e-9)
    # the symmetric (representative) mesh gives the same volume and energy
    mesh, ref = act._sym
    full = evaluate(g.nodes(h, r, rho), g.mesh, act.reference, 1300.0, 0.1, 3e4)
    sym = evaluate(g.nodes(h, r, rho), mesh, ref, 1300.0, 0.1, 3e4)
    np.testing.assert_allclose(sym.total, full.total, rtol=1e-12)
    np.testing.assert_allclose(sym.volume, full.volume, rtol=1e-12)


# --- energies and forces ----------------------------------------------------------
def test_rest_state_has_zero_energy_and_force(act, pres):
    for model in (act, pres):
        st = model.axial(0.0, 0.0)
        assert abs(st.energy) < 1e-18
        assert abs(st.force) < 1e-12
        assert st.volume == pytest.approx(PAPER.N * act.geometry.section_volume(PAPER.h0, *act.rest_radii), rel=1e-12)


def test_force_is_minus_the_length_derivative_of_the_relaxed_energy(act):
    """F_A = -dPi*/dl with Pi* the energy at the inner-node minimiser (envelope theorem)."""
    eps = np.array([-0.7, -0.3, 0.2, 0.9, 1.6])
    dl = 1e-7
    for P in (0.0, 1.5e4, 3e4):
        st = act.axial(eps, P)
        up, dn = act.axial(eps + dl / PAPER.l0_m, P), act.axial(eps - dl / PAPER.l0_m, P)
        np.testing.assert_allclose(st.force, -(up.energy - dn.energy) / (2 * dl), rtol=1e-6)
        np.testing.assert_allclose(st.dforce_dl, (up.force - dn.force) / (2 * dl), rtol=1e-6)
        np.testing.assert_allclose(st.area, (up.volume - dn.volume) / (2 * dl), rtol=1e-6)


def test_prescribed_path_derivatives(pres):
    eps = np.array([-0.8, -0.2, 0.4, 1.2])
    dl = 1e-7
    st = pres.axial(eps, 2e4)
    up, dn = pres.axial(eps + dl / PAPER.l0_m, 2e4), pres.axial(eps - dl / PAPER.l0_m, 2e4)
    np.testing.assert_allclose(st.force, -(up.energy - dn.energy) / (2 * dl), rtol=1e-6)
    np.testing.assert_allclose(st.dforce_dl, (up.force - dn.force) / (2 * dl), rtol=1e-6)


def test_pressure_derivative_is_the_effective_area(act, pres):
    """dF/dP at fixed eps equals dV/dl along the equilibrium path (Maxwell relation of the
    envelope); on the prescribed path F is exactly affine in P with slope dV/dl."""
    eps = np.array([-0.5, 0.0, 0.5, 1.0])
    dP = 10.0
    for P in (0.0, 2e4):
        st = act.axial(eps, P)
        slope = (act.force(eps, P + dP) - act.force(eps, P - dP)) / (2 * dP)
        np.testing.assert_allclose(slope, st.area, rtol=1e-6)
    F0, F1, F2 = (pres.force(eps, P) for P in (0.0, 1e4, 3e4))
    np.testing.assert_allclose(F2 - F0, 3 * (F1 - F0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose((F1 - F0) / 1e4, pres.axial(eps, 0.0).area, rtol=1e-10)


def test_magnitudes_on_the_papers_scale(act):
    blocked = act.force(0.0, np.array([1e4, 2e4, 3e4]))
    assert 10.0 <= blocked[2] <= 40.0
    assert blocked[0] == pytest.approx(blocked[2] / 3, rel=0.1)  # nearly linear in P
    spring = act.force(np.array([-0.6, 0.6]), 0.0)
    assert 0.5 < spring[0] < 20.0 and -20.0 < spring[1] < -0.5  # pushes when compressed, pulls when stretched
    # effective area at rest is larger than the square's L^2 (bulging mid sections)
    assert act.axial(0.0, 0.0).area > PAPER.L_m**2


def test_force_decreases_with_strain_over_the_operating_range(act):
    eps = np.linspace(-0.6, 0.6, 61)[:, None]
    st = act.axial(eps, np.arange(0, 40001, 5000.0)[None, :])
    assert np.all(st.dforce_dl < 0)
    assert np.all(np.diff(st.force, axis=0) < 0)


# --- bending ----------------------------------------------------------------------
def test_bending_at_zero_angle_is_the_axial_geometry(act):
    g = act.geometry
    for h, r, rho in ((0.003, 0.0212, 0.017), (0.009, 0.0199, 0.0195)):
        np.testing.assert_allclose(g.nodes(h, r, rho, psi=0.0), g.nodes(h, r, rho), atol=1e-15)
    b = act.bend(0.0, PAPER.l0_m * 1.3, 1e4)
    assert b.moment == pytest.approx(0.0, abs=1e-15)
    assert b.s == pytest.approx(PAPER.l0_m * 1.3, rel=1e-14)
    assert b.energy == pytest.approx(act.axial(0.3, 1e4).energy, rel=1e-12)


def test_moment_is_the_angle_derivative_of_the_energy(act):
    phi = np.array([0.2, 0.6, 1.2])
    d = 1e-6
    for eps0, P in ((0.3, 0.0), (0.6, 2e4)):
        s = PAPER.l0_m * (1 + eps0)
        b = act.bend(phi, s, P)
        up, dn = act.bend(phi + d, s, P), act.bend(phi - d, s, P)
        np.testing.assert_allclose(b.moment, (up.energy - dn.energy) / (2 * d), rtol=1e-6)
        np.testing.assert_allclose(b.dmoment_dphi, (up.moment - dn.moment) / (2 * d), rtol=1e-5)
        assert np.all(b.moment > 0) and np.all(np.diff(b.moment) > 0)


def test_bending_broadcasts_over_two_dimensional_batches(act):
    s = PAPER.l0_m * np.array([[1.1], [1.3]])
    phi = np.array([[0.2, 0.5, 0.9]])
    grid = act.bend(phi, s, 1e4).moment
    assert grid.shape == (2, 3)
    assert grid[1, 2] == pytest.approx(act.bend(0.9, PAPER.l0_m * 1.3, 1e4).moment, rel=1e-12)


def test_backbone_length_during_bending_matches_the_derivation(act):
    """s from the node positions (circle through the three ring centres) equals the closed
    form s = h (psi/2)/sin(psi/2); its largest deviation from h at h = 6 mm is
    h (x/sin x - 1) with sin x = h/(2R) (delta_l -> h/2). The paper quotes 0.183 mm."""
    g, R = act.geometry, PAPER.ring_radius
    h = 6e-3
    psi = np.linspace(0.01, 2 * np.arcsin(h / (2 * R)) * 0.999, 25)
    X = g.nodes(h, 0.02, 0.018, psi)
    n = PAPER.n
    c0, c1, cm = X[:, 4 * n], X[:, 4 * n + 1], X[:, 4 * n + 2]
    chord = np.linalg.norm(c1 - c0, axis=-1)
    sagitta = np.linalg.norm(cm - (c0 + c1) / 2, axis=-1)
    radius = (chord**2 / 4 + sagitta**2) / (2 * sagitta)
    s_nodes = 2 * radius * np.arcsin(chord / (2 * radius))
    _, _, s_closed = act.bend_geometry(h, psi)
    np.testing.assert_allclose(s_nodes, s_closed, rtol=1e-9)
    np.testing.assert_allclose(chord, h, rtol=1e-12)
    x = np.arcsin(h / (2 * R))
    max_dev = h * (x / np.sin(x) - 1)
    assert np.max(s_closed - h) == pytest.approx(max_dev, rel=3e-3)
    assert max_dev == pytest.approx(2.02e-5, rel=0.01)  # 0.020 mm, reported in docs/model.md


def test_bending_volume_is_invariant_at_fixed_chord_and_falls_at_fixed_backbone(act):
    """A layer bent about its arc keeps its volume exactly while the chord height is held
    (any volume origin); at fixed backbone length s the chord shortens by s (1 - sin x/x)
    and the volume falls by about dV/dl times that (Fig. 3B)."""
    from ocm import elements as el

    g = act.geometry
    t = g.mesh.tets
    vols = []
    for psi in (0.0, 0.1, 0.25):
        X = g.nodes(0.006, 0.0205, 0.0178, psi)
        for origin in (X[t[:, 0]], np.array([0.05, -0.02, 0.3])):
            vols.append(el.tet(origin, X[t[:, 1]], X[t[:, 2]], X[t[:, 3]])[0].sum())
    np.testing.assert_allclose(vols, vols[0], rtol=1e-12)

    phi = np.array([0.3, 0.9])
    b = act.bend(phi, PAPER.l0_m * 1.5, 0.0)
    x = phi / (2 * PAPER.N)
    dl = b.s * (1 - np.sin(x) / x)  # shortening of the whole actuator's chord sum
    area = act.axial(0.5, 0.0).area
    np.testing.assert_allclose(b.volume_change, -area * dl, rtol=2e-2)
    assert b.volume_change[1] / b.volume_change[0] == pytest.approx(9.0, rel=2e-2)


def test_pressure_stiffens_bending_at_fixed_backbone(act):
    m0 = act.bend(0.8, PAPER.l0_m * 1.3, 0.0).moment
    m3 = act.bend(0.8, PAPER.l0_m * 1.3, 3e4).moment
    assert m3 > m0


# --- the compiled bending kernel -----------------------------------------------------
def _bend_kernel(act, mesh, ref, s_layer, psi, P, beta=0.0, order=2):
    g, d = act.geometry, act.design
    unit, tau, kind = g._local
    c, sn = np.cos(beta), np.sin(beta)
    unit = np.ascontiguousarray(unit[:, :2] @ np.array([[c, sn], [-sn, c]]))
    r, rho, *_ = act.inner_radii(s_layer, P)
    n = np.size(psi)
    full = [np.broadcast_to(np.asarray(a, float), (n,)).copy() for a in (s_layer, psi, r, rho, P)]
    return kernels.bend_batch(*full, unit, tau, kind.astype(np.int64), d.ring_radius, mesh.bars, mesh.hinges,
                              mesh.tets, mesh.bar_weight, mesh.hinge_weight, mesh.tet_weight, ref.bar_length,
                              ref.hinge_angle, ref.volume, d.k_b_N_per_m, d.k_h_N, order)


def test_bent_coordinates_of_the_kernel_equal_the_layer_nodes(act):
    """_bent_state's X equals LayerGeometry.nodes; its D, D2 equal central differences of X
    along the path h(psi) = s sin(psi/2)/(psi/2) at fixed s."""
    g, d = act.geometry, act.design
    unit, tau, kind = g._local
    s_l, r, rho, beta = 0.0062, 0.0205, 0.0178, 0.3
    c, sn = np.cos(beta), np.sin(beta)
    u2 = np.ascontiguousarray(unit[:, :2] @ np.array([[c, sn], [-sn, c]]))
    npt = len(tau)

    def state(psi):
        X, D, D2 = np.empty((npt, 3)), np.empty((1, npt, 3)), np.empty((1, 1, npt, 3))
        cc, dc, d2c = kernels.sinc_half(psi / 2)
        kernels._bent_state(s_l * cc, s_l * dc / 2, s_l * d2c / 4, r, rho, psi, u2, tau, kind.astype(np.int64),
                            d.ring_radius, X, D, D2)
        return s_l * cc, X, D[0], D2[0, 0]

    for psi in (0.0, 0.05, 0.2):
        h, X, D, D2 = state(psi)
        np.testing.assert_allclose(X, g.nodes(h, r, rho, psi, beta), rtol=0, atol=1e-15)
        e = 1e-6
        (_, Xp, Dp, _), (_, Xm, Dm, _) = state(psi + e), state(psi - e)
        np.testing.assert_allclose(D, (Xp - Xm) / (2 * e), rtol=0, atol=1e-9)
        np.testing.assert_allclose(D2, (Dp - Dm) / (2 * e), rtol=0, atol=1e-8)


def test_mirror_mesh_equals_the_full_mesh_on_bent_layers(act):
    mesh, ref = act._mirror
    g = act.geometry
    n = g.n
    assert len(mesh.bars) < len(g.mesh.bars) and mesh.bar_weight.sum() == 10 * n
    assert mesh.hinge_weight.sum() == 8 * n and mesh.tet_weight.sum() == len(g.mesh.tets)
    psi = np.array([0.0, 0.02, 0.09, 0.15])
    for P in (0.0, 2.5e4):
        a = _bend_kernel(act, mesh, ref, 0.0058, psi, P)
        b = _bend_kernel(act, g.mesh, act.reference, 0.0058, psi, P)
        for x, y in zip(a, b):
            np.testing.assert_allclose(x, y, rtol=1e-11, atol=1e-13 * np.abs(y).max())


def test_a_pattern_turned_by_one_sector_bends_like_the_unturned_one(act):
    """beta = 2 pi/n maps the pattern onto itself: the full-mesh path at that beta equals the
    mirror-mesh path at beta = 0 (two evaluation routes through Actuator.bend)."""
    phi = np.array([0.1, 0.5, 0.9])
    s = act.design.l0_m * 1.2
    a = act.bend(phi, s, 1.5e4)
    b = act.bend(phi, s, 1.5e4, beta=2 * np.pi / act.design.n)
    np.testing.assert_allclose(b.moment, a.moment, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(b.dmoment_dphi, a.dmoment_dphi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.energy, a.energy, rtol=1e-10, atol=1e-16)
    # moment() is the gradient-only route to the same value
    np.testing.assert_allclose(act.moment(phi, s, 1.5e4), a.moment, rtol=1e-12, atol=1e-16)


def test_bending_calls_take_angle_then_backbone_length_then_pressure(act):
    """One argument order for every bending call (docs/model.md "Argument order"): at (phi, s) =
    (0.03 rad, 45 mm) the swapped call (0.045 rad, 30 mm) is also inside the ranges, and differs."""
    import inspect

    from ocm.lut.query import ActuatorLUT
    from ocm.stack.solve import Stack

    phi, s, P = 0.03, 0.045, 1e4
    M = float(act.moment(phi, s, P))
    b = act.bend(phi, s, P)
    assert (float(b.phi), float(b.s)) == (phi, s)
    assert float(b.moment) == pytest.approx(M, rel=1e-12)
    assert float(act.moment(P=P, s=s, phi=phi)) == M
    assert abs(float(act.moment(s, phi, P)) - M) > 0.2 * abs(M)
    for fn, names in ((Actuator.bend, ["phi", "s", "P"]), (Actuator.moment, ["phi", "s", "P"]),
                      (ActuatorLUT.moment, ["phi", "s", "pressure"]), (ActuatorLUT.phi, ["moment", "s", "pressure"]),
                      (Stack.bend, ["phis", "length", "pressure"])):
        assert list(inspect.signature(fn).parameters)[1:4] == names, fn.__qualname__
