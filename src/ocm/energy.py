"""Total potential of a bar-and-hinge truss with pressure, and its exact derivatives
along given coordinate directions (paper eqs. 3, 5-8 and 16-19).

    Pi(X) = sum_b 1/2 k_b (l_b - l_b0)^2                     (eqs. 5, 16)
          + sum_h 1/2 k_h l_h (theta_h - theta_h0)^2         (eqs. 6, 17; l_h current length)
          - P (V - V0)                                        (eqs. 7, 18)

Coordinates enter through ``X(q)``: the caller gives the node positions ``X`` and the
directions ``D[a] = dX/dq_a`` (and, where ``X`` is not affine in ``q``, the second
derivatives ``D2[a, b]``). The result is ``Pi``, ``dPi/dq`` and ``d2Pi/dq2`` exactly.
Elements carry weights so that a symmetric configuration can be evaluated on one
representative of each symmetry class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm import elements as el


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


@dataclass(frozen=True)
class Reference:
    """The stress-free state: bar rest lengths, hinge rest angles, rest volume."""

    bar_length: np.ndarray
    hinge_angle: np.ndarray
    volume: float


@dataclass(frozen=True)
class Energy:
    """Potential and its parts at a batch of states; ``grad``/``hess`` over directions."""

    total: np.ndarray
    bar: np.ndarray
    hinge: np.ndarray
    volume: np.ndarray
    grad: np.ndarray | None = None  # (..., nq)
    hess: np.ndarray | None = None  # (..., nq, nq)
    dvolume: np.ndarray | None = None  # (..., nq)
    d2volume: np.ndarray | None = None  # (..., nq, nq)


def measure(X, mesh: Mesh):
    """Bar lengths, hinge angles and the enclosed volume of states ``X`` (..., nn, 3)."""
    lb, _ = el.bar(X[..., mesh.bars[:, 0], :], X[..., mesh.bars[:, 1], :])
    h = mesh.hinges
    lh, _ = el.bar(X[..., h[:, 1], :], X[..., h[:, 2], :])
    th, _, _ = el.dihedral(*(X[..., h[:, c], :] for c in range(4)))
    t = mesh.tets
    vt, _ = el.tet(*(X[..., t[:, c], :] for c in range(4)))
    return lb, th, lh, np.sum(vt * mesh.tet_weight, axis=-1)


def reference(X0, mesh: Mesh) -> Reference:
    """The reference (stress-free) state taken at configuration ``X0``."""
    lb, th, _, vol = measure(X0, mesh)
    return Reference(bar_length=lb, hinge_angle=th, volume=float(vol))


def _dot3(a, b):
    """Dot product over the last (length-3) axis by explicit components (faster than einsum)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _along(g_blocks, D_blocks):
    """sum over the element's nodes of g . D: (..., ne, 3) x (..., nq, ne, 3) -> (..., nq, ne)."""
    return sum(_dot3(g[..., None, :, :], d) for g, d in zip(g_blocks, D_blocks))


def _along_curv(g_blocks, D2_blocks):
    """Curvature terms: sum of g . D2_ab: (..., ne, 3) x (..., a, b, ne, 3) -> (..., a, b, ne)."""
    return sum(_dot3(g[..., None, None, :, :], d) for g, d in zip(g_blocks, D2_blocks))


def _along2(dg_blocks, D_blocks):
    """Second derivatives: sum of dg_b . D_a: (..., nq_b, ne, 3) x (..., nq_a, ne, 3) -> (..., a, b, ne)."""
    return sum(_dot3(dg[..., None, :, :, :], d[..., :, None, :, :]) for dg, d in zip(dg_blocks, D_blocks))


