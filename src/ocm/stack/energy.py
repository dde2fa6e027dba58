"""Total potential of the N-layer stack in node coordinates, its exact gradient and its
exact tangent stiffness (pressure stiffness included), vectorised over all elements.

    Pi(X) = sum_b 1/2 k_b (l_b - l_b0)^2                        (eq. 5)
          + sum_h k_h l_h psi(theta_h)                           (eq. 6; l_h current length)
          - P (V(X) - V0)                                        (eq. 7)

``psi(theta) = 1/2 (theta - theta0)^2`` inside the linear band ``[theta1, theta2]`` of a
crease, which is eq. 6 exactly; outside it the crease stiffens toward the fully folded
limits 0 and 2 pi with the "enhanced linear" law of Liu & Paulino (2017, Proc. R. Soc.
A 473: 20170348; MERLIN), see :func:`fold_law`. ``V`` is the volume enclosed by the
closed, outward-oriented surface (lateral facets and the two end caps) by signed
tetrahedra from the origin (divergence theorem).

Two implementations of the same potential, tested against each other:

* :class:`StackModel` (numpy, vectorised over all elements): element gradients and
  element Hessians in closed form (the dihedral Hessian is the forward-mode HVP of
  :mod:`ocm.elements` along all 12 local unit directions, written as Jacobians, see
  :func:`dihedral_hessian`); :meth:`StackModel.tangent` assembles them into a
  scipy.sparse CSR matrix over the 3 n_nodes coordinates (coordinate ``3 i + c``).
* :func:`reduced_system` (numba, the solver's hot path): the element Hessians from the
  HVPs of :mod:`ocm.elements` along each local unit direction, turned into the nodes'
  frames and added straight into the band matrix of the solver's degrees of freedom.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ocm import elements as el
from ocm.compiling import njit
from ocm.errors import RangeError
from ocm.stack.mesh import StackMesh

TWO_PI = 2.0 * np.pi
#: default linear band of the fold law: [15 deg, 345 deg] (see docs/model.md section 9)
FOLD_LIMIT = np.radians(15.0)

_E3 = np.eye(3)
_ZERO = np.zeros(3)





def fold_law(theta, theta0, lo, hi):
    """Crease energy density psi(theta) per unit length and k_h, and psi', psi''.

    Linear band ``lo <= theta <= hi``: ``psi = 1/2 (theta - theta0)^2`` (eq. 6). Below
    ``lo`` (Liu & Paulino 2017, eq. 12 of their "enhanced linear" model, integrated)::

        psi' = (lo - theta0) + (2 lo / pi) tan(pi (theta - lo) / (2 lo))
        psi  = 1/2 (lo - theta0)^2 + (lo - theta0)(theta - lo) - (4 lo^2/pi^2) ln cos(...)

    and mirrored above ``hi`` with ``2 pi - hi`` in place of ``lo``; ``psi''`` =
    sec^2(...) is continuous (1 at the band edges) and diverges as theta -> 0 or 2 pi,
    so a crease cannot fold through. ``lo = 0`` and ``hi = 2 pi`` give the linear law.
    Arrays broadcast; angles in rad.
    """
    shape = np.broadcast(theta, theta0, lo, hi).shape
    theta, theta0, lo, hi = (np.broadcast_to(np.asarray(a, float), shape).ravel() for a in (theta, theta0, lo, hi))
    d = theta - theta0
    psi, dpsi, d2psi = 0.5 * d * d, d.copy(), np.ones_like(d)
    for below in (True, False):
        edge = lo if below else hi
        width = lo if below else TWO_PI - hi
        sel = (theta < lo) if below else (theta > hi)
        if not np.any(sel):
            continue
        e, w, t0 = edge[sel], width[sel], theta0[sel]
        t = np.pi * (theta[sel] - e) / (2.0 * w)
        c = np.cos(t)
        psi[sel] = 0.5 * (e - t0) ** 2 + (e - t0) * (theta[sel] - e) - (4.0 * w * w / np.pi**2) * np.log(c)
        dpsi[sel] = (e - t0) + (2.0 * w / np.pi) * np.tan(t)
        d2psi[sel] = 1.0 / (c * c)
    return psi.reshape(shape), dpsi.reshape(shape), d2psi.reshape(shape)


@dataclass(frozen=True)
class StackReference:
    """The stress-free state: rest lengths and angles, each crease's linear band, V0."""

    bar_length: np.ndarray
    hinge_angle: np.ndarray
    fold_lo: np.ndarray
    fold_hi: np.ndarray
    volume: float


