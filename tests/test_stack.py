"""The full N-layer bar-and-hinge model (ocm.stack): mesh, exact derivatives, volume,
equivalence with the per-layer model, energy bookkeeping, symmetry, loading modes and
bad input."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from ocm.actuator import Actuator
from ocm.design import PAPER
from ocm.errors import ConvergenceError, RangeError
from ocm.layer import LayerGeometry
from ocm.stack import Gas, Stack, StackMesh, stack_axial_force
from ocm.stack.energy import FOLD_LIMIT, StackModel, _fold_c, enclosed_volume, fold_law
from ocm.stack.solve import P_ATM, _Layout

SMALL = PAPER.replace(N=3, l0_m=0.012)  # same layer, three layers: fast derivative checks


def band_to_dense(ab, n, u):
    K = np.zeros((n, n))
    for j in range(n):
        i = np.arange(max(0, j - u), min(n, j + u + 1))
        K[i, j] = ab[u + i - j, j]
    return K


def random_state(mesh, rng, amp=4e-4):
    """A generic state: the rest shape squashed axially and perturbed node by node."""
    return mesh.rest_nodes * np.array([1.0, 1.0, 0.75]) + rng.normal(0.0, amp, mesh.rest_nodes.shape)


# --- mesh ---------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 4, 6])
def test_counts(n):
    d = PAPER.replace(n=n)
    N = d.N
    on, off = StackMesh(d, True), StackMesh(d, False)
    assert on.n_nodes == n * (3 * N + 1)
    assert len(on.bars) == 10 * n * N - n * (N - 1)
    assert len(np.unique(np.sort(on.bars, axis=1), axis=0)) == len(on.bars)
    assert len(off.hinges) == 8 * n * N  # the per-layer count, N times
    assert len(on.hinges) == 8 * n * N + n * (N - 1)  # plus the shared-ring creases
    assert on.ring_crease.sum() == n * (N - 1)
    assert len(on.facets) == 6 * n * N


def test_rest_state_and_volume():
    st = Stack(PAPER)
    rest = st.rest_state()
    assert abs(rest.force) < 1e-12 and abs(rest.energy) < 1e-20
    geo, act = LayerGeometry(PAPER), Actuator(PAPER)
    r0, rho0 = act.rest_radii
    V_layer = float(geo.section_volume(PAPER.h0, r0, rho0))
    assert st.model.ref.volume == pytest.approx(PAPER.N * V_layer, rel=1e-12)


# --- exact derivatives --------------------------------------------------------------------
@pytest.mark.parametrize("ring_creases", [True, False])
def test_gradient_and_sparse_tangent_match_central_differences(ring_creases):
    rng = np.random.default_rng(1)
    # a wide linear band (60 deg) puts creases of the squashed state in the stiffening branch
    model = StackModel(StackMesh(SMALL, ring_creases), fold_limit=math.radians(60))
    X = random_state(model.mesh, rng)
    P = 30e3
    E = model.evaluate(X, P, order=2)
    assert np.any(E.theta < model.ref.fold_lo), "no crease in the stiffening branch"
    K = model.tangent(E)
    assert isinstance(K, sp.csr_matrix)
    assert abs(K - K.T).max() <= 1e-12 * abs(K).max()
    x, g = X.ravel(), E.grad.ravel()
    h = 1e-7
    for i in rng.choice(len(x), 12, replace=False):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        Ep, Em = model.evaluate(xp.reshape(-1, 3), P, order=1), model.evaluate(xm.reshape(-1, 3), P, order=1)
        assert (Ep.total - Em.total) / (2 * h) == pytest.approx(g[i], abs=1e-6 * np.abs(g).max())
        fd = (Ep.grad.ravel() - Em.grad.ravel()) / (2 * h)
        assert np.max(np.abs(fd - K[:, i].toarray().ravel())) <= 1e-6 * abs(K).max()


def test_compiled_reduced_system_equals_the_vectorised_sparse_tangent():
    """The solver's banded system (compiled, frames and shared dofs) = T^T K T, T^T g."""
    rng = np.random.default_rng(2)
    for ends, rings in (("plates", "free"), ("free", "free"), ("plates", "rigid")):
        st = Stack(SMALL, ends=ends, rings=rings)
        lay = st.axial_layout
        q = lay.dofs_of(random_state(st.mesh, rng))
        X = lay.nodes(q)
        P = 30e3
        E = st.model.evaluate(X, P, order=2)
        Ub, Uh, V, margin, g, gv, ab = lay.system(st.model, X, -P, 2)
        assert Ub + Uh - P * (V - st.model.ref.volume) == pytest.approx(E.total, rel=1e-12)
        assert margin == pytest.approx(E.fold_margin, rel=1e-12)
        # T = dX/dq column by column (X is affine in q)
        T = np.column_stack([(lay.nodes(q + e) - X).ravel() for e in np.eye(lay.n_dof)])
        K = st.model.tangent(E).toarray()
        assert np.allclose(g, T.T @ E.grad.ravel(), rtol=0, atol=1e-12 * np.abs(g).max())
        assert np.allclose(gv, T.T @ E.dvolume.ravel(), rtol=0, atol=1e-12 * np.abs(gv).max())
        Kq = T.T @ K @ T
        assert np.allclose(band_to_dense(ab, lay.n_dof, lay.u), Kq, rtol=0, atol=1e-10 * np.abs(Kq).max())


