"""Compiled (numba) point kernels for the per-layer model's hot paths.

The element math is the one of :mod:`ocm.elements` (the same source, compiled through
``register_jitable``); this module only adds the loops: the potential of one state and
its exact gradient and Hessian along given coordinate directions (as
:func:`ocm.energy.evaluate`), and the damped Newton solve of the inner radii of axial
states. tests/test_actuator.py checks the bending kernel's node coordinates against the layer
geometry (and their derivatives against central differences) and its energies against the model's.

Point functions that allocate nothing (``_nrt=False``) are compiled without numba's reference
counting: with it every call increfs and decrefs each array argument (atomic operations, about
0.3 us per call of point_energy with its 18 arrays, more than a small mesh's arithmetic).
"""

from __future__ import annotations

import numpy as np

from ocm import elements as el
from ocm.compiling import copy_into, njit


@njit(cache=True)
def _vec(X, i):
    return (X[i, 0], X[i, 1], X[i, 2])


@njit(cache=True)
def _dvec(D, q, i):
    return (D[q, i, 0], D[q, i, 1], D[q, i, 2])


@njit(cache=True)
def _d2vec(D2, q1, q2, i):
    return (D2[q1, q2, i, 0], D2[q1, q2, i, 1], D2[q1, q2, i, 2])


@njit(cache=True)
def scratch(nq):
    """Work arrays for :func:`point_energy`: grad, hess, dV, d2V and two direction buffers."""
    return np.zeros(nq), np.zeros((nq, nq)), np.zeros(nq), np.zeros((nq, nq)), np.zeros(nq), np.zeros(nq)


