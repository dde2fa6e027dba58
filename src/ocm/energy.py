"""Total potential of a bar-and-hinge truss with pressure, and its exact derivatives
along given coordinate directions (paper eqs. 3, 5-8 and 16-19).

    Pi(X) = sum_b 1/2 k_b (l_b - l_b0)^2                     (eqs. 5, 16)
          + sum_h 1/2 k_h l_h (theta_h - theta_h0)^2         (eqs. 6, 17; l_h current length)
          - P (V - V0)                                        (eqs. 7, 18)

Coordinates enter through ``X(q)``: the caller gives the node positions ``X`` and the
directions ``D[a] = dX/dq_a`` (and, where ``X`` is not affine in ``q``, the second
derivatives ``D2[a, b]``). The result is ``Pi``, ``dPi/dq`` and ``d2Pi/dq2`` exactly,
computed by the compiled point kernel of :mod:`ocm.kernels`. Elements carry weights so
that a symmetric configuration can be evaluated on one representative of each
symmetry class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm import elements as el
from ocm import kernels
from ocm.compiling import kernel_array
from ocm.elements import Mesh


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
    th, _, _ = el.dihedral(*(X[..., h[:, c], :] for c in range(4)))
    t = mesh.tets
    vt, _ = el.tet(*(X[..., t[:, c], :] for c in range(4)))
    return lb, th, np.sum(vt * mesh.tet_weight, axis=-1)


def reference(X0, mesh: Mesh) -> Reference:
    """The reference (stress-free) state taken at configuration ``X0``."""
    lb, th, vol = measure(X0, mesh)
    return Reference(bar_length=lb, hinge_angle=th, volume=float(vol))


def evaluate(X, mesh: Mesh, ref: Reference, k_b, k_h, P, D=None, D2=None, order: int = 2) -> Energy:
    """Potential of states ``X`` (..., nn, 3) at pressure ``P`` (broadcast over the batch).

    ``D`` (..., nq, nn, 3): directions dX/dq; with it the gradient (order >= 1) and the
    Hessian (order 2) over q are returned. ``D2`` (..., nq, nq, nn, 3): second
    derivatives of X where X is not affine in q (None means affine).
    """
    X = np.asarray(X, float)
    nn = X.shape[-2]
    if D is None:
        D, order = np.zeros((1, nn, 3)), 0
    D = np.asarray(D, float)
    nq = D.shape[-3]
    batch = np.broadcast_shapes(X.shape[:-2], D.shape[:-3], np.shape(P), () if D2 is None else D2.shape[:-4])
    B = int(np.prod(batch))
    Xb = kernel_array(X, batch + X.shape[-2:]).reshape(B, nn, 3)
    Db = kernel_array(D, batch + D.shape[-3:]).reshape(B, nq, nn, 3)
    if D2 is None:
        D2b = np.zeros((1, 1, 1, 1, 3))  # not read: X is affine in q
    else:
        D2b = kernel_array(D2, batch + D2.shape[-4:]).reshape(B, nq, nq, nn, 3)
    Pb = kernel_array(P, batch).reshape(B)
    out, grad, hess, dvol, d2vol = kernels.energy_batch(
        Xb, Db, D2b, mesh.bars, mesh.hinges, mesh.tets, mesh.bar_weight, mesh.hinge_weight, mesh.tet_weight,
        ref.bar_length, ref.hinge_angle, ref.volume, float(k_b), float(k_h), Pb, order, D2 is not None,
    )
    total, U_bar, U_hinge, vol = (out[:, c].reshape(batch) for c in range(4))
    if order == 0:
        return Energy(total, U_bar, U_hinge, vol)
    grad, dvol = grad.reshape(batch + (nq,)), dvol.reshape(batch + (nq,))
    if order == 1:
        return Energy(total, U_bar, U_hinge, vol, grad=grad, dvolume=dvol)
    return Energy(total, U_bar, U_hinge, vol, grad=grad, hess=hess.reshape(batch + (nq, nq)),
                  dvolume=dvol, d2volume=d2vol.reshape(batch + (nq, nq)))