def test_fold_law_is_c2_stiffens_and_matches_its_compiled_twin():
    lo, hi, t0 = FOLD_LIMIT, 2 * np.pi - FOLD_LIMIT, 0.8
    th = np.array([1e-3, 0.05, lo - 1e-9, lo + 1e-9, 1.0, hi - 1e-9, hi + 1e-9, 2 * np.pi - 1e-3])
    psi, dpsi, d2psi = fold_law(th, t0, lo, hi)
    for k in range(len(th)):
        assert np.allclose(_fold_c(th[k], t0, lo, hi), (psi[k], dpsi[k], d2psi[k]), rtol=1e-12)
    assert np.allclose(psi[[2, 5]], psi[[3, 6]], rtol=1e-7) and np.allclose(d2psi[2:7], 1.0, atol=1e-6)
    assert d2psi[0] > 1e4 and d2psi[-1] > 1e4  # super-linear toward 0 and 2 pi
    h = 1e-6
    for t in (0.05, 1.0, 6.0):
        p1, p0 = fold_law(t + h, t0, lo, hi), fold_law(t - h, t0, lo, hi)
        mid = fold_law(t, t0, lo, hi)
        assert (p1[0] - p0[0]) / (2 * h) == pytest.approx(mid[1], rel=1e-7)
        assert (p1[1] - p0[1]) / (2 * h) == pytest.approx(mid[2], rel=1e-6)


def test_volume_against_an_independent_formula():
    """Divergence theorem with the field (0, 0, z): V = sum over facets of the mean z times
    the signed projected area; no tetrahedra involved."""
    rng = np.random.default_rng(3)
    mesh = StackMesh(PAPER)
    X = random_state(mesh, rng)
    a, b, c = (X[mesh.surface[:, k]] for k in range(3))
    area_z = 0.5 * np.cross(b - a, c - a)[:, 2]
    V = float(np.sum((a[:, 2] + b[:, 2] + c[:, 2]) / 3 * area_z))
    assert enclosed_volume(X, mesh.surface) == pytest.approx(V, rel=1e-9)


# --- the per-layer model as a special case ---------------------------------------------------
EQUIV_TOL = 1e-6


@pytest.mark.parametrize("P", [0.0, 30e3])
def test_equals_per_layer_model_with_its_ring_freedom_and_no_ring_creases(P):
    eps = np.linspace(-0.6, 0.6, 13)
    F = stack_axial_force(PAPER, eps, [P], ring_creases=False, rings="rigid")[0]
    ref = Actuator(PAPER).axial(eps, P).force
    scale = np.abs(ref).max()
    assert np.max(np.abs(F - ref)) <= EQUIV_TOL * scale
    nz = np.abs(ref) > 1e-3 * scale
    assert np.max(np.abs(F[nz] / ref[nz] - 1)) <= EQUIV_TOL