@njit(cache=True, _nrt=False)
def point_energy(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P, order, curved, work):
    """Potential of one state X (np, 3) with gradient/Hessian along D (nq, np, 3) and the
    second derivatives D2 (nq, nq, np, 3) of X (read only when ``curved``; X affine in q
    otherwise). ``work`` from :func:`scratch` receives grad, hess, dV, d2V (overwritten).

    Returns (total, U_bar, U_hinge, V).
    """
    nq = D.shape[0]
    g, H, dV, d2V, dl, dt = work
    g[:] = 0.0
    H[:, :] = 0.0
    dV[:] = 0.0
    d2V[:, :] = 0.0
    U_bar = 0.0
    U_hinge = 0.0
    V = 0.0
    for e in range(bars.shape[0]):
        a, b = bars[e, 0], bars[e, 1]
        length, u = el.bar_c(_vec(X, a), _vec(X, b))
        s = length - lb0[e]
        U_bar += 0.5 * kb * wb[e] * s * s
        if order == 0:
            continue
        for q in range(nq):
            dl[q] = el.dot(u, el.sub(_dvec(D, q, b), _dvec(D, q, a)))
            g[q] += kb * wb[e] * s * dl[q]
        if order == 1:
            continue
        for q2 in range(nq):
            hv = el.bar_hvp_c(length, u, _dvec(D, q2, a), _dvec(D, q2, b))
            for q1 in range(nq):
                d2 = el.dot(hv, el.sub(_dvec(D, q1, b), _dvec(D, q1, a)))
                if curved:
                    d2 += el.dot(u, el.sub(_d2vec(D2, q1, q2, b), _d2vec(D2, q1, q2, a)))
                H[q1, q2] += kb * wb[e] * (dl[q1] * dl[q2] + s * d2)
    for e in range(hinges.shape[0]):
        i, j, k, l = hinges[e, 0], hinges[e, 1], hinges[e, 2], hinges[e, 3]
        xi, xj, xk, xl = _vec(X, i), _vec(X, j), _vec(X, k), _vec(X, l)
        lh, uh = el.bar_c(xj, xk)
        th, gi, gj, gk, gl, aux = el.dihedral_c(xi, xj, xk, xl)
        s = th - th0[e]
        w = kh * wh[e]
        U_hinge += 0.5 * w * lh * s * s
        if order == 0:
            continue
        for q in range(nq):
            dl[q] = el.dot(uh, el.sub(_dvec(D, q, k), _dvec(D, q, j)))
            dt[q] = (el.dot(gi, _dvec(D, q, i)) + el.dot(gj, _dvec(D, q, j))
                     + el.dot(gk, _dvec(D, q, k)) + el.dot(gl, _dvec(D, q, l)))
            g[q] += w * (0.5 * s * s * dl[q] + lh * s * dt[q])
        if order == 1:
            continue
        for q2 in range(nq):
            vi, vj, vk, vl = _dvec(D, q2, i), _dvec(D, q2, j), _dvec(D, q2, k), _dvec(D, q2, l)
            hl = el.bar_hvp_c(lh, uh, vj, vk)
            hi, hj, hk, hq = el.dihedral_hvp_c(aux, vi, vj, vk, vl)
            for q1 in range(nq):
                d2l = el.dot(hl, el.sub(_dvec(D, q1, k), _dvec(D, q1, j)))
                d2t = (el.dot(hi, _dvec(D, q1, i)) + el.dot(hj, _dvec(D, q1, j))
                       + el.dot(hk, _dvec(D, q1, k)) + el.dot(hq, _dvec(D, q1, l)))
                if curved:
                    d2l += el.dot(uh, el.sub(_d2vec(D2, q1, q2, k), _d2vec(D2, q1, q2, j)))
                    d2t += (el.dot(gi, _d2vec(D2, q1, q2, i))
                            + el.dot(gj, _d2vec(D2, q1, q2, j))
                            + el.dot(gk, _d2vec(D2, q1, q2, k))
                            + el.dot(gl, _d2vec(D2, q1, q2, l)))
                H[q1, q2] += w * (0.5 * s * s * d2l + s * (dl[q1] * dt[q2] + dl[q2] * dt[q1])
                                  + lh * (dt[q1] * dt[q2] + s * d2t))
    for e in range(tets.shape[0]):
        o, a, b, c = tets[e, 0], tets[e, 1], tets[e, 2], tets[e, 3]
        xo, xa, xb, xc = _vec(X, o), _vec(X, a), _vec(X, b), _vec(X, c)
        vol, go, ga, gb, gc = el.tet_c(xo, xa, xb, xc)
        V += wt[e] * vol
        if order == 0:
            continue
        for q in range(nq):
            dV[q] += wt[e] * (el.dot(go, _dvec(D, q, o)) + el.dot(ga, _dvec(D, q, a))
                              + el.dot(gb, _dvec(D, q, b)) + el.dot(gc, _dvec(D, q, c)))
        if order == 1:
            continue
        for q2 in range(nq):
            ho, ha, hb, hc = el.tet_hvp_c(xo, xa, xb, xc, _dvec(D, q2, o), _dvec(D, q2, a),
                                          _dvec(D, q2, b), _dvec(D, q2, c))
            for q1 in range(nq):
                d2 = (el.dot(ho, _dvec(D, q1, o)) + el.dot(ha, _dvec(D, q1, a))
                      + el.dot(hb, _dvec(D, q1, b)) + el.dot(hc, _dvec(D, q1, c)))
                if curved:
                    d2 += (el.dot(go, _d2vec(D2, q1, q2, o))
                           + el.dot(ga, _d2vec(D2, q1, q2, a))
                           + el.dot(gb, _d2vec(D2, q1, q2, b))
                           + el.dot(gc, _d2vec(D2, q1, q2, c)))
                d2V[q1, q2] += wt[e] * d2
    total = U_bar + U_hinge - P * (V - V0)
    for q in range(nq):
        g[q] -= P * dV[q]
        for q2 in range(nq):
            H[q, q2] -= P * d2V[q, q2]
    return total, U_bar, U_hinge, V


@njit(cache=True, _nrt=False)
def _axial_state(h, r, rho, w, u, kind, R, X, D):
    """Fill X and D (d/dh, d/dr, d/drho) of an axial state in place."""
    for p in range(X.shape[0]):
        rad = R if kind[p] == 0 else (r if kind[p] == 1 else (rho if kind[p] == 2 else 0.0))
        for c in range(3):
            X[p, c] = h * w[p, c] + rad * u[p, c]
            D[0, p, c] = w[p, c]
            D[1, p, c] = u[p, c] if kind[p] == 1 else 0.0
            D[2, p, c] = u[p, c] if kind[p] == 2 else 0.0


