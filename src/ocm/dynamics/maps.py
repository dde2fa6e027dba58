"""The OCM's axial maps in the form the dynamics needs: force, pressure area and their integrals.

The dynamic model needs a potential, not only a force: the OCM's energy at zero pressure and its
chamber volume as functions of strain, consistent with the force map to round-off (so that a
conservative run conserves energy). From the lookup table of the OCM (eq. 24, the axial force map
``F_A(eps, P)`` of eqs. 3, 9) this module takes (docs/model.md section 11, "Potential"):

* ``F0(eps) = F_A(eps, 0)``, the force at zero gauge pressure (push positive, N);
* ``A(eps)``, the pressure area: the least-squares slope of ``F_A(eps, P) - F0(eps)`` in ``P`` over
  the pressure nodes ``0 < P <= p_fit`` (m^2). It is ``dV/dl`` by the Maxwell relation
  ``dF_A/dP = dV/dl`` (docs/model.md section 3), so the force is affine in the chamber pressure,
  ``F_A = F0 + P A`` (exact for the prescribed inner path, an approximation for the relaxed one:
  :attr:`AxialMaps.affine_error_N` is the largest deviation over the operating range);
* both sampled on a uniform strain grid and interpolated by cubic Hermite pieces (values and
  slopes), whose integrals are exact polynomials: the energy at zero pressure per OCM
  ``U0(eps) = -l0 int_0^eps F0`` (J) and the volume change ``dV(eps) = l0 int_0^eps A`` (m^3), so
  ``-dU0/dl = F0`` and ``d(dV)/dl = A`` hold to round-off. Outside the grid the pieces extend
  linearly (C1).

The table is one float array (:data:`MAP_COLUMNS` per node) evaluated by :func:`map_eval` (compiled).
SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.compiling import njit

#: columns of the node table: F0, dF0/deps, A, dA/deps, int F0 deps, int A deps (from the first node)
MAP_COLUMNS = 6


@njit(cache=True)
def map_eval(T, lo, step, x, k):
    """Value, slope (per unit strain) and integral from strain 0 of map ``k`` (0: F0, 1: A) at ``x``.

    ``T`` (n, MAP_COLUMNS) node table, ``lo`` first node, ``step`` node spacing. The integral is
    of the same Hermite pieces (exact), taken from strain 0 (``T`` row ``n`` holds its offset)."""
    n = T.shape[0] - 1
    vc, sc, ic = 2 * k, 2 * k + 1, 4 + k
    zero = T[n, ic]
    u = (x - lo) / step
    if u <= 0.0:
        d = x - lo
        f, m = T[0, vc], T[0, sc]
        return f + m * d, m, T[0, ic] + f * d + 0.5 * m * d * d - zero
    if u >= n - 1:
        d = x - (lo + (n - 1) * step)
        f, m = T[n - 1, vc], T[n - 1, sc]
        return f + m * d, m, T[n - 1, ic] + f * d + 0.5 * m * d * d - zero
    i = int(u)
    s = u - i
    h = step
    f0, m0, f1, m1 = T[i, vc], T[i, sc] * h, T[i + 1, vc], T[i + 1, sc] * h
    s2, s3 = s * s, s * s * s
    val = (2 * s3 - 3 * s2 + 1) * f0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * f1 + (s3 - s2) * m1
    der = ((6 * s2 - 6 * s) * f0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * f1 + (3 * s2 - 2 * s) * m1) / h
    s4 = s2 * s2
    integ = h * ((0.5 * s4 - s3 + s) * f0 + (0.25 * s4 - 2.0 * s3 / 3.0 + 0.5 * s2) * m0
                 + (-0.5 * s4 + s3) * f1 + (0.25 * s4 - s3 / 3.0) * m1)
    return val, der, T[i, ic] + integ - zero


def _cumulative(values, slopes, step):
    """Integral of the Hermite pieces from the first node to every node (exact)."""
    cell = step * 0.5 * (values[:-1] + values[1:]) + step * step * (slopes[:-1] - slopes[1:]) / 12.0
    return np.concatenate([[0.0], np.cumsum(cell)])


@dataclass(frozen=True)
class AxialMaps:
    """The node table of one OCM design's ``F0`` and ``A`` (module docstring).

    ``table`` (n + 1, MAP_COLUMNS): rows 0..n-1 the nodes, row n the integrals at strain 0 (the
    offset that makes the integrals start there); ``lo``, ``step`` the strain grid; ``l0`` the rest
    length (m); ``rest_volume`` the chamber volume at rest (m^3); ``affine_error_N`` the largest
    ``|F_A - F0 - P A|`` over the operating strains and fitted pressures (N); ``p_fit`` (Pa).
    """

    table: np.ndarray
    lo: float
    step: float
    l0: float
    rest_volume: float
    affine_error_N: float
    p_fit: float
    bend_stiffness: float  # N m/rad: dM/dphi of one OCM at rest, zero pressure (eq. 25's map)

    def force(self, eps, P):
        """``F0(eps) + P A(eps)`` (N), numpy."""
        out = [map_eval(self.table, self.lo, self.step, float(e), 0)[0]
               + float(p) * map_eval(self.table, self.lo, self.step, float(e), 1)[0]
               for e, p in np.broadcast(np.asarray(eps, float), np.asarray(P, float))]
        return np.asarray(out).reshape(np.broadcast(np.asarray(eps), np.asarray(P)).shape)


def axial_maps(lut, n_nodes: int = 257, p_fit: float | None = None, margin: float = 0.05) -> AxialMaps:
    """:class:`AxialMaps` of an :class:`ocm.lut.ActuatorLUT` over its design's operating strains
    widened by ``margin``, the area fitted over the LUT's pressure nodes up to ``p_fit`` (Pa;
    default the table's largest pressure)."""
    from ocm.actuator import Actuator

    d = lut.design
    e_lo, e_hi = lut.strain_range
    lo, hi = max(e_lo, d.strain_min - margin), min(e_hi, d.strain_max + margin)
    eps = np.linspace(lo, hi, n_nodes)
    step = float(eps[1] - eps[0])
    p_lo, p_hi = lut.pressure_range
    p_top = p_hi if p_fit is None else min(p_fit, p_hi)
    P = np.linspace(0.0, p_top, 9)[1:]
    h = 1e-6

    def f(e, p):
        return np.asarray(lut.force(np.clip(e, e_lo, e_hi), p, clamp=True).value, dtype=float)

    F0 = f(eps, 0.0)
    dF0 = (f(eps + h, 0.0) - f(eps - h, 0.0)) / (2 * h)
    dF = np.stack([f(eps, p) - F0 for p in P])  # (k, n)
    A = (P @ dF) / (P @ P)
    dA = np.stack([(f(eps + h, p) - f(eps - h, p)) / (2 * h) - dF0 for p in P])
    dA = (P @ dA) / (P @ P)
    ops = (eps >= d.strain_min) & (eps <= d.strain_max)
    err = float(np.abs(dF - P[:, None] * A[None, :])[:, ops].max())
    T = np.zeros((n_nodes + 1, MAP_COLUMNS))
    T[:n_nodes, 0], T[:n_nodes, 1], T[:n_nodes, 2], T[:n_nodes, 3] = F0, dF0, A, dA
    T[:n_nodes, 4] = _cumulative(F0, dF0, step)
    T[:n_nodes, 5] = _cumulative(A, dA, step)
    T[n_nodes, 4] = map_eval(T, lo, step, 0.0, 0)[2]  # integral from the first node to strain 0
    T[n_nodes, 5] = map_eval(T, lo, step, 0.0, 1)[2]
    rest_volume = float(np.ravel(Actuator(d).axial(0.0, 0.0).volume)[0])
    psi = 1e-3
    kb = float(lut.moment(psi, d.l0_m, 0.0, clamp=True).value) / psi
    return AxialMaps(table=T, lo=float(lo), step=step, l0=float(d.l0_m), rest_volume=rest_volume,
                     affine_error_N=err, p_fit=float(p_top), bend_stiffness=kb)
