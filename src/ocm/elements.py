"""Bar-and-hinge element kernels: value, exact gradient and exact Hessian-vector products.

Pure numpy functions on node coordinates that broadcast over any leading batch axes
(arrays ``(..., 3)``). They serve both the per-layer model (reduced coordinates, where
the Hessian is needed only along a few directions) and the full stack solver (where
the element Hessian is the HVP along each local unit direction).

Conventions
-----------
* Bar ``(a, b)``: length ``|x_b - x_a|`` (eqs. 5, 16).
* Hinge ``(i, j, k, l)``: crease ``j -> k``; facet 1 is ``(i, j, k)``, facet 2 is
  ``(j, k, l)``. The dihedral angle (eqs. 6, 17) is the one of Liu & Paulino (2017,
  MERLIN): ``theta in (0, 2 pi)``, ``pi`` when the two facets are flat; ``0`` and
  ``2 pi`` are the two fully folded limits. Computed with ``atan2`` so it is smooth
  through ``pi``.
* Tetrahedron ``(o, a, b, c)``: signed volume ``(a - o) . ((b - o) x (c - o)) / 6``;
  summed over an outward-oriented closed surface with any common ``o`` it is the
  enclosed volume (divergence theorem; the "tetrahedral decomposition" of eq. 7).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a, b):
    """Cross product on the last axis (faster than np.cross for small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


# --- bars -------------------------------------------------------------------------
def bar(xa, xb):
    """Length of bar a-b and its gradient with respect to ``x_b`` (= minus that for ``x_a``).

    Returns ``(length, unit)``: ``length`` (...,), ``unit`` (..., 3) = d length / d x_b.
    """
    u = xb - xa
    length = np.sqrt(_dot(u, u))
    return length, u / length[..., None]


def bar_hvp(length, unit, va, vb):
    """Directional derivative of ``unit`` (= d length / d x_b) along node velocities va, vb.

    The Hessian of the length is ``(I - u u^T)/length`` on the block pattern
    ``[[+1, -1], [-1, +1]]``; this returns its product with ``(va, vb)`` restricted to
    the ``x_b`` block (the ``x_a`` block is its negative).
    """
    dv = vb - va
    return (dv - unit * _dot(unit, dv)[..., None]) / length[..., None]


# --- hinges -----------------------------------------------------------------------
def dihedral(xi, xj, xk, xl):
    """Dihedral angle of hinge (i, j, k, l) and its gradient (Liu & Paulino 2017).

    Returns ``(theta, (gi, gj, gk, gl), aux)``; ``aux`` holds the intermediate vectors
    that :func:`dihedral_hvp` reuses.
    """
    rij, e, rkl = xi - xj, xk - xj, xk - xl
    m, n = _cross(rij, e), _cross(e, rkl)
    e2 = _dot(e, e)
    el = np.sqrt(e2)
    m2, n2 = _dot(m, m), _dot(n, n)
    # theta = pi + atan2(-|e| m.rkl, -m.n): pi when flat, in (0, 2 pi).
    theta = np.pi + np.arctan2(-el * _dot(m, rkl), -_dot(m, n))
    gi = (el / m2)[..., None] * m
    gl = -(el / n2)[..., None] * n
    A = _dot(rij, e) / e2
    B = _dot(rkl, e) / e2
    gj = (A - 1.0)[..., None] * gi - B[..., None] * gl
    gk = (B - 1.0)[..., None] * gl - A[..., None] * gi
    aux = (rij, e, rkl, m, n, e2, el, m2, n2, A, B, gi, gl)
    return theta, (gi, gj, gk, gl), aux


def dihedral_hvp(aux, vi, vj, vk, vl):
    """Directional derivatives of the four gradient blocks along node velocities.

    Exact (forward-mode differentiation of the closed-form gradient); returns
    ``(dgi, dgj, dgk, dgl)`` so that ``H @ v`` for the 12x12 hinge Hessian is their
    concatenation.
    """
    rij, e, rkl, m, n, e2, el, m2, n2, A, B, gi, gl = aux
    drij, de, drkl = vi - vj, vk - vj, vk - vl
    dm = _cross(drij, e) + _cross(rij, de)
    dn = _cross(de, rkl) + _cross(e, drkl)
    e_de = _dot(e, de)
    del_ = e_de / el
    dgi = ((del_ / m2) - 2.0 * el * _dot(m, dm) / (m2 * m2))[..., None] * m + (el / m2)[..., None] * dm
    dgl = -(((del_ / n2) - 2.0 * el * _dot(n, dn) / (n2 * n2))[..., None] * n + (el / n2)[..., None] * dn)
    dA = (_dot(drij, e) + _dot(rij, de)) / e2 - 2.0 * A * e_de / e2
    dB = (_dot(drkl, e) + _dot(rkl, de)) / e2 - 2.0 * B * e_de / e2
    dgj = dA[..., None] * gi + (A - 1.0)[..., None] * dgi - dB[..., None] * gl - B[..., None] * dgl
    dgk = dB[..., None] * gl + (B - 1.0)[..., None] * dgl - dA[..., None] * gi - A[..., None] * dgi
    return dgi, dgj, dgk, dgl


# --- volume -----------------------------------------------------------------------
def tet(xo, xa, xb, xc):
    """Signed volume of tetrahedron (o, a, b, c) and its gradient blocks.

    Returns ``(volume, (go, ga, gb, gc))``.
    """
    a, b, c = xa - xo, xb - xo, xc - xo
    bc, ca, ab = _cross(b, c), _cross(c, a), _cross(a, b)
    vol = _dot(a, bc) / 6.0
    ga, gb, gc = bc / 6.0, ca / 6.0, ab / 6.0
    return vol, (-(ga + gb + gc), ga, gb, gc)


def tet_hvp(xo, xa, xb, xc, vo, va, vb, vc):
    """Directional derivatives of the tetrahedron's gradient blocks (exact, bilinear)."""
    a, b, c = xa - xo, xb - xo, xc - xo
    da, db, dc = va - vo, vb - vo, vc - vo
    dga = (_cross(db, c) + _cross(b, dc)) / 6.0
    dgb = (_cross(dc, a) + _cross(c, da)) / 6.0
    dgc = (_cross(da, b) + _cross(a, db)) / 6.0
    return -(dga + dgb + dgc), dga, dgb, dgc