@njit(cache=True, nogil=True)
def axial_batch(h, r, rho, P, w, u, kind, R, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh,
                relax, tol_rel, L, max_iter):
    """Axial states of a batch (1-D arrays h, r, rho, P): optionally relax (r, rho) by damped
    Newton with Armijo backtracking (starting from the previous state of the batch when it
    is close in h and P, extrapolated along h from the two before it at the same P; else
    from the given radii), then evaluate. Returns (r, rho, total, V, grad (B, 3),
    hess (B, 3, 3), dV (B, 3), iterations (B,), residual (B,), tol (B,))."""
    n = h.shape[0]
    npt = w.shape[0]
    X = np.empty((npt, 3))
    D = np.empty((3, npt, 3))
    D2 = np.zeros((3, 3, npt, 3))
    r_out, rho_out = r.copy(), rho.copy()
    total = np.empty(n)
    vol = np.empty(n)
    grad = np.empty((n, 3))
    hess = np.empty((n, 3, 3))
    dvol = np.empty((n, 3))
    iters = np.zeros(n, dtype=np.int64)
    resid = np.empty(n)
    tols = np.empty(n)
    work, trial = scratch(3), scratch(3)
    g, H, dV = work[0], work[1], work[2]
    for b in range(n):
        tol = tol_rel * (kb * L + abs(P[b]) * L * L)
        tols[b] = tol
        rb, pb = r_out[b], rho_out[b]
        if relax and b > 0 and abs(h[b] - h[b - 1]) < 0.05 * L and abs(P[b] - P[b - 1]) < 1e4:
            rb, pb = r_out[b - 1], rho_out[b - 1]  # warm start from the neighbouring state
            if b > 1 and P[b - 2] == P[b - 1] == P[b] and h[b - 1] != h[b - 2]:
                f = (h[b] - h[b - 1]) / (h[b - 1] - h[b - 2])  # secant predictor along h
                if 0.0 < f <= 2.0:
                    rb += f * (r_out[b - 1] - r_out[b - 2])
                    pb += f * (rho_out[b - 1] - rho_out[b - 2])
        _axial_state(h[b], rb, pb, w, u, kind, R, X, D)
        E, _, _, V = point_energy(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P[b], 2, False, work)
        it = 0
        while relax and it < max_iter and np.hypot(g[1], g[2]) > tol:
            it += 1
            a, c, d = H[1, 1], H[1, 2], H[2, 2]
            det = a * d - c * c
            if a > 0 and det > 0:
                s0 = -(d * g[1] - c * g[2]) / det
                s1 = -(a * g[2] - c * g[1]) / det
            else:  # not positive definite: a gradient step scaled by the diagonal
                sc = max(abs(a) + abs(d), 1e-12)
                s0, s1 = -g[1] / sc, -g[2] / sc
            slope = g[1] * s0 + g[2] * s1
            alpha = 1.0
            for _ in range(40):
                _axial_state(h[b], rb + alpha * s0, pb + alpha * s1, w, u, kind, R, X, D)
                Et = point_energy(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P[b], 0, False,
                                  trial)[0]
                if Et <= E + 1e-4 * alpha * slope or np.hypot(s0, s1) * alpha < 1e-9 * L:
                    break
                alpha *= 0.5
            rb, pb = rb + alpha * s0, pb + alpha * s1
            _axial_state(h[b], rb, pb, w, u, kind, R, X, D)
            E, _, _, V = point_energy(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P[b], 2, False,
                                      work)
        r_out[b], rho_out[b] = rb, pb
        total[b], vol[b] = E, V
        copy_into(grad[b], g)
        copy_into(hess[b], H)
        copy_into(dvol[b], dV)
        iters[b] = it
        resid[b] = np.hypot(g[1], g[2])
    return r_out, rho_out, total, vol, grad, hess, dvol, iters, resid, tols


@njit(cache=True)
def energy_batch(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P, order, curved):
    """:func:`point_energy` over a batch: X (B, np, 3), D (B, nq, np, 3), D2 (B, nq, nq, np, 3), P (B,)."""
    n, nq = X.shape[0], D.shape[1]
    out = np.empty((n, 4))
    grad = np.zeros((n, nq))
    hess = np.zeros((n, nq, nq))
    dvol = np.zeros((n, nq))
    d2vol = np.zeros((n, nq, nq))
    work = scratch(nq)
    for b in range(n):
        E, Ub, Uh, V = point_energy(X[b], D[b], D2[b] if curved else D2[0], bars, hinges, tets, wb, wh, wt,
                                    lb0, th0, V0, kb, kh, P[b], order, curved, work)
        out[b, 0], out[b, 1], out[b, 2], out[b, 3] = E, Ub, Uh, V
        copy_into(grad[b], work[0])
        copy_into(hess[b], work[1])
        copy_into(dvol[b], work[2])
        copy_into(d2vol[b], work[3])
    return out, grad, hess, dvol, d2vol