def enclosed_volume(X, surface) -> np.ndarray:
    """Volume enclosed by the oriented triangles ``surface`` (signed tetrahedra from 0)."""
    v, _ = el.tet(_ZERO, *(X[..., surface[:, c], :] for c in range(3)))
    return np.sum(v, axis=-1)


def reference(mesh: StackMesh, fold_limit: float | None = FOLD_LIMIT) -> StackReference:
    """Reference state at the rest shape; ``fold_limit`` theta1 (rad) sets the linear band
    [min(theta1, theta0), max(2 pi - theta1, theta0)] of each crease (None: linear law)."""
    X0 = mesh.rest_nodes
    b, h = mesh.bars, mesh.hinges
    lb, _ = el.bar(X0[b[:, 0]], X0[b[:, 1]])
    th, _, _ = el.dihedral(*(X0[h[:, c]] for c in range(4)))
    if fold_limit is None:
        lo, hi = np.zeros_like(th), np.full_like(th, TWO_PI)
    else:
        if not 0.0 <= fold_limit < np.pi:
            raise RangeError(f"fold_limit = {fold_limit!r} rad must be in [0, pi) (or None for the linear law)")
        lo, hi = np.minimum(fold_limit, th), np.maximum(TWO_PI - fold_limit, th)
    return StackReference(lb, th, lo, hi, float(enclosed_volume(X0, mesh.surface)))


@dataclass(frozen=True)
class ElementDofs:
    """Global coordinate indices (3 node + c) of every element's local coordinates."""

    bars: np.ndarray  # (nb, 6)
    hinges: np.ndarray  # (nh, 12)
    surface: np.ndarray  # (nf, 9)

    @classmethod
    def of(cls, mesh: StackMesh) -> "ElementDofs":
        def coords(nodes):
            return (3 * nodes[:, :, None] + np.arange(3)).reshape(len(nodes), -1)

        return cls(coords(mesh.bars), coords(mesh.hinges), coords(mesh.surface))


