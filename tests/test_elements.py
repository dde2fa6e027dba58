"""Element kernels and the energy assembly: values against closed forms, gradients and
Hessian-vector products against central finite differences."""

import numpy as np
import pytest

from ocm import elements as el
from ocm.design import PAPER
from ocm.energy import evaluate, reference
from ocm.layer import LayerGeometry

rng = np.random.default_rng(7)


def fd_grad(f, x, h=1e-6):
    g = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        g[idx] = (f(x + e) - f(x - e)) / (2 * h)
    return g


def test_dihedral_flat_is_pi_and_roof_is_pi_minus_2t():
    t = 0.3
    j, k = np.zeros(3), np.array([1.0, 0, 0])
    i = np.array([0.5, -np.cos(t), -np.sin(t)])
    l = np.array([0.5, np.cos(t), -np.sin(t)])
    theta, _, _ = el.dihedral(i, j, k, l)
    assert theta == pytest.approx(np.pi - 2 * t, abs=1e-14)
    flat, _, _ = el.dihedral(np.array([0.5, -1, 0]), j, k, np.array([0.5, 1, 0]))
    assert flat == pytest.approx(np.pi, abs=1e-14)


def test_dihedral_gradient_and_hvp_match_finite_differences():
    x = rng.normal(size=(4, 3))

    def theta(y):
        return el.dihedral(*y)[0]

    _, g, aux = el.dihedral(*x)
    np.testing.assert_allclose(np.array(g), fd_grad(theta, x), rtol=1e-6, atol=1e-8)
    v = rng.normal(size=(4, 3))

    def grad_along(s):
        return np.array(el.dihedral(*(x + s * v))[1])

    hv = (grad_along(1e-6) - grad_along(-1e-6)) / 2e-6
    np.testing.assert_allclose(np.array(el.dihedral_hvp(aux, *v)), hv, rtol=1e-5, atol=1e-7)


def test_bar_and_tet_derivatives():
    xa, xb = rng.normal(size=3), rng.normal(size=3)
    length, unit = el.bar(xa, xb)
    assert length == pytest.approx(np.linalg.norm(xb - xa))
    np.testing.assert_allclose(unit, fd_grad(lambda y: el.bar(xa, y)[0], xb), rtol=1e-7)
    va, vb = rng.normal(size=3), rng.normal(size=3)
    hv = (el.bar(xa + 1e-6 * va, xb + 1e-6 * vb)[1] - el.bar(xa - 1e-6 * va, xb - 1e-6 * vb)[1]) / 2e-6
    np.testing.assert_allclose(el.bar_hvp(length, unit, va, vb), hv, rtol=1e-6, atol=1e-9)

    x = np.array([[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    assert el.tet(*x)[0] == pytest.approx(1 / 6)
    y = rng.normal(size=(4, 3))
    np.testing.assert_allclose(np.array(el.tet(*y)[1]), fd_grad(lambda z: el.tet(*z)[0], y), rtol=1e-7, atol=1e-10)
    v = rng.normal(size=(4, 3))
    hv = (np.array(el.tet(*(y + 1e-6 * v))[1]) - np.array(el.tet(*(y - 1e-6 * v))[1])) / 2e-6
    np.testing.assert_allclose(np.array(el.tet_hvp(*y, *v)), hv, rtol=1e-6, atol=1e-9)


def test_energy_gradient_and_hessian_along_curved_coordinates():
    """Full-mesh potential of a layer moved along curved coordinates X(q) (second derivatives
    D2 nonzero): dPi/dq and d2Pi/dq2 against central differences."""
    g = LayerGeometry(PAPER)
    X0 = g.nodes(PAPER.h0, 0.0209, 0.0174)
    ref = reference(X0, g.mesh)
    rng = np.random.default_rng(3)
    A, Bm, C = (1e-3 * rng.normal(size=X0.shape) for _ in range(3))
    q0 = np.array([0.3, -0.2])

    def coords(q):  # X = X0 + q0 A + q1^2 B + sin(q0 q1) C
        X = X0 + q[0] * A + q[1] ** 2 * Bm + np.sin(q[0] * q[1]) * C
        c = np.cos(q[0] * q[1])
        D = np.stack([A + q[1] * c * C, 2 * q[1] * Bm + q[0] * c * C])
        s = np.sin(q[0] * q[1])
        D2 = np.array([[-q[1] ** 2 * s * C, (c - q[0] * q[1] * s) * C],
                       [(c - q[0] * q[1] * s) * C, 2 * Bm - q[0] ** 2 * s * C]])
        return X, D, D2

    def energy(q, order=0):
        X, D, D2 = coords(q)
        return evaluate(X, g.mesh, ref, 1300.0, 0.1, 2.5e4, D=D, D2=D2, order=order)

    E = energy(q0, 2)
    h = 1e-6
    fd = np.array([(energy(q0 + h * e).total - energy(q0 - h * e).total) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(E.grad, fd, rtol=1e-6, atol=1e-12)
    fdh = np.array([(energy(q0 + h * e, 1).grad - energy(q0 - h * e, 1).grad) / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(E.hess, fdh.T, rtol=1e-5, atol=1e-6 * np.abs(E.hess).max())
    np.testing.assert_allclose(E.hess, E.hess.T, rtol=1e-12, atol=1e-12 * np.abs(E.hess).max())