@njit(cache=True)
def sinc_half(x):
    """c(x) = sin(x)/x and its first two derivatives, stable at x = 0 (series below 1e-3)."""
    if abs(x) < 1e-3:
        return 1.0 - x * x / 6.0 + x**4 / 120.0, -x / 3.0 + x**3 / 30.0, -1.0 / 3.0 + x * x / 10.0
    s, c = np.sin(x), np.cos(x)
    return s / x, (x * c - s) / (x * x), -s / x - 2.0 * c / (x * x) + 2.0 * s / x**3


@njit(cache=True)
def sinc_half_batch(x):
    """:func:`sinc_half` over a 1-D array: (c, c', c'')."""
    c, d1, d2 = np.empty_like(x), np.empty_like(x), np.empty_like(x)
    for i in range(x.shape[0]):
        c[i], d1[i], d2[i] = sinc_half(x[i])
    return c, d1, d2


@njit(cache=True, _nrt=False)
def _bent_state(h, h1, h2, r, rho, psi, unit, tau, kind, R, X, D, D2):
    """Fill X (np, 3) of a layer of chord height h bent by psi, and its first and second
    derivatives D (1, np, 3), D2 (1, 1, np, 3) along the bending path whose chord height
    h(psi) has derivatives h1, h2 (fixed backbone length). Layout as ocm.layer: ring centre
    at h w(psi), in-plane unit vectors rotated about y by tau psi."""
    sh, ch = np.sin(0.5 * psi), np.cos(0.5 * psi)
    tq = np.tan(0.25 * psi)
    sec2 = 1.0 + tq * tq
    for p in range(X.shape[0]):
        ta = tau[p]
        if ta == 1.0:  # top ring: (sin psi/2, 0, cos psi/2)
            wx, wz, dwx, dwz, d2wx, d2wz = sh, ch, 0.5 * ch, -0.5 * sh, -0.25 * sh, -0.25 * ch
        elif ta == 0.5:  # middle: (tan(psi/4)/2, 0, 1/2)
            wx, wz, dwx, dwz, d2wx, d2wz = 0.5 * tq, 0.5, sec2 / 8.0, 0.0, sec2 * tq / 16.0, 0.0
        else:
            wx = wz = dwx = dwz = d2wx = d2wz = 0.0
        k = kind[p]
        rad = R if k == 0 else (r if k == 1 else (rho if k == 2 else 0.0))
        ct, st = np.cos(ta * psi), np.sin(ta * psi)
        ru = rad * unit[p, 0]
        X[p, 0] = h * wx + ru * ct
        X[p, 1] = rad * unit[p, 1]
        X[p, 2] = h * wz - ru * st
        D[0, p, 0] = h1 * wx + h * dwx - ta * ru * st
        D[0, p, 1] = 0.0
        D[0, p, 2] = h1 * wz + h * dwz - ta * ru * ct
        D2[0, 0, p, 0] = h2 * wx + 2.0 * h1 * dwx + h * d2wx - ta * ta * ru * ct
        D2[0, 0, p, 1] = 0.0
        D2[0, 0, p, 2] = h2 * wz + 2.0 * h1 * dwz + h * d2wz + ta * ta * ru * st


@njit(cache=True, nogil=True)
def bend_batch(s_layer, psi, r, rho, P, unit, tau, kind, R, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh,
               order):
    """Bent layers at fixed backbone length: layer arc length s_layer, rotation psi, inner radii
    (r, rho), pressure P (1-D arrays). The chord height is h = s_layer sin(psi/2)/(psi/2).
    Returns (h, total, V, dPi/dpsi, d2Pi/dpsi2) per state, the derivatives total along the
    path (d2 only for order 2)."""
    n, npt = psi.shape[0], unit.shape[0]
    X = np.empty((npt, 3))
    D = np.empty((1, npt, 3))
    D2 = np.empty((1, 1, npt, 3))
    work = scratch(1)
    h, total, vol, g1, g2 = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for b in range(n):
        c, dc, d2c = sinc_half(0.5 * psi[b])
        h[b] = s_layer[b] * c
        _bent_state(h[b], 0.5 * s_layer[b] * dc, 0.25 * s_layer[b] * d2c, r[b], rho[b], psi[b], unit, tau, kind, R,
                    X, D, D2)
        E, _, _, V = point_energy(X, D, D2, bars, hinges, tets, wb, wh, wt, lb0, th0, V0, kb, kh, P[b], order, True,
                                  work)
        total[b], vol[b], g1[b], g2[b] = E, V, work[0][0], work[1][0, 0]
    return h, total, vol, g1, g2
