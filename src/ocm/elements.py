"""Bar-and-hinge element kernels: value, exact gradient and exact Hessian-vector products.

One source serves two uses. The core functions (suffix ``_c``) work on 3-vectors given
as tuples of components; a component is a numpy array (then every operation broadcasts
over a batch) or a float inside numba-compiled code (``ocm.kernels``, through
``register_jitable``). The public functions take arrays ``(..., 3)`` and broadcast over
any leading batch axes; the full stack solver assembles its sparse tangent from them.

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
* :class:`Mesh`: which nodes each bar, hinge and tetrahedron joins, and their weights: the
  connectivity that :mod:`ocm.energy` sums the elements over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.compiling import register_jitable

TWO_PI = 2.0 * np.pi

jitable = register_jitable


# --- 3-vector algebra on component tuples ------------------------------------------
@jitable
def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jitable
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jitable
def scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


@jitable
def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jitable
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


# --- core kernels on component tuples ------------------------------------------------
@jitable
def bar_c(xa, xb):
    """Length of bar a-b and d length / d x_b (the unit vector; minus it for x_a)."""
    u = sub(xb, xa)
    length = np.sqrt(dot(u, u))
    return length, scale(1.0 / length, u)


@jitable
def bar_hvp_c(length, unit, va, vb):
    """Directional derivative of d length/d x_b along node velocities (va, vb):
    ((I - u u^T)/length)(vb - va); the x_a block is its negative."""
    dv = sub(vb, va)
    return scale(1.0 / length, sub(dv, scale(dot(unit, dv), unit)))


@jitable
def dihedral_c(xi, xj, xk, xl):
    """Dihedral angle of hinge (i, j, k, l), its gradient blocks and reusable intermediates."""
    rij, e, rkl = sub(xi, xj), sub(xk, xj), sub(xk, xl)
    m, n = cross(rij, e), cross(e, rkl)
    e2 = dot(e, e)
    el = np.sqrt(e2)
    m2, n2 = dot(m, m), dot(n, n)
    # theta = pi + atan2(-|e| m.rkl, -m.n): pi when flat, in (0, 2 pi).
    theta = np.pi + np.arctan2(-el * dot(m, rkl), -dot(m, n))
    gi = scale(el / m2, m)
    gl = scale(-el / n2, n)
    A = dot(rij, e) / e2
    B = dot(rkl, e) / e2
    gj = sub(scale(A - 1.0, gi), scale(B, gl))
    gk = sub(scale(B - 1.0, gl), scale(A, gi))
    aux = (rij, e, rkl, m, n, gi, gl, e2, el, m2, n2, A, B)
    return theta, gi, gj, gk, gl, aux


@jitable
def dihedral_hvp_c(aux, vi, vj, vk, vl):
    """Directional derivatives of the four gradient blocks (forward-mode differentiation of
    the closed-form gradient): the 12x12 hinge Hessian times (vi, vj, vk, vl)."""
    rij, e, rkl, m, n, gi, gl, e2, el, m2, n2, A, B = aux
    drij, de, drkl = sub(vi, vj), sub(vk, vj), sub(vk, vl)
    dm = add(cross(drij, e), cross(rij, de))
    dn = add(cross(de, rkl), cross(e, drkl))
    e_de = dot(e, de)
    del_ = e_de / el
    dgi = add(scale(del_ / m2 - 2.0 * el * dot(m, dm) / (m2 * m2), m), scale(el / m2, dm))
    dgl = scale(-1.0, add(scale(del_ / n2 - 2.0 * el * dot(n, dn) / (n2 * n2), n), scale(el / n2, dn)))
    dA = (dot(drij, e) + dot(rij, de)) / e2 - 2.0 * A * e_de / e2
    dB = (dot(drkl, e) + dot(rkl, de)) / e2 - 2.0 * B * e_de / e2
    dgj = sub(add(scale(dA, gi), scale(A - 1.0, dgi)), add(scale(dB, gl), scale(B, dgl)))
    dgk = sub(add(scale(dB, gl), scale(B - 1.0, dgl)), add(scale(dA, gi), scale(A, dgi)))
    return dgi, dgj, dgk, dgl


@jitable
def tet_c(xo, xa, xb, xc):
    """Signed volume of tetrahedron (o, a, b, c) and its gradient blocks (go, ga, gb, gc)."""
    a, b, c = sub(xa, xo), sub(xb, xo), sub(xc, xo)
    ga, gb, gc = scale(1.0 / 6.0, cross(b, c)), scale(1.0 / 6.0, cross(c, a)), scale(1.0 / 6.0, cross(a, b))
    vol = dot(a, ga)
    go = scale(-1.0, add(add(ga, gb), gc))
    return vol, go, ga, gb, gc


@jitable
def tet_hvp_c(xo, xa, xb, xc, vo, va, vb, vc):
    """Directional derivatives of the tetrahedron's gradient blocks (exact, bilinear)."""
    a, b, c = sub(xa, xo), sub(xb, xo), sub(xc, xo)
    da, db, dc = sub(va, vo), sub(vb, vo), sub(vc, vo)
    dga = scale(1.0 / 6.0, add(cross(db, c), cross(b, dc)))
    dgb = scale(1.0 / 6.0, add(cross(dc, a), cross(c, da)))
    dgc = scale(1.0 / 6.0, add(cross(da, b), cross(a, db)))
    return scale(-1.0, add(add(dga, dgb), dgc)), dga, dgb, dgc


