"""Compiled (numba) evaluation of an :class:`ocm.lut.ActuatorLUT`'s tables: one implementation
of every query, used by the LUT's public methods (scalar and vectorised) and by the robot's
compiled fast path (:mod:`ocm.robot.fast`).

The tables are packed once per LUT (:func:`pack`): ``B``, every coefficient array flat (cells
row major, 4**d monomial coefficients per cell, power index ``a*16 + b*4 + c``), and one row of
``LM`` per LUT holding the grid parameters and the offsets of its tables into ``B`` (fields
``L_*``). A query's grid coordinates, the normalisations of the inverse tables (docs/model.md
section 6) and the inside allowance ``TOL`` are the ones described in :mod:`ocm.lut` (docs/model.md section 6).

Every scalar evaluator returns ``(value, ..., inside)``, the value clamped to the table where
the query is outside (``clamp=True`` semantics); the caller decides whether outside is an
error. Non-finite inputs are never inside. The batch kernels (``*_batch``) loop a scalar
evaluator over 1-D inputs of the batch length into the outputs ``inside`` and the
value arrays, and return how many inputs were not finite.

Implementation note: no array views, tuple unpacking of arrays or numba-level inlining of
branching functions with array arguments in the hot code: each costs a reference-count
increment and decrement (atomic calls), more than the arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from ocm import threads
from ocm.compiling import kernel_array, njit

#: Round-off allowance of the inside test, in grid cells (or normalised units): a query
#: this close to the table's edge counts as inside (evaluated at the edge).
TOL = 1e-9
#: batches at least this large run split over threads
PARALLEL_MIN = 1 << 15
#: floating-point flags of the batch kernels: fused multiply-add only (no reassociation, NaN kept)
FMA = {"contract"}

# ----------------------------------------------------------------------------- LUT rows
# Per axis: first node (``*0``), 1/step (``*I``) and node count - 1 (``*N``), which is both the
# largest grid coordinate and the number of cells. Offsets into the blob: L_EA .. L_BTOP.
(L_P0, L_PI, L_PN, L_P1, L_NU1, L_FMIN, L_FMAX, L_EA, L_EB, L_SINV,
 L_E0, L_EI, L_EN, L_FW,
 L_PE0, L_PEI, L_PEN, L_AFF, L_PA, L_PB, L_NV1, L_PINV,
 L_BE0, L_BEI, L_BEN, L_BWI, L_BWN, L_BP0, L_BPI, L_BPN, L_BM, L_R, L_BL0,
 L_HASB, L_BINV, L_NMU1, L_BTOP) = range(37)
L_SIZE = 37
#: fields that index into the blob (shifted when several LUTs share one blob)
OFFSETS = (L_EA, L_EB, L_SINV, L_FW, L_PA, L_PB, L_PINV, L_BM, L_BINV, L_BTOP)


def _axis(table, k):
    """(lo, 1/step, hi, n - 1) of axis k of a ``hermite_tables()`` entry."""
    lo, step, n, _ = table
    inv = 1.0 / step[k]
    hi = lo[k] + (n[k] - 1) * step[k]
    return lo[k], inv, hi, n[k] - 1.0


def pack(lut) -> tuple[np.ndarray, np.ndarray]:
    """(blob, row): the coefficients of every queried table of ``lut``, flat, and its LM row."""
    blobs, size = [], 0

    def add(coef):
        nonlocal size
        blobs.append(np.ascontiguousarray(coef, dtype=float).ravel())
        size += blobs[-1].size
        return size - blobs[-1].size

    T = lut.hermite_tables()
    L = np.zeros(L_SIZE)
    fw, sinv = T["axial_force"], T["strain_inverse"]
    e0, ei, _, en = _axis(fw, 0)
    p0, pi, p1, pn = _axis(fw, 1)
    limits = lut.meta.get("force_limits_N", [None, None])
    L[[L_P0, L_PI, L_PN, L_P1]] = p0, pi, pn, p1
    L[L_NU1] = sinv[2][0] - 1.0
    L[L_FMIN] = -math.inf if limits[0] is None else float(limits[0])
    L[L_FMAX] = math.inf if limits[1] is None else float(limits[1])
    L[L_EA], L[L_EB], L[L_SINV] = add(T["strain_edge_lo"][3]), add(T["strain_edge_hi"][3]), add(sinv[3])
    L[[L_E0, L_EI, L_EN]] = e0, ei, en
    L[L_FW] = add(fw[3])
    affine = "pressure_inverse" not in T
    L[L_AFF] = float(affine)
    pa = T["pressure_edge_lo"]  # over the strains where pressure is tabulated (both forms)
    pe0, pei, _, pen = _axis(pa, 0)
    L[[L_PE0, L_PEI, L_PEN]] = pe0, pei, pen
    L[L_PA] = add(pa[3])
    if affine:
        L[L_PB] = add(T["pressure_slope"][3])
    else:
        pinv = T["pressure_inverse"]
        L[L_PB] = add(T["pressure_edge_hi"][3])
        L[L_NV1], L[L_PINV] = pinv[2][1] - 1.0, add(pinv[3])
    L[L_R], L[L_BL0] = lut.design.ring_radius, lut.design.l0_m
    if "bend_moment" in T:
        bm, binv = T["bend_moment"], T["bend_inverse"]
        be0, bei, _, ben = _axis(bm, 0)
        _, bwi, _, bwn = _axis(bm, 1)
        bp0, bpi, _, bpn = _axis(bm, 2)
        L[[L_BE0, L_BEI, L_BEN, L_BWI, L_BWN, L_BP0, L_BPI, L_BPN]] = be0, bei, ben, bwi, bwn, bp0, bpi, bpn
        L[L_BM] = add(bm[3])
        L[L_HASB] = 1.0
        L[L_BINV], L[L_NMU1] = add(binv[3]), binv[2][1] - 1.0
        L[L_BTOP] = add(T["bend_edge_hi"][3])
    blob = np.concatenate(blobs)
    blob.flags.writeable = False
    return blob, L


def pack_luts(packed):
    """(B, LM) of several packed LUTs (:func:`pack` results): one blob, one row per LUT."""
    if len(packed) == 1:
        return packed[0][0], packed[0][1][None]
    rows, start = [], 0
    for blob, row in packed:
        row = row.copy()
        row[list(OFFSETS)] += start
        rows.append(row)
        start += blob.size
    blob = np.concatenate([blob for blob, _ in packed])
    blob.flags.writeable = False  # read-only like a single LUT's blob: one numba type, one compilation
    return blob, np.array(rows)


# ----------------------------------------------------------------------------- cell helpers
@njit(cache=True, _nrt=False)
def _cubic(B, b, t):
    """Cubic with coefficients B[b:b + 4] at t (straight-line: its reference counts are pruned)."""
    return B[b] + t * (B[b + 1] + t * (B[b + 2] + t * B[b + 3]))


@njit(cache=True, _nrt=False)
def _dcubic(B, b, t):
    return (B[b + 3] * (3.0 * t) + 2.0 * B[b + 2]) * t + B[b + 1]


@njit(cache=True, _nrt=False)
def _cell(u, cells):
    i = int(u)
    if i > cells - 1:
        i = cells - 1
    if i < 0:
        i = 0
    return i


@njit(cache=True, _nrt=False)
def _clamp(u, hi):
    """(u clamped to [0, hi], whether u was inside [-TOL, hi + TOL]); NaN is outside (and
    clamped to 0)."""
    ok = (u >= -TOL) & (u <= hi + TOL)
    c = min(max(u, 0.0), hi)
    return (c if c == c else 0.0), ok


@njit(cache=True, _nrt=False)
def _bicubic(B, b, s, t):
    """2-D cell at offset b at local (s, t)."""
    r0, r1, r2, r3 = _cubic(B, b, t), _cubic(B, b + 4, t), _cubic(B, b + 8, t), _cubic(B, b + 12, t)
    return r0 + s * (r1 + s * (r2 + s * r3))


@njit(cache=True, _nrt=False)
def _tricubic(B, b, s, t, w):
    """3-D cell at offset b at local (s, t, w); on a node of the last axis (w = 0) only its
    constant terms."""
    if w == 0.0:
        g0 = B[b] + t * (B[b + 4] + t * (B[b + 8] + t * B[b + 12]))
        g1 = B[b + 16] + t * (B[b + 20] + t * (B[b + 24] + t * B[b + 28]))
        g2 = B[b + 32] + t * (B[b + 36] + t * (B[b + 40] + t * B[b + 44]))
        g3 = B[b + 48] + t * (B[b + 52] + t * (B[b + 56] + t * B[b + 60]))
        return g0 + s * (g1 + s * (g2 + s * g3))
    return _cells16(B, b, s, t, w)


@njit(cache=True, _nrt=False)
def _row4(B, b, t, w):
    """sum_q t^q c_q(w) over the four cubics in w at B[b + 4 q:]: one row of a 3-D cell."""
    c0 = B[b] + w * (B[b + 1] + w * (B[b + 2] + w * B[b + 3]))
    c1 = B[b + 4] + w * (B[b + 5] + w * (B[b + 6] + w * B[b + 7]))
    c2 = B[b + 8] + w * (B[b + 9] + w * (B[b + 10] + w * B[b + 11]))
    c3 = B[b + 12] + w * (B[b + 13] + w * (B[b + 14] + w * B[b + 15]))
    return c0 + t * (c1 + t * (c2 + t * c3))


@njit(cache=True, _nrt=False)
def _cells16(B, b, s, t, w):
    """The full 3-D cell (64 coefficients), unrolled: four rows combined in s."""
    r0, r1, r2, r3 = _row4(B, b, t, w), _row4(B, b + 16, t, w), _row4(B, b + 32, t, w), _row4(B, b + 48, t, w)
    return r0 + s * (r1 + s * (r2 + s * r3))


# ----------------------------------------------------------------------------- eq. 24
@njit(cache=True, _nrt=False)
def strain_p(LM, li, B, P):
    """The pressure part of :func:`strain` at P (shared by every query at that pressure):
    (cell, t, F at strain_min, F span to strain_max, their P-derivatives, inside in P)."""
    pi = LM[li, L_PI]
    up, okP = _clamp((P - LM[li, L_P0]) * pi, LM[li, L_PN])
    j = _cell(up, int(LM[li, L_PN]))
    t = up - j
    ba = int(LM[li, L_EA]) + 4 * j
    bb = int(LM[li, L_EB]) + 4 * j
    fa = _cubic(B, ba, t)
    span = _cubic(B, bb, t)
    span -= fa
    return j, t, fa, span, _dcubic(B, ba, t) * pi, _dcubic(B, bb, t) * pi, okP


@njit(cache=True, _nrt=False)
def strain_parts(LM, li, B, F, j, t, fa, span, dfa, dfb):
    """eps at force F from the pressure part (:func:`strain_p`) and the pieces of its derivatives:
    (eps, d eps/dx, d eps/dP at fixed x, dx/dF, dx/dP, inside in F), x the normalised force."""
    okF = F == F
    Fq = F if okF else 0.0
    fmin, fmax = LM[li, L_FMIN], LM[li, L_FMAX]
    if Fq < fmin or Fq > fmax:
        Fq = min(max(Fq, fmin), fmax)
        okF = False
    x, okx = _clamp((Fq - fa) / span, 1.0)
    nu1 = LM[li, L_NU1]
    ux = x * nu1
    i = _cell(ux, int(nu1))
    s = ux - i
    b = int(LM[li, L_SINV]) + (i * int(LM[li, L_PN]) + j) * 16
    r0, r1, r2, r3 = _cubic(B, b, t), _cubic(B, b + 4, t), _cubic(B, b + 8, t), _cubic(B, b + 12, t)
    e = r0 + s * (r1 + s * (r2 + s * r3))
    X_x = ((r3 * (3.0 * s) + 2.0 * r2) * s + r1) * nu1
    d0, d1, d2, d3 = _dcubic(B, b, t), _dcubic(B, b + 4, t), _dcubic(B, b + 8, t), _dcubic(B, b + 12, t)
    X_P = (d0 + s * (d1 + s * (d2 + s * d3))) * LM[li, L_PI]
    dxdF = 1.0 / span
    dxdP = -(dfa + x * (dfb - dfa)) / span
    return e, X_x, X_P, dxdF, dxdP, okF and okx


@njit(cache=True, _nrt=False)
def strain_f(LM, li, B, F, j, t, fa, span, dfa, dfb, okP):
    """(eps, d eps/dF, d eps/dP, inside) at force F from the pressure part; the derivatives
    are zero outside the table (the robot's convention: a saturated column has no slope)."""
    e, X_x, X_P, dxdF, dxdP, okx = strain_parts(LM, li, B, F, j, t, fa, span, dfa, dfb)
    if not (okP and okx):
        return e, 0.0, 0.0, False
    return e, X_x * dxdF, X_x * dxdP + X_P, True


@njit(cache=True, _nrt=False)
def strain(LM, li, B, F, P):
    """``ActuatorLUT.strain(F, P, clamp=True)`` with derivatives zero outside: (eps, d eps/dF,
    d eps/dP, inside)."""
    j, t, fa, span, dfa, dfb, okP = strain_p(LM, li, B, P)
    return strain_f(LM, li, B, F, j, t, fa, span, dfa, dfb, okP)


@njit(cache=True, _nrt=False)
def dstrain(LM, li, B, F, P):
    """(eps, d eps/dF, d eps/dP, inside) with the derivatives of the clamped map: a clamped
    coordinate contributes nothing (``ActuatorLUT.dstrain``)."""
    j, t, fa, span, dfa, dfb, okP = strain_p(LM, li, B, P)
    e, X_x, X_P, dxdF, dxdP, okx = strain_parts(LM, li, B, F, j, t, fa, span, dfa, dfb)
    if not okx:
        dxdF = dxdP = 0.0
    if not okP:
        X_P = dxdP = 0.0
    return e, X_x * dxdF, X_x * dxdP + X_P, okP and okx


@njit(cache=True, _nrt=False)
def strain_edges(LM, li, B, P):
    """(F at strain_min, F at strain_max) at pressure P (clamped to the table): the force range."""
    j, t, fa, span, dfa, dfb, okP = strain_p(LM, li, B, P)
    return fa, fa + span


# ----------------------------------------------------------------------------- forward F_A
@njit(cache=True, _nrt=False)
def force(LM, li, B, e, P):
    """``ActuatorLUT.force(e, P, clamp=True)``: (F_A in N, push positive; inside)."""
    ue, oke = _clamp((e - LM[li, L_E0]) * LM[li, L_EI], LM[li, L_EN])
    up, okp = _clamp((P - LM[li, L_P0]) * LM[li, L_PI], LM[li, L_PN])
    c1 = int(LM[li, L_PN])
    i = _cell(ue, int(LM[li, L_EN]))
    j = _cell(up, c1)
    return _bicubic(B, int(LM[li, L_FW]) + (i * c1 + j) * 16, ue - i, up - j), oke and okp


# ----------------------------------------------------------------------------- eq. 36
@njit(cache=True, _nrt=False)
def pressure_edges(LM, li, B, e):
    """(grid cell, t, F at the table's lowest pressure, the second edge table at e, inside in e);
    the second is dF/dP where F is affine in P, else F at the highest pressure."""
    ue, oke = _clamp((e - LM[li, L_PE0]) * LM[li, L_PEI], LM[li, L_PEN])
    i = _cell(ue, int(LM[li, L_PEN]))
    t = ue - i
    return i, t, _cubic(B, int(LM[li, L_PA]) + 4 * i, t), _cubic(B, int(LM[li, L_PB]) + 4 * i, t), oke


@njit(cache=True, _nrt=False)
def pressure(LM, li, B, F, e):
    """``ActuatorLUT.pressure(F, e, clamp=True)``: (P in Pa with F_A(e, P) = F; inside)."""
    i, t, fa, other, inside = pressure_edges(LM, li, B, e)
    p0, p1 = LM[li, L_P0], LM[li, L_P1]
    if F != F:
        return p0, False
    if LM[li, L_AFF] != 0.0:
        P = (F - fa) / other + p0
        if not (P >= p0 - TOL * (p1 - p0) and P <= p1 + TOL * (p1 - p0)):
            inside = False
        return min(max(P, p0), p1), inside
    v, okv = _clamp((F - fa) / (other - fa), 1.0)
    v *= LM[li, L_NV1]
    cv = int(LM[li, L_NV1])
    j = _cell(v, cv)
    P = _bicubic(B, int(LM[li, L_PINV]) + (i * cv + j) * 16, t, v - j)
    return min(max(P, p0), p1), inside and okv  # the cubic's round-off at the table's edges


# ----------------------------------------------------------------------------- bending
@njit(cache=True, _nrt=False)
def _bend_coords(LM, li, s_len, P):
    """(ue, up, backbone length clamped to the table, inside) of length s_len (m), pressure P."""
    e0, ei = LM[li, L_BE0], LM[li, L_BEI]
    l0 = LM[li, L_BL0]
    ue, oke = _clamp((s_len / l0 - 1.0 - e0) * ei, LM[li, L_BEN])
    up, okp = _clamp((P - LM[li, L_BP0]) * LM[li, L_BPI], LM[li, L_BPN])
    S = s_len if oke else l0 * (1.0 + e0 + ue / ei)
    return ue, up, S, oke and okp


@njit(cache=True, _nrt=False)
def moment(LM, li, B, phi, s_len, P):
    """``ActuatorLUT.moment(phi, s, P, clamp=True)``: (F_B in N m; inside)."""
    ue, up, S, inside = _bend_coords(LM, li, s_len, P)
    uw, okw = _clamp(phi * LM[li, L_R] / S * LM[li, L_BWI], LM[li, L_BWN])
    c1, c2 = int(LM[li, L_BWN]), int(LM[li, L_BPN])
    i = _cell(ue, int(LM[li, L_BEN]))
    j = _cell(uw, c1)
    k = _cell(up, c2)
    b = int(LM[li, L_BM]) + ((i * c1 + j) * c2 + k) * 64
    return _tricubic(B, b, ue - i, uw - j, up - k), inside and okw


@njit(cache=True, _nrt=False)
def bend_top(LM, li, B, ue, up):
    """The largest tabulated moment M(w_max) (N m) at grid coordinates (ue, up), inside."""
    c2 = int(LM[li, L_BPN])
    i = _cell(ue, int(LM[li, L_BEN]))
    k = _cell(up, c2)
    return _bicubic(B, int(LM[li, L_BTOP]) + (i * c2 + k) * 16, ue - i, up - k)


@njit(cache=True, _nrt=False)
def phi(LM, li, B, M, s_len, P):
    """``ActuatorLUT.phi(M, s, P, clamp=True)`` (eq. 25): (bending angle in rad; inside)."""
    ue, up, S, inside = _bend_coords(LM, li, s_len, P)
    mu, okm = _clamp(M / bend_top(LM, li, B, ue, up), 1.0)
    um = mu * LM[li, L_NMU1]
    c1, c2 = int(LM[li, L_NMU1]), int(LM[li, L_BPN])
    i = _cell(ue, int(LM[li, L_BEN]))
    j = _cell(um, c1)
    k = _cell(up, c2)
    b = int(LM[li, L_BINV]) + ((i * c1 + j) * c2 + k) * 64
    return _tricubic(B, b, ue - i, um - j, up - k) * S / LM[li, L_R], inside and okm


# ----------------------------------------------------------------------------- batches
@njit(cache=True, _nrt=False)
def _finite2(a, b):
    return math.isfinite(a) and math.isfinite(b)


@njit(cache=True, nogil=True, fastmath=FMA)
def strain_batch(LM, li, B, F, P, inside, out):
    """:func:`strain` over a batch; returns the number of non-finite inputs."""
    bad = 0
    for n in range(out.shape[0]):
        f, p = F[n], P[n]
        bad += not _finite2(f, p)
        out[n], _, _, inside[n] = strain(LM, li, B, f, p)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def dstrain_batch(LM, li, B, F, P, inside, out, dF, dP):
    """:func:`dstrain` (the strain and the derivatives of the clamped map) over a batch."""
    bad = 0
    for n in range(dF.shape[0]):
        f, p = F[n], P[n]
        bad += not _finite2(f, p)
        out[n], dF[n], dP[n], inside[n] = dstrain(LM, li, B, f, p)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def strain_edges_batch(LM, li, B, P, lo, hi):
    """:func:`strain_edges` over a batch of pressures."""
    for n in range(lo.shape[0]):
        lo[n], hi[n] = strain_edges(LM, li, B, P[n])


@njit(cache=True, nogil=True, fastmath=FMA)
def pressure_edges_batch(LM, li, B, e, lo, hi):
    """Force range (N) of :func:`pressure` at a batch of strains (clamped to the table)."""
    span = LM[li, L_P1] - LM[li, L_P0]
    for n in range(lo.shape[0]):
        _i, _t, fa, other, _ok = pressure_edges(LM, li, B, e[n])
        fb = fa + span * other if LM[li, L_AFF] != 0.0 else other
        lo[n], hi[n] = min(fa, fb), max(fa, fb)


@njit(cache=True, nogil=True, fastmath=FMA)
def force_batch(LM, li, B, e, P, inside, out):
    bad = 0
    for n in range(out.shape[0]):
        a, b = e[n], P[n]
        bad += not _finite2(a, b)
        out[n], inside[n] = force(LM, li, B, a, b)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def pressure_batch(LM, li, B, F, e, inside, out):
    bad = 0
    for n in range(out.shape[0]):
        a, b = F[n], e[n]
        bad += not _finite2(a, b)
        out[n], inside[n] = pressure(LM, li, B, a, b)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def moment_batch(LM, li, B, phi_, s_len, P, inside, out):
    bad = 0
    for n in range(out.shape[0]):
        a, s, p = phi_[n], s_len[n], P[n]
        bad += not (_finite2(a, s) and math.isfinite(p))
        out[n], inside[n] = moment(LM, li, B, a, s, p)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def phi_batch(LM, li, B, M, s_len, P, inside, out):
    bad = 0
    for n in range(out.shape[0]):
        m, s, p = M[n], s_len[n], P[n]
        bad += not (_finite2(m, s) and math.isfinite(p))
        out[n], inside[n] = phi(LM, li, B, m, s, p)
    return bad


@njit(cache=True, nogil=True, fastmath=FMA)
def bend_top_batch(LM, li, B, s_len, P, out):
    """M(w_max) (N m) at a batch of backbone lengths and pressures (clamped to the table)."""
    for n in range(out.shape[0]):
        ue, up, _S, _ok = _bend_coords(LM, li, s_len[n], P[n])
        out[n] = bend_top(LM, li, B, ue, up)


def run(kernel, LM, li, B, inputs, outputs) -> int:
    """``kernel(LM, li, B, *inputs, *outputs)`` over 1-D batches; a batch of at least
    PARALLEL_MIN points is split into contiguous parts run on threads (:mod:`ocm.threads`; the
    kernels release the GIL and write disjoint slices). Returns the kernel's count summed."""

    def part(a, b):
        return kernel(LM, li, B, *(x[a:b] for x in inputs), *(o[a:b] for o in outputs))

    return sum(threads.map_parts(part, outputs[0].shape[0], PARALLEL_MIN))


def flat_args(*xs) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """(broadcast shape, 1-D float arrays of the batch size) for the batch kernels, each as every
    kernel takes its batch arguments (:func:`~ocm.compiling.kernel_array`: C-contiguous, writable;
    a broadcast input is written out, cheaper than a branch per query in the kernel)."""
    arrs = [np.asarray(x, dtype=float) for x in xs]
    shape = np.broadcast_shapes(*(a.shape for a in arrs))
    return shape, [kernel_array(a, None if a.shape == shape else shape).reshape(-1) for a in arrs]