def evaluate(X, mesh: Mesh, ref: Reference, k_b, k_h, P, D=None, D2=None, order: int = 2) -> Energy:
    """Potential of states ``X`` (..., nn, 3) at pressure ``P`` (broadcast over the batch).

    ``D`` (..., nq, nn, 3): directions dX/dq; with it the gradient (order >= 1) and the
    Hessian (order 2) over q are returned. ``D2`` (..., nq, nq, nn, 3): second
    derivatives of X where X is not affine in q (None means affine).
    """
    P = np.asarray(P, dtype=float)
    b, h, t = mesh.bars, mesh.hinges, mesh.tets
    xb = [X[..., b[:, c], :] for c in range(2)]
    xh = [X[..., h[:, c], :] for c in range(4)]
    xt = [X[..., t[:, c], :] for c in range(4)]

    lb, ub = el.bar(*xb)
    dlb = lb - ref.bar_length
    lh, uh = el.bar(xh[1], xh[2])
    th, gth, aux = el.dihedral(*xh)
    dth = th - ref.hinge_angle
    vt, gvt = el.tet(*xt)

    wb, wh, wt = mesh.bar_weight, mesh.hinge_weight, mesh.tet_weight
    U_bar = 0.5 * k_b * np.sum(wb * dlb**2, axis=-1)
    U_hinge = 0.5 * k_h * np.sum(wh * lh * dth**2, axis=-1)
    vol = np.sum(wt * vt, axis=-1)
    total = U_bar + U_hinge - P * (vol - ref.volume)
    if D is None or order == 0:
        return Energy(total, U_bar, U_hinge, vol)

    Db = [D[..., b[:, c], :] for c in range(2)]
    Dh = [D[..., h[:, c], :] for c in range(4)]
    Dt = [D[..., t[:, c], :] for c in range(4)]
    ub_ = ub[..., None, :, :]
    uh_ = uh[..., None, :, :]
    # first derivatives along each direction, per element: (..., nq, ne)
    d_lb = _along((-ub, ub), Db)
    d_lh = _along((-uh, uh), Dh[1:3])
    d_th = _along(gth, Dh)
    d_vt = _along(gvt, Dt)
    if D2 is not None:  # curvature of X(q) contributes to the second derivatives below
        D2b = [D2[..., b[:, c], :] for c in range(2)]
        D2h = [D2[..., h[:, c], :] for c in range(4)]
        D2t = [D2[..., t[:, c], :] for c in range(4)]

    wb_, wh_ = wb * dlb, wh * dth
    def weigh(t, w):  # sum_e t_qe w_e
        return np.sum(t * w[..., None, :], axis=-1)

    grad_bar = k_b * weigh(d_lb, wb_)
    grad_hinge = k_h * (weigh(d_lh, 0.5 * wh * dth**2) + weigh(d_th, wh_ * lh))
    dvol = weigh(d_vt, wt)
    grad = grad_bar + grad_hinge - P[..., None] * dvol
    if order == 1:
        return Energy(total, U_bar, U_hinge, vol, grad=grad, dvolume=dvol)

    # second derivatives: Hessian-vector products along every direction
    hv_b = el.bar_hvp(lb[..., None, :], ub_, Db[0], Db[1])  # (..., nq, nb, 3) on x_b
    d2_lb = _along2((-hv_b, hv_b), Db)
    hv_h = el.bar_hvp(lh[..., None, :], uh_, Dh[1], Dh[2])
    d2_lh = _along2((-hv_h, hv_h), Dh[1:3])
    aux_ = tuple(a[..., None, :] if a.ndim == lh.ndim else a[..., None, :, :] for a in aux)
    d2_th = _along2(el.dihedral_hvp(aux_, *Dh), Dh)
    d2_vt = _along2(el.tet_hvp(*(x[..., None, :, :] for x in xt), *Dt), Dt)
    if D2 is not None:
        d2_lb = d2_lb + _along_curv((-ub, ub), D2b)
        d2_lh = d2_lh + _along_curv((-uh, uh), D2h[1:3])
        d2_th = d2_th + _along_curv(gth, D2h)
        d2_vt = d2_vt + _along_curv(gvt, D2t)

    def outer(a, b, w):  # sum_e a_ae b_be w_e
        return np.sum(a[..., :, None, :] * b[..., None, :, :] * w[..., None, None, :], axis=-1)

    def contract(t, w):  # sum_e t_abe w_e
        return np.sum(t * w[..., None, None, :], axis=-1)

    hess_bar = k_b * (outer(d_lb, d_lb, wb) + contract(d2_lb, wb_))
    hess_hinge = k_h * (
        contract(0.5 * d2_lh, wh * dth**2)
        + outer(d_lh, d_th, wh_)
        + outer(d_th, d_lh, wh_)
        + outer(d_th, d_th, wh * lh)
        + contract(d2_th, wh_ * lh)
    )
    d2vol = contract(d2_vt, wt)
    hess = hess_bar + hess_hinge - P[..., None, None] * d2vol
    return Energy(total, U_bar, U_hinge, vol, grad=grad, hess=hess, dvolume=dvol, d2volume=d2vol)