def _cross(a, b):
    """Row-wise cross product of (n, 3) arrays."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


def _skew(v):
    """(..., 3, 3) cross-product matrices: skew(v) @ w = v x w."""
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def dihedral_hessian(xi, xj, xk, xl, gi, gl) -> np.ndarray:
    """(nh, 12, 12) Hessian of the dihedral angle of hinges (i, j, k, l) with gradient
    blocks gi, gl (from :func:`ocm.elements.dihedral`): the forward-mode formulas of
    :func:`ocm.elements.dihedral_hvp` along all 12 local unit directions at once, written
    as Jacobians (m = r_ij x e, n = e x r_kl; blocks ordered i, j, k, l). Exact; tested
    against the HVP and central differences."""
    rij, e, rkl = xi - xj, xk - xj, xk - xl
    m, n = _cross(rij, e), _cross(e, rkl)
    e2 = np.einsum("ij,ij->i", e, e)
    el_ = np.sqrt(e2)
    m2, n2 = np.einsum("ij,ij->i", m, m), np.einsum("ij,ij->i", n, n)
    A, B = np.einsum("ij,ij->i", rij, e) / e2, np.einsum("ij,ij->i", rkl, e) / e2
    nh = len(e2)
    Se, Sr, Sk = _skew(e), _skew(rij), _skew(rkl)
    zero3 = np.zeros((nh, 3, 3))
    Jm = np.concatenate([-Se, Se - Sr, Sr, zero3], axis=2)  # dm/dx (nh, 3, 12)
    Jn = np.concatenate([zero3, Sk, Se - Sk, -Se], axis=2)  # dn/dx
    u = e / el_[:, None]
    z = np.zeros_like(e)
    d_el = np.concatenate([z, -u, u, z], axis=1)  # d|e|/dx (nh, 12)
    em, rm = _cross(e, m), _cross(rij, m)
    en, kn = _cross(e, n), _cross(rkl, n)
    m_Jm = np.concatenate([em, rm - em, -rm, z], axis=1)  # m^T dm/dx
    n_Jn = np.concatenate([z, -kn, kn - en, en], axis=1)  # n^T dn/dx
    wi = d_el / m2[:, None] - (2.0 * el_ / m2**2)[:, None] * m_Jm
    wl = d_el / n2[:, None] - (2.0 * el_ / n2**2)[:, None] * n_Jn
    Hi = m[:, :, None] * wi[:, None, :] + (el_ / m2)[:, None, None] * Jm
    Hl = -(n[:, :, None] * wl[:, None, :] + (el_ / n2)[:, None, None] * Jn)
    ie2 = (1.0 / e2)[:, None]
    Ae, Be = A[:, None] * e, B[:, None] * e
    dA = np.concatenate([e * ie2, (2.0 * Ae - e - rij) * ie2, (rij - 2.0 * Ae) * ie2, z], axis=1)
    dB = np.concatenate([z, (2.0 * Be - rkl) * ie2, (e + rkl - 2.0 * Be) * ie2, -e * ie2], axis=1)
    giA = gi[:, :, None] * dA[:, None, :]
    glB = gl[:, :, None] * dB[:, None, :]
    Hj = giA + (A - 1.0)[:, None, None] * Hi - glB - B[:, None, None] * Hl
    Hk = glB + (B - 1.0)[:, None, None] * Hl - giA - A[:, None, None] * Hi
    return np.concatenate([Hi, Hj, Hk, Hl], axis=1)


class StackEnergy:
    """Potential of one state and, by order, its element-level derivatives.

    Element gradients ``g_bars`` (nb, 6), ``g_hinges`` (nh, 12) and the volume gradients
    ``g_surface`` (nf, 9); element tangents ``k_bars`` (nb, 6, 6), ``k_hinges``
    (nh, 12, 12) and volume Hessians ``v_surface`` (nf, 9, 9); ``dU_dV`` is the derivative
    of the pressure term with respect to V (-P at fixed pressure). The node-coordinate
    gradient ``grad`` (n_nodes, 3) is scattered on first use; the tangent is
    ``K = sum k_bars + sum k_hinges + dU_dV sum v_surface`` (:meth:`StackModel.tangent`).
    """

    def __init__(self, model, total, bar, hinge, volume, bar_length, theta, dU_dV, **blocks):
        self.model = model
        self.total, self.bar, self.hinge, self.volume = total, bar, hinge, volume
        self.bar_length, self.theta, self.dU_dV = bar_length, theta, dU_dV
        self.g_bars = blocks.get("g_bars")
        self.g_hinges = blocks.get("g_hinges")
        self.g_surface = blocks.get("g_surface")
        self.k_bars = blocks.get("k_bars")
        self.k_hinges = blocks.get("k_hinges")
        self.v_surface = blocks.get("v_surface")

    @property
    def fold_margin(self) -> float:
        """Smallest distance (rad) of any crease from fully folded (0 or 2 pi)."""
        return float(np.min(np.minimum(self.theta, TWO_PI - self.theta)))

    @cached_property
    def dvolume(self) -> np.ndarray:
        """dV/dX (n_nodes, 3)."""
        return _scatter(self.model.dofs.surface, self.g_surface, self.model.n_coords).reshape(-1, 3)

    @cached_property
    def grad(self) -> np.ndarray:
        """dPi/dX (n_nodes, 3)."""
        d, nc = self.model.dofs, self.model.n_coords
        g = _scatter(d.bars, self.g_bars, nc) + _scatter(d.hinges, self.g_hinges, nc)
        return g.reshape(-1, 3) + self.dU_dV * self.dvolume


def _scatter(dofs, blocks, size):
    return np.bincount(dofs.ravel(), weights=blocks.ravel(), minlength=size)


class StackModel:
    """Mesh, reference and stiffnesses of one stack; evaluates the potential (eqs. 5-7)."""

    def __init__(self, mesh: StackMesh, fold_limit: float | None = FOLD_LIMIT):
        self.mesh = mesh
        self.ref = reference(mesh, fold_limit)
        self.k_b = mesh.design.k_b_N_per_m
        self.k_h = mesh.design.k_h_N

    @cached_property
    def dofs(self) -> ElementDofs:
        return ElementDofs.of(self.mesh)

    @property
    def n_coords(self) -> int:
        return 3 * self.mesh.n_nodes

    def evaluate(self, X, P: float = 0.0, order: int = 2, gas=None) -> StackEnergy:
        """Potential at nodes X (n_nodes, 3) and gauge pressure P (Pa); ``order`` 0, 1 or 2.

        ``gas`` (a callable V -> (Pi_gas, dPi_gas/dV, d2Pi_gas/dV2), a sealed chamber)
        replaces the fixed-pressure term -P (V - V0); its rank-one tangent
        d2Pi_gas/dV2 dV dV^T is left to the caller (it is dense).
        """
        m, ref, k_b, k_h = self.mesh, self.ref, self.k_b, self.k_h
        b, h, f = m.bars, m.hinges, m.surface
        lb, ub = el.bar(X[b[:, 0]], X[b[:, 1]])
        dlb = lb - ref.bar_length
        xh = [X[h[:, c]] for c in range(4)]
        lh, uh = el.bar(xh[1], xh[2])
        th, gth, _ = el.dihedral(*xh)
        psi, dpsi, d2psi = fold_law(th, ref.hinge_angle, ref.fold_lo, ref.fold_hi)
        xf = [X[f[:, c]] for c in range(3)]
        vt, gvt = el.tet(_ZERO, *xf)
        U_bar = 0.5 * k_b * float(np.dot(dlb, dlb))
        U_hinge = k_h * float(np.dot(lh, psi))
        vol = float(np.sum(vt))
        if gas is None:
            U_p, dU_dV = -P * (vol - ref.volume), -P
        else:
            U_p, dU_dV, _ = gas(vol)
        args = (self, U_bar + U_hinge + U_p, U_bar, U_hinge, vol, lb, th, dU_dV)
        if order == 0:
            return StackEnergy(*args)

        fb = (k_b * dlb)[:, None] * ub
        grad_th = np.concatenate(gth, axis=1)  # (nh, 12)
        z = np.zeros_like(uh)
        grad_l = np.concatenate([z, -uh, uh, z], axis=1)
        blocks = dict(
            g_bars=np.concatenate([-fb, fb], axis=1),
            g_hinges=k_h * (psi[:, None] * grad_l + (lh * dpsi)[:, None] * grad_th),
            g_surface=np.concatenate(gvt[1:], axis=1),
        )
        if order == 1:
            return StackEnergy(*args, **blocks)

        # bars: k_b (u u^T + (l - l0)/l (I - u u^T)) on the pattern [[+, -], [-, +]]
        s = dlb / lb
        kbb = k_b * ((1.0 - s)[:, None, None] * ub[:, :, None] * ub[:, None, :] + s[:, None, None] * _E3)
        k_bars = np.empty((len(b), 2, 3, 2, 3))
        k_bars[:, 0, :, 0, :] = k_bars[:, 1, :, 1, :] = kbb
        k_bars[:, 0, :, 1, :] = k_bars[:, 1, :, 0, :] = -kbb
        # hinges: k_h [psi l'' + psi' (l' th'^T + th' l'^T) + l psi'' th' th'^T + l psi' th'']
        a = k_h * lh * dpsi
        k_hinges = a[:, None, None] * dihedral_hessian(*xh, gth[0], gth[3])
        k_hinges += (k_h * lh * d2psi)[:, None, None] * grad_th[:, :, None] * grad_th[:, None, :]
        cross = (k_h * dpsi)[:, None, None] * grad_l[:, 3:9, None] * grad_th[:, None, :]
        k_hinges[:, 3:9, :] += cross
        k_hinges[:, :, 3:9] += cross.transpose(0, 2, 1)
        sl = (k_h * psi / lh)[:, None, None] * (_E3 - uh[:, :, None] * uh[:, None, :])
        k_hinges[:, 3:6, 3:6] += sl
        k_hinges[:, 6:9, 6:9] += sl
        k_hinges[:, 3:6, 6:9] -= sl
        k_hinges[:, 6:9, 3:6] -= sl
        # volume a.(b x c)/6 (origin fixed): d2V/da db = -[c]x/6, d2V/da dc = [b]x/6, d2V/db dc = -[a]x/6
        Sa, Sb, Sc = (_skew(x) / 6.0 for x in xf)
        v_surface = np.zeros((len(f), 3, 3, 3, 3))
        v_surface[:, 0, :, 1, :], v_surface[:, 1, :, 0, :] = -Sc, Sc
        v_surface[:, 0, :, 2, :], v_surface[:, 2, :, 0, :] = Sb, -Sb
        v_surface[:, 1, :, 2, :], v_surface[:, 2, :, 1, :] = -Sa, Sa
        return StackEnergy(
            *args, **blocks,
            k_bars=k_bars.reshape(-1, 6, 6), k_hinges=k_hinges, v_surface=v_surface.reshape(-1, 9, 9),
        )

    def tangent(self, E: StackEnergy) -> sp.csr_matrix:
        """The tangent stiffness d2Pi/dX2 (3 n_nodes square, CSR) at fixed pressure:
        bar and hinge stiffness plus the pressure (load) stiffness -P d2V/dX2."""
        d = self.dofs
        rows, cols, vals = [], [], []
        for dofs, k in ((d.bars, E.k_bars), (d.hinges, E.k_hinges), (d.surface, E.dU_dV * E.v_surface)):
            m = dofs.shape[1]
            rows.append(np.repeat(dofs, m, axis=1).ravel())
            cols.append(np.tile(dofs, (1, m)).ravel())
            vals.append(k.ravel())
        nc = self.n_coords
        ij = (np.concatenate(rows), np.concatenate(cols))
        return sp.coo_matrix((np.concatenate(vals), ij), shape=(nc, nc)).tocsr()

    def gradient_parts(self, X, P: float = 0.0) -> dict[str, np.ndarray]:
        """Gradient (n_nodes, 3) of each part of the potential: bars, the creases inside
        the layers, the shared-ring creases and the pressure term; they sum to the total."""
        E = self.evaluate(X, P, order=1)
        nc, d = self.n_coords, self.dofs
        ring = self.mesh.ring_crease
        return dict(
            bars=_scatter(d.bars, E.g_bars, nc).reshape(-1, 3),
            layer_creases=_scatter(d.hinges[~ring], E.g_hinges[~ring], nc).reshape(-1, 3),
            ring_creases=_scatter(d.hinges[ring], E.g_hinges[ring], nc).reshape(-1, 3),
            pressure=-P * E.dvolume,
        )


# --- compiled assembly of the reduced, banded system (the solver's hot path) --------------
@njit(cache=True)
def _fold_c(theta, theta0, lo, hi):
    """Scalar :func:`fold_law` (same law; tested against it)."""
    if theta < lo:
        e, w = lo, lo
    elif theta > hi:
        e, w = hi, TWO_PI - hi
    else:
        d = theta - theta0
        return 0.5 * d * d, d, 1.0
    t = np.pi * (theta - e) / (2.0 * w)
    c = np.cos(t)
    psi = 0.5 * (e - theta0) ** 2 + (e - theta0) * (theta - e) - (4.0 * w * w / np.pi**2) * np.log(c)
    return psi, (e - theta0) + (2.0 * w / np.pi) * np.tan(t), 1.0 / (c * c)


@njit(cache=True)
def _scatter_local(nodes, gl, Hl, frames, framed, cdof, u, g, ab, order):
    """Turn a local gradient (3m,) and Hessian (3m, 3m) from X into the nodes' frames and add
    them into the reduced gradient g and the band matrix ab (ab[u + p - q, q] = K[p, q])."""
    m = nodes.shape[0]
    for a in range(m):
        na = nodes[a]
        if not framed[na]:
            continue
        F = frames[na]  # gradient block and Hessian rows and columns: F^T (.) F
        t0 = F[0, 0] * gl[3 * a] + F[1, 0] * gl[3 * a + 1] + F[2, 0] * gl[3 * a + 2]
        t1 = F[0, 1] * gl[3 * a] + F[1, 1] * gl[3 * a + 1] + F[2, 1] * gl[3 * a + 2]
        t2 = F[0, 2] * gl[3 * a] + F[1, 2] * gl[3 * a + 1] + F[2, 2] * gl[3 * a + 2]
        gl[3 * a], gl[3 * a + 1], gl[3 * a + 2] = t0, t1, t2
        if order == 2:
            for c in range(3 * m):
                r0, r1, r2 = Hl[3 * a, c], Hl[3 * a + 1, c], Hl[3 * a + 2, c]
                Hl[3 * a, c] = F[0, 0] * r0 + F[1, 0] * r1 + F[2, 0] * r2
                Hl[3 * a + 1, c] = F[0, 1] * r0 + F[1, 1] * r1 + F[2, 1] * r2
                Hl[3 * a + 2, c] = F[0, 2] * r0 + F[1, 2] * r1 + F[2, 2] * r2
            for r in range(3 * m):
                c0, c1, c2 = Hl[r, 3 * a], Hl[r, 3 * a + 1], Hl[r, 3 * a + 2]
                Hl[r, 3 * a] = c0 * F[0, 0] + c1 * F[1, 0] + c2 * F[2, 0]
                Hl[r, 3 * a + 1] = c0 * F[0, 1] + c1 * F[1, 1] + c2 * F[2, 1]
                Hl[r, 3 * a + 2] = c0 * F[0, 2] + c1 * F[1, 2] + c2 * F[2, 2]
    for a in range(m):
        for i in range(3):
            p = cdof[nodes[a], i]
            if p < 0:
                continue
            g[p] += gl[3 * a + i]
            if order < 2:
                continue
            for b in range(m):
                for j in range(3):
                    q = cdof[nodes[b], j]
                    if q >= 0:
                        ab[u + p - q, q] += Hl[3 * a + i, 3 * b + j]


@njit(cache=True)
def _vec(X, i):
    return (X[i, 0], X[i, 1], X[i, 2])


@njit(cache=True)
def _add_skew(J, col, v, sign):
    """J[:, col:col+3] += sign * skew(v) (skew(v) w = v x w)."""
    J[0, col + 1] -= sign * v[2]
    J[0, col + 2] += sign * v[1]
    J[1, col] += sign * v[2]
    J[1, col + 2] -= sign * v[0]
    J[2, col] -= sign * v[1]
    J[2, col + 1] += sign * v[0]


@njit(cache=True)
def _dihedral_hessian_c(xi, xj, xk, xl, gi, gl, work, H):
    """Scalar twin of :func:`dihedral_hessian`: the 12x12 Hessian of the dihedral angle into
    H (the HVPs of ocm.elements along the 12 unit directions, as Jacobians). ``work``:
    (8, 12) scratch."""
    rij, e, rkl = el.sub(xi, xj), el.sub(xk, xj), el.sub(xk, xl)
    m, n = el.cross(rij, e), el.cross(e, rkl)
    e2 = el.dot(e, e)
    len_e = np.sqrt(e2)
    m2, n2 = el.dot(m, m), el.dot(n, n)
    A, B = el.dot(rij, e) / e2, el.dot(rkl, e) / e2
    em, rm = el.cross(e, m), el.cross(rij, m)
    en, kn = el.cross(e, n), el.cross(rkl, n)
    Jm, Jn = work[0:3], work[3:6]
    wi, wl = work[6], work[7]
    Jm[:] = 0.0
    Jn[:] = 0.0
    _add_skew(Jm, 0, e, -1.0)
    _add_skew(Jm, 3, e, 1.0)
    _add_skew(Jm, 3, rij, -1.0)
    _add_skew(Jm, 6, rij, 1.0)
    _add_skew(Jn, 3, rkl, 1.0)
    _add_skew(Jn, 6, e, 1.0)
    _add_skew(Jn, 6, rkl, -1.0)
    _add_skew(Jn, 9, e, -1.0)
    ci, cl = 2.0 * len_e / (m2 * m2), 2.0 * len_e / (n2 * n2)
    for c in range(3):
        u = e[c] / len_e
        wi[c] = -ci * em[c]
        wi[3 + c] = -u / m2 - ci * (rm[c] - em[c])
        wi[6 + c] = u / m2 + ci * rm[c]
        wi[9 + c] = 0.0
        wl[c] = 0.0
        wl[3 + c] = -u / n2 + cl * kn[c]
        wl[6 + c] = u / n2 - cl * (kn[c] - en[c])
        wl[9 + c] = -cl * en[c]
    for c in range(3):
        dA = (e[c] / e2, (2.0 * A * e[c] - e[c] - rij[c]) / e2, (rij[c] - 2.0 * A * e[c]) / e2, 0.0)
        dB = (0.0, (2.0 * B * e[c] - rkl[c]) / e2, (e[c] + rkl[c] - 2.0 * B * e[c]) / e2, -e[c] / e2)
        for r in range(3):
            for blk in range(4):
                col = 3 * blk + c
                hi_ = m[r] * wi[col] + len_e / m2 * Jm[r, col]
                hl_ = -(n[r] * wl[col] + len_e / n2 * Jn[r, col])
                H[r, col] = hi_
                H[9 + r, col] = hl_
                H[3 + r, col] = gi[r] * dA[blk] + (A - 1.0) * hi_ - gl[r] * dB[blk] - B * hl_
                H[6 + r, col] = gl[r] * dB[blk] + (B - 1.0) * hl_ - gi[r] * dA[blk] - A * hi_


@njit(cache=True)
def reduced_system(X, bars, hinges, surface, lb0, th0, lo, hi, kb, kh, dUdV, frames, framed, cdof, u, ndof, order):
    """Potential parts, reduced gradient and band tangent of one state, compiled.

    The same energy as :meth:`StackModel.evaluate` (eqs. 5-7, the fold law) with the
    element Hessians in closed form (bars; the dihedral angle's by
    :func:`_dihedral_hessian_c`, the HVPs of :mod:`ocm.elements` along the local unit
    directions as Jacobians; the bilinear tetrahedra), turned into the nodes' frames and
    added into the degrees of freedom
    ``cdof`` (n_nodes, 3; -1 fixed). ``dUdV``: derivative of the pressure term by V (-P).
    Returns (U_bar, U_hinge, V, fold margin, g (ndof,), dV/dq (ndof,), band (2u+1, ndof)).
    """
    g = np.zeros(ndof)
    gv = np.zeros(ndof)
    ab = np.zeros((2 * u + 1, ndof) if order == 2 else (1, 1))
    abv = np.zeros((2 * u + 1, ndof) if order == 2 and dUdV != 0.0 else (1, 1))
    U_bar, U_hinge, V, margin = 0.0, 0.0, 0.0, TWO_PI
    gl = np.zeros(12)
    Hl = np.zeros((12, 12))
    Ht = np.zeros((12, 12))
    P = np.zeros((3, 3))
    work = np.zeros((8, 12))
    dth = np.empty(12)
    dln = np.zeros(12)
    zero = (0.0, 0.0, 0.0)
    for e in range(bars.shape[0]):
        a, b = bars[e, 0], bars[e, 1]
        length, un = el.bar_c(_vec(X, a), _vec(X, b))
        s = length - lb0[e]
        U_bar += 0.5 * kb * s * s
        for c in range(3):
            gl[c], gl[3 + c] = -kb * s * un[c], kb * s * un[c]
        if order == 2:
            for c in range(3):
                ec = (1.0 if c == 0 else 0.0, 1.0 if c == 1 else 0.0, 1.0 if c == 2 else 0.0)
                hv = el.bar_hvp_c(length, un, zero, ec)  # column c of (I - u u^T)/l
                for r in range(3):
                    k = kb * (un[r] * un[c] + s * hv[r])
                    Hl[r, c], Hl[3 + r, 3 + c], Hl[r, 3 + c], Hl[3 + r, c] = k, k, -k, -k
        _scatter_local(bars[e], gl[:6], Hl[:6, :6], frames, framed, cdof, u, g, ab, order)
    for e in range(hinges.shape[0]):
        i, j, k, l = hinges[e, 0], hinges[e, 1], hinges[e, 2], hinges[e, 3]
        xi, xj, xk, xl = _vec(X, i), _vec(X, j), _vec(X, k), _vec(X, l)
        lh, uh = el.bar_c(xj, xk)
        th, gi, gj, gk, gq, aux = el.dihedral_c(xi, xj, xk, xl)
        margin = min(margin, th, TWO_PI - th)
        psi, dpsi, d2psi = _fold_c(th, th0[e], lo[e], hi[e])
        U_hinge += kh * lh * psi
        for c in range(3):
            dth[c], dth[3 + c], dth[6 + c], dth[9 + c] = gi[c], gj[c], gk[c], gq[c]
            dln[3 + c], dln[6 + c] = -uh[c], uh[c]
        for r in range(12):
            gl[r] = kh * (psi * dln[r] + lh * dpsi * dth[r])
        if order == 2:
            _dihedral_hessian_c(xi, xj, xk, xl, gi, gq, work, Ht)
            for r in range(3):  # (I - u u^T)/l of the crease length on the (j, k) blocks
                for c in range(3):
                    P[r, c] = ((1.0 if r == c else 0.0) - uh[r] * uh[c]) / lh
            for rr in range(12):
                for cc in range(12):
                    d2l = 0.0
                    if 3 <= rr < 9 and 3 <= cc < 9:
                        d2l = P[rr % 3, cc % 3] * (1.0 if (rr < 6) == (cc < 6) else -1.0)
                    Hl[rr, cc] = kh * (psi * d2l + dpsi * (dln[rr] * dth[cc] + dth[rr] * dln[cc])
                                       + lh * d2psi * dth[rr] * dth[cc] + lh * dpsi * Ht[rr, cc])
        _scatter_local(hinges[e], gl, Hl, frames, framed, cdof, u, g, ab, order)
    for e in range(surface.shape[0]):
        a, b, c3 = surface[e, 0], surface[e, 1], surface[e, 2]
        xa, xb, xc = _vec(X, a), _vec(X, b), _vec(X, c3)
        vol, go, ga, gb, gc = el.tet_c(zero, xa, xb, xc)
        V += vol
        for c in range(3):
            gl[c], gl[3 + c], gl[6 + c] = ga[c], gb[c], gc[c]
        if order == 2 and dUdV != 0.0:  # d2V/da db = -[c]x/6, d2V/da dc = [b]x/6, d2V/db dc = -[a]x/6
            Hl[:9, :9] = 0.0
            for (r0, c0, v, sgn) in ((0, 3, xc, -1.0), (0, 6, xb, 1.0), (3, 6, xa, -1.0)):
                _add_skew(Hl[r0:r0 + 3], c0, v, sgn / 6.0)
                _add_skew(Hl[c0:c0 + 3], r0, v, -sgn / 6.0)
        _scatter_local(surface[e], gl[:9], Hl[:9, :9], frames, framed, cdof, u, gv, abv,
                       order if dUdV != 0.0 else 1)
    if order == 2 and dUdV != 0.0:
        ab += dUdV * abv
    g += dUdV * gv
    return U_bar, U_hinge, V, margin, g, gv, ab