def test_rigid_ring_states_are_uniform_and_their_volume_is_the_sum_of_sections():
    st = Stack(PAPER, ring_creases=False, rings="rigid")
    s = st.solve(0.03, 20e3)
    assert np.allclose(s.heights, 0.003, rtol=0, atol=1e-12)
    geo = LayerGeometry(PAPER)
    a2 = s.X[PAPER.n : 2 * PAPER.n]  # middle ring of layer 0
    m = s.X[2 * PAPER.n : 3 * PAPER.n]
    r, rho = np.linalg.norm(a2[:, :2], axis=1).mean(), np.linalg.norm(m[:, :2], axis=1).mean()
    assert s.volume == pytest.approx(PAPER.N * float(geo.section_volume(0.003, r, rho)), rel=1e-9)


# --- bookkeeping and symmetry -------------------------------------------------------------
@pytest.mark.parametrize("P, sealed", [(0.0, False), (30e3, False), (30e3, True)])
def test_work_of_the_force_equals_the_change_of_total_energy(P, sealed):
    """Pi(l1) - Pi(l0) = -int F dl (F = -dPi/dl), Simpson's rule on 0.1 mm steps (sealed:
    the gas potential is part of Pi; its pressure climbs to 43 kPa, below the burst)."""
    st = Stack(PAPER)
    lengths = np.linspace(0.040, 0.036, 41)
    states = st.path(lengths, P, sealed=sealed)
    F = np.array([s.force for s in states])
    h = lengths[1] - lengths[0]
    work = h / 3 * (F[0] + F[-1] + 4 * F[1:-1:2].sum() + 2 * F[2:-1:2].sum())
    dPi = states[-1].energy - states[0].energy
    assert -work == pytest.approx(dPi, rel=1e-6)


def rotate_and_permute(X, mesh, shift=1):
    """Turn X by 2 pi shift/n about z and renumber: node k of every ring -> node k - shift."""
    n = mesh.n
    a = 2 * np.pi * shift / n
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    idx = np.arange(mesh.n_nodes)
    perm = idx - idx % n + (idx % n - shift) % n
    return X[perm] @ Rz.T


@pytest.mark.parametrize("ends, P", [("plates", 0.0), ("plates", 30e3), ("free", 20e3)])
def test_n_fold_and_mid_height_symmetry_along_an_axial_path(ends, P):
    st = Stack(PAPER, ends=ends)
    R = PAPER.ring_radius
    for s in st.path([0.045, 0.035, 0.025], P):
        assert np.max(np.abs(rotate_and_permute(s.X, st.mesh) - s.X)) <= 1e-9 * R
        assert np.allclose(s.heights, s.heights[::-1], rtol=0, atol=1e-9 * s.length)
        assert np.allclose(s.ring_radii, s.ring_radii[::-1], rtol=0, atol=1e-9 * R)
        assert s.residual <= st.tol * st._scale(P)


def test_plates_clamp_the_end_rings_and_free_ends_let_them_breathe():
    sp_, sf = Stack(PAPER).solve(0.025, 20e3), Stack(PAPER, ends="free").solve(0.025, 20e3)
    assert np.allclose(sp_.ring_radii[[0, -1]], PAPER.ring_radius, rtol=0, atol=1e-15)
    assert np.all(np.abs(sf.ring_radii[[0, -1]] - PAPER.ring_radius) > 1e-6)


# --- loading modes --------------------------------------------------------------------------
def test_load_control_inverts_displacement_control():
    st = Stack(PAPER)
    target = st.solve(0.031, 10e3)
    s = st.solve_force(target.force, 10e3)
    assert s.force == pytest.approx(target.force, rel=1e-12)
    assert s.length == pytest.approx(0.031, rel=1e-8)


def test_sealed_chamber_keeps_its_mass_of_air():
    st = Stack(PAPER)
    states = st.path([0.040, 0.036, 0.032], 20e3, sealed=True)
    pv = [(s.pressure + P_ATM) * s.volume for s in states]
    assert np.allclose(pv, pv[0], rtol=1e-12)
    assert states[0].pressure == 20e3 and states[-1].pressure > 20e3  # squeezed air
    gas = Gas(20e3, states[0].volume)
    assert gas.pressure(states[-1].volume) == pytest.approx(states[-1].pressure, rel=1e-12)