# --- array API: (..., 3) in, (..., 3) out --------------------------------------------
def _split(x):
    x = np.asarray(x, dtype=float)
    return (x[..., 0], x[..., 1], x[..., 2])


def _join(v):
    return np.stack(np.broadcast_arrays(*v), axis=-1)


def bar(xa, xb):
    """Length of bar a-b and its gradient with respect to ``x_b`` (= minus that for ``x_a``).

    Returns ``(length, unit)``: ``length`` (...,), ``unit`` (..., 3) = d length / d x_b.
    """
    length, unit = bar_c(_split(xa), _split(xb))
    return length, _join(unit)


def bar_hvp(length, unit, va, vb):
    """Hessian of the bar length times node velocities, restricted to the ``x_b`` block."""
    return _join(bar_hvp_c(length, _split(unit), _split(va), _split(vb)))


def dihedral(xi, xj, xk, xl):
    """Dihedral angle of hinge (i, j, k, l) and its gradient (Liu & Paulino 2017).

    Returns ``(theta, (gi, gj, gk, gl), aux)``; ``aux`` holds the intermediates that
    :func:`dihedral_hvp` reuses.
    """
    theta, gi, gj, gk, gl, aux = dihedral_c(_split(xi), _split(xj), _split(xk), _split(xl))
    return theta, (_join(gi), _join(gj), _join(gk), _join(gl)), aux


def dihedral_hvp(aux, vi, vj, vk, vl):
    """The 12x12 hinge Hessian times node velocities: ``(dgi, dgj, dgk, dgl)``. ``aux`` (from
    :func:`dihedral`) broadcasts against the velocities' batch shape."""
    return tuple(_join(b) for b in dihedral_hvp_c(aux, _split(vi), _split(vj), _split(vk), _split(vl)))


def tet(xo, xa, xb, xc):
    """Signed volume of tetrahedron (o, a, b, c) and its gradient blocks ``(go, ga, gb, gc)``."""
    vol, *g = tet_c(_split(xo), _split(xa), _split(xb), _split(xc))
    return vol, tuple(_join(b) for b in g)


def tet_hvp(xo, xa, xb, xc, vo, va, vb, vc):
    """Directional derivatives of the tetrahedron's gradient blocks (exact, bilinear)."""
    return tuple(_join(b) for b in tet_hvp_c(*(_split(x) for x in (xo, xa, xb, xc, vo, va, vb, vc))))


# --- connectivity ---------------------------------------------------------------------
@dataclass(frozen=True)
class Mesh:
    """Connectivity of a truss. Node indices refer to rows of ``X``; rows at and after
    ``n_nodes`` are auxiliary points (ring centres, a volume origin) that only the
    volume tetrahedra use."""

    n_nodes: int
    bars: np.ndarray  # (nb, 2)
    hinges: np.ndarray  # (nh, 4) crease j-k, wings i and l
    tets: np.ndarray  # (nt, 4) origin o and an outward-oriented surface triangle a, b, c
    bar_weight: np.ndarray
    hinge_weight: np.ndarray
    tet_weight: np.ndarray