def test_bending_moment_is_the_plate_reaction_and_energy_consistent():
    """Along the prescribed plate path X_top = c(phi) + Q(phi) p: dPi*/dphi = M - F_plate . dc/dphi."""
    st = Stack(PAPER)
    l, dphi = 0.035, 1e-3
    phis = np.array([0.3 - dphi, 0.3, 0.3 + dphi])
    s = st.bend(phis, l, 10e3)
    c = [st._bend_pose(p, l, 0.0)[0] for p in phis]
    assert (c[2] - c[0]) / (2 * dphi) == pytest.approx(st._bend_pose(0.3, l, 0.0)[3], rel=1e-6)
    dE = (s[2].energy - s[0].energy) / (2 * dphi)
    assert dE == pytest.approx(s[1].dpi_dphi, rel=1e-5)
    assert st.bend([0.3], l, 0.0)[0].moment > 0  # unpressurised: resists bending
    zero = st.bend([0.0], l, 10e3)[0]
    assert abs(zero.moment) < 1e-12 and zero.s == pytest.approx(l, rel=1e-12)


def test_stability_is_reported_and_the_pressurised_column_buckles():
    st = Stack(PAPER)
    assert st.stability(st.solve(PAPER.l0_m, 0.0)) > 0
    assert st.stability(st.solve(PAPER.l0_m, 30e3)) < 0  # lateral (Euler-type) mode of the clamped stack
    rigid = Stack(PAPER, ring_creases=False, rings="rigid")
    assert rigid.stability(rigid.solve(PAPER.l0_m, 30e3)) > 0


# --- bad input ---------------------------------------------------------------------------
def test_bad_input_gives_clear_errors():
    st = Stack(PAPER)
    top = PAPER.N * PAPER.h_max
    with pytest.raises(RangeError, match="geometric range"):
        st.solve(1.01 * top)
    with pytest.raises(RangeError, match="geometric range"):
        st.path([0.03, 0.0])
    with pytest.raises(RangeError, match="absolute vacuum"):
        st.solve(0.04, -2e5)
    with pytest.raises(RangeError, match="fold limit"):
        st.bend([st.phi_max(0.02)], 0.02)
    with pytest.raises(RangeError, match="axial-only"):
        Stack(PAPER, rings="rigid").bend([0.1], 0.04)
    with pytest.raises(RangeError, match="ends"):
        Stack(PAPER, ends="glued")


def test_a_pressure_without_equilibrium_is_reported():
    with pytest.raises(ConvergenceError, match="no equilibrium.*stalled after"):
        Stack(PAPER).solve(0.04, 200e3)


def test_a_non_converged_solve_is_reported_with_its_residual():
    st = Stack(PAPER, max_iter=1, tol=1e-16)
    with pytest.raises(ConvergenceError, match=r"residual \d"):
        st.path([0.04, 0.03], 0.0)


def test_layout_round_trips_node_coordinates():
    lay = _Layout(StackMesh(SMALL), "plates", "free")
    q = lay.dofs_of(StackMesh(SMALL).rest_nodes)
    assert np.allclose(lay.nodes(q), StackMesh(SMALL).rest_nodes, rtol=0, atol=1e-15)


def test_bending_direction_is_a_symmetry_for_free_and_plate_ends():
    """n = 4: bending toward +y is bending toward +x turned by a quarter turn."""
    for ends in ("plates", "free"):
        st = Stack(SMALL, ends=ends)
        a = st.bend([0.2], 0.012, 5e3, direction=0.0)[0]
        b = st.bend([0.2], 0.012, 5e3, direction=np.pi / 2)[0]
        assert b.moment == pytest.approx(a.moment, rel=1e-8) and b.s == pytest.approx(a.s, rel=1e-10)
        assert np.max(np.abs(rotate_and_permute(a.X, st.mesh, shift=1) - b.X)) <= 1e-9 * SMALL.ring_radius


def test_grid_force_is_the_path_force_in_any_strain_order():
    eps = np.array([0.3, -0.2, 0.0, -0.45, 0.1])
    F = stack_axial_force(SMALL, eps, [0.0, 20e3])
    st = Stack(SMALL)
    for i, P in enumerate([0.0, 20e3]):
        direct = [st.solve(SMALL.l0_m * (1 + e), P).force for e in eps]
        assert np.allclose(F[i], direct, rtol=1e-8, atol=1e-9)


def test_fold_limit_outside_its_range_is_refused():
    with pytest.raises(RangeError, match="fold_limit"):
        Stack(SMALL, fold_limit=4.0)
