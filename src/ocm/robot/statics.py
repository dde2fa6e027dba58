"""Statics of OCM segments: loads floor by floor and their sharing between the columns (eqs. 27-31).

Frames and angles are those of :mod:`ocm.robot.kinematics`: column i of a segment sits at
``d (cos gamma_i, sin gamma_i)`` in every plate frame of the segment, ``gamma_i = gamma_1 +
(i - 1) 2 pi/3``; ``theta`` is the bending angle, ``phi`` the bending direction, ``u = theta (cos
phi, sin phi)``. A column force is the compressive load the column carries, push positive, the
sign of ``F_A`` in :mod:`ocm.actuator`.

Model (docs/model.md section 7, "Statics"):

* A segment with F floors is a constant-curvature arc (PCC) of length S and bending vector u;
  floor j (0-based) spans the arc fractions ``[j/F, (j+1)/F]``: its base plate is at ``j/F``, its
  OCMs' centres at ``(j + 1/2)/F`` and its top plate at ``(j + 1)/F``. Every body is a point mass:
  a floor's three column OCMs lie at ``d e_i`` around the arc point, so their centre of mass is
  the arc point itself, where the backbone OCM sits too.
* Loads on floor j: everything above its base plate (the floor's own OCMs included, as in eq.
  27), i.e. the OCMs and plates above, the upper segments, tool and payload at the tool point, an
  external force (world frame, at the tool point) and moment (world frame). The resultant about
  the centre of the base plate, in that plate's frame: axial load ``F_z = -z . f`` (compression
  positive) and the moment ``M = (M_x, M_y)`` of the loads about the plate centre.
* Equilibrium of the body above the cut: ``sum_i F_i + F_bb = F_z`` and
  ``d sum_i F_i (sin gamma_i, -cos gamma_i) = -(M + M_ocm)``, where ``F_bb`` is the backbone
  OCM's force ``F_A(eps_b, 0)`` at the floor's backbone strain and ``M_ocm = -n F_B(theta/F, s)
  w_hat`` the moment the n bent OCMs (3 columns + backbone) exert, ``w_hat = (-sin phi, cos phi)``
  the bending axis (the same in every plate frame of a constant-curvature arc). Because the column
  directions sum to zero the 3x3 system has the closed-form solution (eq. 29 for any gamma_1)::

      F_i = (F_z - F_bb)/3 + (2/(3d)) (M'_y cos gamma_i - M'_x sin gamma_i),   M' = M + M_ocm

Implementation: the load geometry is one compiled (numba) point kernel, :func:`point_loads`,
with the exact derivatives of the loads with respect to every segment's ``(S, ux, uy)`` (for the
Newton Jacobian of the FK); :func:`floor_loads` runs it over a batch for numpy callers, and the
compiled FK/IK of :mod:`ocm.robot.fast` call it per point. :func:`share_terms` is the one source
of eq. 29 for both (numpy arrays or compiled scalars).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.compiling import copy_into, kernel_array, njit, register_jitable
from ocm.errors import RangeError
from ocm.robot import kinematics as kin

# ----------------------------------------------------------------------------- eqs. 27-29

def column_directions(gamma1: float) -> tuple[np.ndarray, np.ndarray]:
    """(cos gamma_i, sin gamma_i) of the three columns, each shape (3,)."""
    g = gamma1 + np.arange(3) * (2.0 * np.pi / 3.0)
    return np.cos(g), np.sin(g)


@register_jitable
def share_terms(Fz, Mx, My, k, c, s):
    """Eq. 29: ``Fz/3 + k (My c - Mx s)`` with ``k = 2/(3d)``, numpy arrays or compiled scalars."""
    return Fz / 3.0 + k * (My * c - Mx * s)


def share(Fz, Mx, My, d, gamma1=0.0):
    """Column forces (..., 3) in N carrying axial load ``Fz`` (N) and moment ``(Mx, My)`` (N m).

    The inverse of :func:`resultant` (eqs. 27-29 for any gamma_1): ``Fz`` is the compressive load
    the three columns carry together and ``(Mx, My)`` the moment of the loads about the plate
    centre that they balance. Unique: the three equations are independent for d > 0.
    """
    c, s = column_directions(gamma1)
    Fz, Mx, My = (np.asarray(v, dtype=float)[..., None] for v in (Fz, Mx, My))
    return share_terms(Fz, Mx, My, 2.0 / (3.0 * d), c, s)


def resultant(F, d, gamma1=0.0):
    """Axial load and moment ``(Fz, Mx, My)`` balanced by column forces ``F`` (..., 3) (eqs. 27-28).

    ``Fz = sum F_i``; the column forces exert ``d sum F_i (sin gamma_i, -cos gamma_i)`` on the body
    above, which balances the loads' moment, so ``(Mx, My) = -d sum F_i (sin gamma_i, -cos gamma_i)``.
    """
    c, s = column_directions(gamma1)
    F = np.asarray(F, dtype=float)
    return F.sum(-1), -d * (F @ s), d * (F @ c)


@dataclass(frozen=True)
class SegmentStatics:
    """Constants of one segment for the statics (SI)."""

    d: float
    gamma1: float
    floors: int
    l0: float
    spacer: float
    ocm_mass: float
    plate_mass: float
    backbone: bool
    strain_min: float
    strain_max: float

    @property
    def n_bending(self) -> int:
        """Number of OCMs that bend with a floor (3 columns + backbone)."""
        return 3 + int(self.backbone)

    @property
    def lump_mass(self) -> float:
        """Mass of one floor's OCMs (kg), lumped at the floor's centre arc point."""
        return self.n_bending * self.ocm_mass

    @property
    def mass(self) -> float:
        return self.floors * (self.lump_mass + self.plate_mass)

    @property
    def alphas(self) -> np.ndarray:
        """Arc fractions m/(2F), m = 0..2F: base plate, then floor centres and top plates."""
        return np.arange(2 * self.floors + 1) / (2.0 * self.floors)

    @property
    def body_masses(self) -> np.ndarray:
        """Masses (2F,) of the bodies at alphas[1:]: floor centre, top plate, floor centre, ..."""
        m = np.empty(2 * self.floors)
        m[0::2], m[1::2] = self.lump_mass, self.plate_mass
        return m

    def lengths_matrix(self) -> np.ndarray:
        """(3, 3) map from (S, ux, uy) to column lengths: l_i = S - d (ux cos g_i + uy sin g_i)."""
        c, s = column_directions(self.gamma1)
        return np.stack([np.ones(3), -self.d * c, -self.d * s], axis=1)

    def su_matrix(self) -> np.ndarray:
        """(3, 3) map from column lengths to (S, ux, uy) (eq. 26, linear); inverse of lengths_matrix."""
        c, s = column_directions(self.gamma1)
        return np.stack([np.full(3, 1.0 / 3.0), -2.0 / (3.0 * self.d) * c, -2.0 / (3.0 * self.d) * s])


# ----------------------------------------------------------------------------- packed constants
# One row of segment_array() per segment (float64; counts and flags stored as floats).
SG_D, SG_F, SG_L0, SG_SPACER, SG_LUMP, SG_PLATE, SG_BACKBONE, SG_EMIN, SG_EMAX = range(9)
SG_COS, SG_SIN = 9, 12  # (cos, sin) gamma_i, 3 each
SG_LMAT, SG_BSU = 15, 24  # lengths_matrix(), su_matrix(), row major
SG_K2 = 33  # 2 / (3 d) of eq. 29
SG_LUT = 34  # index of the segment's LUT (ocm.robot.fast)
SG_SIZE = 35
# frame_array(): robot base rotation (row major), tool offset (tip frame), gravity in the base frame
FR_RB, FR_TOOL, FR_G = 0, 9, 12
FR_SIZE = 15


def segment_array(segments) -> np.ndarray:
    """(K, SG_SIZE) constants of :class:`SegmentStatics` rows for the compiled kernels."""
    out = np.zeros((len(segments), SG_SIZE))
    for k, seg in enumerate(segments):
        c, s = column_directions(seg.gamma1)
        out[k, :SG_COS] = (seg.d, seg.floors, seg.l0, seg.spacer, seg.lump_mass, seg.plate_mass,
                           float(seg.backbone), seg.strain_min, seg.strain_max)
        out[k, SG_COS:SG_COS + 3], out[k, SG_SIN:SG_SIN + 3] = c, s
        out[k, SG_LMAT:SG_LMAT + 9] = seg.lengths_matrix().ravel()
        out[k, SG_BSU:SG_BSU + 9] = seg.su_matrix().ravel()
        out[k, SG_K2] = 2.0 / (3.0 * seg.d)
    return out


def frame_array(base, gravity, tool_offset) -> np.ndarray:
    """(FR_SIZE,) base rotation, tool offset and gravity in the base frame (``R^T g``)."""
    R = np.asarray(base, dtype=float)[:3, :3]
    return np.concatenate([R.ravel(), np.asarray(tool_offset, dtype=float), np.asarray(gravity, dtype=float) @ R])


# ----------------------------------------------------------------------------- compiled geometry
# The arc frame at fraction a of a segment (S, u) is the tip frame of (a S, a u): the constant-curvature
# transform of ocm.robot.kinematics (one source), its derivatives w.r.t. (S, u) scaled by a.
@njit(cache=True, _nrt=False)
def _arc_p(a, f1, f2, S, ux, uy):
    """Arc point at fraction a (f1, f2 of t = a^2 |u|^2)."""
    return kin.arc_position(a * S, a * ux, a * uy, f1, f2)


@njit(cache=True, _nrt=False)
def _arc_dp(a, f1, f2, h1, h2, S, ux, uy):
    """d(arc point)/d(S, ux, uy): three 3-tuples (h1, h2: t-derivatives of f1, f2)."""
    d = kin.arc_position_jac(a * S, a * ux, a * uy, f1, f2, h1, h2)
    return ((a * d[0][0], a * d[0][1], a * d[0][2]), (a * d[1][0], a * d[1][1], a * d[1][2]),
            (a * d[2][0], a * d[2][1], a * d[2][2]))


@njit(cache=True, _nrt=False)
def _arc_R(a, t, f1, f2, ux, uy):
    """Arc rotation at fraction a, row-major 9-tuple."""
    return kin.arc_rotation(a * ux, a * uy, t, f1, f2)


@njit(cache=True, _nrt=False)
def _arc_dR(a, t, f1, f2, h1, h2, ux, uy, c):
    """d(arc rotation)/du_c, c = 1 (ux) or 2 (uy), row-major 9-tuple."""
    d = kin.arc_rotation_du(a * ux, a * uy, t, f1, f2, h1, h2, c)
    return (a * d[0], a * d[1], a * d[2], a * d[3], a * d[4], a * d[5], a * d[6], a * d[7], a * d[8])


@njit(cache=True, _nrt=False)
def _bend(fb, k, m, a, t, jac):
    """(f1, f2) at t = theta^2 of arc point m, stored with a, t (and with ``jac`` the t-derivatives) in fb[k, m]."""
    f1, f2 = kin.bending_f12(t)
    fb[k, m, 0], fb[k, m, 1], fb[k, m, 2], fb[k, m, 3] = a, t, f1, f2
    if jac:
        f3, f4 = kin.bending_f34(t, f1, f2)
        fb[k, m, 4], fb[k, m, 5] = kin.bending_dt(f2, f3, f4)
    return f1, f2


@njit(cache=True, _nrt=False)
def max_floors(SG):
    """Fmax: the most floors of any segment of SG (the floor dimension of the work and result arrays)."""
    Fmax = 0
    for k in range(SG.shape[0]):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    return Fmax


@njit(cache=True)
def load_work(K, Fmax):
    """Work arrays for :func:`point_loads` of a robot with K segments of at most Fmax floors
    (views of one allocation)."""
    n = 3 * K
    A, Q = 2 * Fmax + 1, Fmax + 1
    buf = np.zeros(K * A * 3 * (1 + n) + K * Q * 9 * (1 + n) + 3 * (1 + n) + K * Fmax * 3 * (1 + n)
                   + 6 * n + K * A * 6)
    o = 0
    pts = buf[o:o + K * A * 3].reshape((K, A, 3))  # 0: arc points
    o += K * A * 3
    dpts = buf[o:o + K * A * 3 * n].reshape((K, A, 3, n))  # 1: their derivatives
    o += K * A * 3 * n
    rots = buf[o:o + K * Q * 9].reshape((K, Q, 3, 3))  # 2: plate rotations
    o += K * Q * 9
    drots = buf[o:o + K * Q * 9 * n].reshape((K, Q, 3, 3, n))  # 3: their derivatives
    o += K * Q * 9 * n
    ptool = buf[o:o + 3]  # 4: tool point
    o += 3
    dptool = buf[o:o + 3 * n].reshape((3, n))  # 5: its derivatives
    o += 3 * n
    out = buf[o:o + K * Fmax * 3].reshape((K, Fmax, 3))  # 6: (Fz, Mx, My) per floor
    o += K * Fmax * 3
    dout = buf[o:o + K * Fmax * 3 * n].reshape((K, Fmax, 3, n))  # 7: their derivatives
    o += K * Fmax * 3 * n
    dca = buf[o:o + 3 * n].reshape((3, n))  # 8: d(first moment) above the segment
    o += 3 * n
    dcr = buf[o:o + 3 * n].reshape((3, n))  # 9: ... and within it
    o += 3 * n
    fb = buf[o:o + K * A * 6].reshape((K, A, 6))  # 10: (a, t, f1, f2, f1', f2') per arc point
    return (pts, dpts, rots, drots, ptool, dptool, out, dout, dca, dcr, fb)


@njit(cache=True, _nrt=False)
def _arcs(z, SG, W, jac):
    """Arc points and plate rotations of every segment in the robot base frame (W[0], W[2]), and the
    bending functions per arc point (W[10], :func:`_bend`)."""
    pts, rots, fb = W[0], W[2], W[10]
    for k in range(z.shape[0]):
        F = int(SG[k, SG_F])
        S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
        t0 = ux * ux + uy * uy
        Fp = int(SG[k - 1, SG_F]) if k > 0 else 0
        for m in range(2 * F + 1):
            a = m / (2.0 * F)
            t = (a * a) * t0
            f1, f2 = _bend(fb, k, m, a, t, jac)
            x, y, w = _arc_p(a, f1, f2, S, ux, uy)
            for i in range(3):
                pts[k, m, i] = (x, y, w)[i] if k == 0 else (
                    rots[k - 1, Fp, i, 0] * x + rots[k - 1, Fp, i, 1] * y + rots[k - 1, Fp, i, 2] * w
                    + pts[k - 1, 2 * Fp, i])
            if m % 2 == 0:
                r = _arc_R(a, t, f1, f2, ux, uy)
                _rotate_into(rots, k, m // 2, Fp, r)


@njit(cache=True, _nrt=False)
def _rotate_into(rots, k, j, Fp, r):
    """rots[k, j] = rots[k - 1, Fp] @ r (r row-major 9-tuple; r itself for the base segment k = 0)."""
    for i in range(3):
        for l in range(3):
            rots[k, j, i, l] = r[3 * i + l] if k == 0 else (
                rots[k - 1, Fp, i, 0] * r[l] + rots[k - 1, Fp, i, 1] * r[3 + l] + rots[k - 1, Fp, i, 2] * r[6 + l])


@njit(cache=True, _nrt=False)
def _arcs_jac(z, SG, W):
    """Derivatives of the arc points and plate rotations w.r.t. every coordinate (W[1], W[3]), after :func:`_arcs`."""
    dpts, rots, drots, fb = W[1], W[2], W[3], W[10]
    K = z.shape[0]
    n = 3 * K
    for k in range(K):
        F = int(SG[k, SG_F])
        S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
        Fp = int(SG[k - 1, SG_F]) if k > 0 else 0
        for m in range(2 * F + 1):
            a, t, f1, f2, h1, h2 = fb[k, m, 0], fb[k, m, 1], fb[k, m, 2], fb[k, m, 3], fb[k, m, 4], fb[k, m, 5]
            dp = _arc_dp(a, f1, f2, h1, h2, S, ux, uy)
            for c in range(3):
                for i in range(3):
                    dpts[k, m, i, 3 * k + c] = dp[c][i] if k == 0 else (
                        rots[k - 1, Fp, i, 0] * dp[c][0] + rots[k - 1, Fp, i, 1] * dp[c][1]
                        + rots[k - 1, Fp, i, 2] * dp[c][2])
            if k > 0:  # a lower segment moves this one rigidly
                x, y, w = _arc_p(a, f1, f2, S, ux, uy)
                for q in range(3 * k):
                    for i in range(3):
                        dpts[k, m, i, q] = (drots[k - 1, Fp, i, 0, q] * x + drots[k - 1, Fp, i, 1, q] * y
                                            + drots[k - 1, Fp, i, 2, q] * w + dpts[k - 1, 2 * Fp, i, q])
            for q in range(3 * k + 3, n):
                for i in range(3):
                    dpts[k, m, i, q] = 0.0
            if m % 2:
                continue
            j = m // 2
            for i in range(3):
                for l in range(3):
                    drots[k, j, i, l, 3 * k] = 0.0  # R does not depend on S
            for c in (1, 2):
                dR = _arc_dR(a, t, f1, f2, h1, h2, ux, uy, c)
                q = 3 * k + c
                for i in range(3):
                    for l in range(3):
                        drots[k, j, i, l, q] = dR[3 * i + l] if k == 0 else (
                            rots[k - 1, Fp, i, 0] * dR[l] + rots[k - 1, Fp, i, 1] * dR[3 + l]
                            + rots[k - 1, Fp, i, 2] * dR[6 + l])
            Rl = _arc_R(a, t, f1, f2, ux, uy)
            for q in range(3 * k):
                for i in range(3):
                    for l in range(3):
                        drots[k, j, i, l, q] = (drots[k - 1, Fp, i, 0, q] * Rl[l]
                                                + drots[k - 1, Fp, i, 1, q] * Rl[3 + l]
                                                + drots[k - 1, Fp, i, 2, q] * Rl[6 + l])
            for q in range(3 * k + 3, n):
                for i in range(3):
                    for l in range(3):
                        drots[k, j, i, l, q] = 0.0


# one segment, in the plate frames: T(a)^-1 T(b) = T(b - a) on a constant-curvature arc
@njit(cache=True, _nrt=False)
def _mtv(R, v):
    """R^T v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2], R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


@njit(cache=True, _nrt=False)
def _mv(R, v):
    """R v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


@njit(cache=True, _nrt=False)
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, _nrt=False)
def loads1(z, mt, fe, me, SG, FR, jac, out, dout, fb):
    """point_loads of a one-segment robot, without the frames: every floor's loads computed in its
    base-plate frame, where a body at arc fraction b sits at the arc point of fraction b - a_j and
    the tool point at T(1 - a_j) tool; gravity, f_ext and m_ext are rotated by R(a_j)^T."""
    F = int(SG[0, SG_F])
    S, ux, uy = z[0, 0], z[0, 1], z[0, 2]
    t0 = ux * ux + uy * uy
    for m in range(2 * F + 1):
        a = m / (2.0 * F)
        t = (a * a) * t0
        _bend(fb, 0, m, a, t, jac)
    lump, plate = SG[0, SG_LUMP], SG[0, SG_PLATE]
    g = (FR[FR_G], FR[FR_G + 1], FR[FR_G + 2])
    tool = (FR[FR_TOOL], FR[FR_TOOL + 1], FR[FR_TOOL + 2])
    f = (fe[0], fe[1], fe[2])
    n_ = (me[0], me[1], me[2])
    zero = (0.0, 0.0, 0.0)
    Q = zero  # sum of m p over the bodies above plate j, plate-j frame
    dQS = dQx = dQy = zero
    mQ = 0.0
    for j in range(F - 1, -1, -1):
        m1 = 2 * (F - j) - 1  # this floor's OCMs, then its top plate (m2), in plate j's frame
        m2 = m1 + 1
        a1, a2 = fb[0, m1, 0], fb[0, m2, 0]
        p1 = _arc_p(a1, fb[0, m1, 2], fb[0, m1, 3], S, ux, uy)
        p2 = _arc_p(a2, fb[0, m2, 2], fb[0, m2, 3], S, ux, uy)
        Q = (Q[0] + lump * p1[0] + plate * p2[0], Q[1] + lump * p1[1] + plate * p2[1],
             Q[2] + lump * p1[2] + plate * p2[2])
        mQ += lump + plate
        aj = fb[0, 2 * j, 0]
        Rj = _arc_R(aj, fb[0, 2 * j, 1], fb[0, 2 * j, 2], fb[0, 2 * j, 3], ux, uy)  # plate j in the segment base frame
        Rt = _arc_R(a2, fb[0, m2, 1], fb[0, m2, 2], fb[0, m2, 3], ux, uy)  # the tip in plate j's frame
        Rtool = _mv(Rt, tool)
        q = (p2[0] + Rtool[0], p2[1] + Rtool[1], p2[2] + Rtool[2])  # tool point, plate-j frame
        gj, fj, nj = _mtv(Rj, g), _mtv(Rj, f), _mtv(Rj, n_)
        mf = mQ + mt
        C = (Q[0] + mt * q[0], Q[1] + mt * q[1], Q[2] + mt * q[2])
        c1, c2 = _cross(C, gj), _cross(q, fj)
        out[0, j, 0] = -(mf * gj[2] + fj[2])
        out[0, j, 1] = c1[0] + c2[0] + nj[0]
        out[0, j, 2] = c1[1] + c2[1] + nj[1]
        if not jac:
            continue
        d1 = _arc_dp(a1, fb[0, m1, 2], fb[0, m1, 3], fb[0, m1, 4], fb[0, m1, 5], S, ux, uy)
        d2 = _arc_dp(a2, fb[0, m2, 2], fb[0, m2, 3], fb[0, m2, 4], fb[0, m2, 5], S, ux, uy)
        for c in range(3):
            dp1, dp2 = d1[c], d2[c]
            if c == 0:
                dQS = (dQS[0] + lump * dp1[0] + plate * dp2[0], dQS[1] + lump * dp1[1] + plate * dp2[1],
                       dQS[2] + lump * dp1[2] + plate * dp2[2])
                dQ = dQS
                dq, dg, df, dn = dp2, zero, zero, zero
            else:
                if c == 1:
                    dQx = (dQx[0] + lump * dp1[0] + plate * dp2[0], dQx[1] + lump * dp1[1] + plate * dp2[1],
                           dQx[2] + lump * dp1[2] + plate * dp2[2])
                    dQ = dQx
                else:
                    dQy = (dQy[0] + lump * dp1[0] + plate * dp2[0], dQy[1] + lump * dp1[1] + plate * dp2[1],
                           dQy[2] + lump * dp1[2] + plate * dp2[2])
                    dQ = dQy
                mj = 2 * j
                dRj = _arc_dR(aj, fb[0, mj, 1], fb[0, mj, 2], fb[0, mj, 3], fb[0, mj, 4], fb[0, mj, 5], ux, uy, c)
                dRt = _mv(_arc_dR(a2, fb[0, m2, 1], fb[0, m2, 2], fb[0, m2, 3], fb[0, m2, 4], fb[0, m2, 5], ux, uy, c),
                          tool)
                dq = (dp2[0] + dRt[0], dp2[1] + dRt[1], dp2[2] + dRt[2])
                dg, df, dn = _mtv(dRj, g), _mtv(dRj, f), _mtv(dRj, n_)
            dC = (dQ[0] + mt * dq[0], dQ[1] + mt * dq[1], dQ[2] + mt * dq[2])
            e1, e2, e3, e4 = _cross(dC, gj), _cross(C, dg), _cross(dq, fj), _cross(q, df)
            dout[0, j, 0, c] = -(mf * dg[2] + df[2])
            dout[0, j, 1, c] = e1[0] + e2[0] + e3[0] + e4[0] + dn[0]
            dout[0, j, 2, c] = e1[1] + e2[1] + e3[1] + e4[1] + dn[1]


@njit(cache=True, _nrt=False)
def point_loads(z, mt, fe, me, SG, FR, jac, frames, W, out, dout, fb):
    """Floor loads of one configuration ``z`` (K, 3) (``(S, ux, uy)`` per segment), tool mass
    ``mt`` (kg) at the tool point, external force ``fe`` and moment ``me`` (3,) in the robot base
    frame (zeros for none). Fills the work tuple ``W`` (:func:`load_work`; ``out, dout, fb`` are its
    items 6, 7, 10, passed apart so that hot loops do not unpack it): the arc points and
    plate rotations of every segment in the robot base frame, the tool point, and per floor
    ``(Fz, Mx, My)`` in the floor's base-plate frame; with ``jac`` their exact derivatives with
    respect to every coordinate of z (index 3 k + c). Without ``frames``, a one-segment robot
    takes the shorter route of :func:`loads1` (the loads only, same values to rounding).

    The arc frame at fraction a of a segment is the tip frame of ``(a S, a ux, a uy)``
    (:func:`ocm.robot.kinematics.segment_transform`).
    """
    if z.shape[0] == 1 and not frames:
        loads1(z, mt, fe, me, SG, FR, jac, out, dout, fb)
    else:
        _chain_loads(z, mt, fe, me, SG, FR, jac, W)


@njit(cache=True, _nrt=False)
def _chain_loads(z, mt, fe, me, SG, FR, jac, W):
    """point_loads through the frames of every segment in the robot base frame (any K)."""
    pts, dpts, rots, drots, ptool, dptool, out, dout, dca, dcr = W[:10]
    K = z.shape[0]
    n = 3 * K
    _arcs(z, SG, W, jac)
    if jac:
        _arcs_jac(z, SG, W)
    # tool point
    kt = K - 1
    Ft = int(SG[kt, SG_F])
    Rt = rots[kt, Ft]
    pt = pts[kt, 2 * Ft]
    t0, t1, t2 = FR[FR_TOOL], FR[FR_TOOL + 1], FR[FR_TOOL + 2]
    for i in range(3):
        ptool[i] = pt[i] + (Rt[i, 0] * t0 + Rt[i, 1] * t1 + Rt[i, 2] * t2)
    if jac:
        for q in range(n):
            for i in range(3):
                dptool[i, q] = dpts[kt, 2 * Ft, i, q] + (drots[kt, Ft, i, 0, q] * t0 + drots[kt, Ft, i, 1, q] * t1
                                                        + drots[kt, Ft, i, 2, q] * t2)
    # loads from the tip down: mass and first moment sum m p of everything above each base plate
    g0, g1, g2 = FR[FR_G], FR[FR_G + 1], FR[FR_G + 2]
    fe0, fe1, fe2 = fe[0], fe[1], fe[2]
    m_above = mt
    ca0, ca1, ca2 = mt * ptool[0], mt * ptool[1], mt * ptool[2]
    if jac:
        for q in range(n):
            for i in range(3):
                dca[i, q] = mt * dptool[i, q]
    for k in range(K - 1, -1, -1):
        F = int(SG[k, SG_F])
        lump, plate = SG[k, SG_LUMP], SG[k, SG_PLATE]
        mr = 0.0
        cr0 = cr1 = cr2 = 0.0
        if jac:
            dcr[:, :] = 0.0
        mf = cf0 = cf1 = cf2 = 0.0
        for b in range(2 * F - 1, -1, -1):  # body b sits at arc point b + 1
            mb = lump if b % 2 == 0 else plate
            mr += mb
            cr0 += mb * pts[k, b + 1, 0]
            cr1 += mb * pts[k, b + 1, 1]
            cr2 += mb * pts[k, b + 1, 2]
            if jac:
                for q in range(n):
                    for i in range(3):
                        dcr[i, q] += mb * dpts[k, b + 1, i, q]
            if b % 2:
                continue
            j = b // 2  # floor j: its own OCMs (body 2j) and everything above
            mf = m_above + mr
            cf0, cf1, cf2 = ca0 + cr0, ca1 + cr1, ca2 + cr2
            o = pts[k, 2 * j]
            Rb = rots[k, j]
            fo0, fo1, fo2 = mf * g0 + fe0, mf * g1 + fe1, mf * g2 + fe2
            C0, C1, C2 = cf0 - mf * o[0], cf1 - mf * o[1], cf2 - mf * o[2]
            r0, r1, r2 = ptool[0] - o[0], ptool[1] - o[1], ptool[2] - o[2]
            mo0 = (C1 * g2 - C2 * g1) + (r1 * fe2 - r2 * fe1) + me[0]
            mo1 = (C2 * g0 - C0 * g2) + (r2 * fe0 - r0 * fe2) + me[1]
            mo2 = (C0 * g1 - C1 * g0) + (r0 * fe1 - r1 * fe0) + me[2]
            out[k, j, 0] = -(Rb[0, 2] * fo0 + Rb[1, 2] * fo1 + Rb[2, 2] * fo2)
            out[k, j, 1] = Rb[0, 0] * mo0 + Rb[1, 0] * mo1 + Rb[2, 0] * mo2
            out[k, j, 2] = Rb[0, 1] * mo0 + Rb[1, 1] * mo1 + Rb[2, 1] * mo2
            if not jac:
                continue
            dRb = drots[k, j]
            for q in range(n):
                dC0 = dca[0, q] + dcr[0, q] - mf * dpts[k, 2 * j, 0, q]
                dC1 = dca[1, q] + dcr[1, q] - mf * dpts[k, 2 * j, 1, q]
                dC2 = dca[2, q] + dcr[2, q] - mf * dpts[k, 2 * j, 2, q]
                dr0 = dptool[0, q] - dpts[k, 2 * j, 0, q]
                dr1 = dptool[1, q] - dpts[k, 2 * j, 1, q]
                dr2 = dptool[2, q] - dpts[k, 2 * j, 2, q]
                dm0 = (dC1 * g2 - dC2 * g1) + (dr1 * fe2 - dr2 * fe1)
                dm1 = (dC2 * g0 - dC0 * g2) + (dr2 * fe0 - dr0 * fe2)
                dm2 = (dC0 * g1 - dC1 * g0) + (dr0 * fe1 - dr1 * fe0)
                dout[k, j, 0, q] = -(dRb[0, 2, q] * fo0 + dRb[1, 2, q] * fo1 + dRb[2, 2, q] * fo2)
                dout[k, j, 1, q] = (dRb[0, 0, q] * mo0 + dRb[1, 0, q] * mo1 + dRb[2, 0, q] * mo2
                                    + Rb[0, 0] * dm0 + Rb[1, 0] * dm1 + Rb[2, 0] * dm2)
                dout[k, j, 2, q] = (dRb[0, 1, q] * mo0 + dRb[1, 1, q] * mo1 + dRb[2, 1, q] * mo2
                                    + Rb[0, 1] * dm0 + Rb[1, 1] * dm1 + Rb[2, 1] * dm2)
        m_above = mf
        ca0, ca1, ca2 = cf0, cf1, cf2
        if jac:
            for q in range(n):
                for i in range(3):
                    dca[i, q] += dcr[i, q]


@njit(cache=True)
def _loads_batch(z, mt, fe, me, SG, FR, jac, frames=True):
    """point_loads over configurations z (N, K, 3): (loads, their derivatives, arc points, plate
    rotations, tool point) per point (floor_loads; ``frames=False``: the one-segment route)."""
    N, K = z.shape[0], z.shape[1]
    Fmax = max_floors(SG)
    n = 3 * K
    W = load_work(K, Fmax)
    out = np.zeros((N, K, Fmax, 3))
    dout = np.zeros((N, K, Fmax, 3, n if jac else 0))
    pts = np.zeros((N, K, 2 * Fmax + 1, 3))
    rots = np.zeros((N, K, Fmax + 1, 3, 3))
    ptool = np.zeros((N, 3))
    for p in range(N):
        point_loads(z[p], mt[p], fe[p], me[p], SG, FR, jac, frames, W, W[6], W[7], W[10])
        copy_into(out[p], W[6])
        if jac:
            copy_into(dout[p], W[7])
        copy_into(pts[p], W[0])
        copy_into(rots[p], W[2])
        copy_into(ptool[p], W[4])
    return out, dout, pts, rots, ptool


@dataclass
class Loads:
    """Floor loads and what they are made of, one entry per segment (lists), batch leading."""

    Fz: list  # (..., F) axial load on each floor's columns + backbone (N), compression positive
    M: list  # (..., F, 2) moment of the loads about each floor's base plate centre, plate frame (N m)
    frames: list  # (R (..., F+1, 3, 3) at the plates, p (..., 2F+1, 3) at the arc points), robot base frame
    tool: tuple  # (R (..., 3, 3), p (..., 3)) tip orientation and tool point, robot base frame
    dFz: list | None = None  # (..., F, 3K) d Fz / dz (with jac=True), z = (S, ux, uy) of every segment
    dM: list | None = None  # (..., F, 2, 3K) d M / dz


def floor_loads(segments, su, base, gravity, tool_offset, tool_mass, f_ext=None, m_ext=None, jac=False) -> Loads:
    """Loads on every floor of every segment at configuration ``su`` (list of (S, ux, uy), each (...,)).

    ``base`` (4, 4) world pose of the robot base; ``gravity`` (3,) world (m/s^2); ``tool_offset``
    (3,) tool point in the tip frame (m); ``tool_mass`` (kg, scalar or (...,)) tool plus payload at
    the tool point; ``f_ext``/``m_ext`` (3,) or (..., 3): external force (N) at the tool point and
    moment (N m), world frame. Computed in the robot base frame (loads are frame-free). ``jac``:
    also the exact derivatives ``dFz``, ``dM`` with respect to every segment's (S, ux, uy).
    """
    K = len(segments)
    cols = [np.asarray(v, dtype=float) for sk in su for v in sk]
    Rb0 = np.asarray(base, dtype=float)[:3, :3]
    m_tool = np.asarray(tool_mass, dtype=float)
    fe = np.zeros(3) if f_ext is None else np.asarray(f_ext, dtype=float) @ Rb0
    me = np.zeros(3) if m_ext is None else np.asarray(m_ext, dtype=float) @ Rb0
    shape = np.broadcast_shapes(*(c.shape for c in cols), m_tool.shape, fe.shape[:-1], me.shape[:-1])
    z = np.stack([np.broadcast_to(c, shape) for c in cols], axis=-1).reshape(-1, K, 3)
    N = z.shape[0]
    out, dout, pts, rots, ptool = _loads_batch(
        z, kernel_array(m_tool, shape).reshape(N), kernel_array(fe, shape + (3,)).reshape(N, 3),
        kernel_array(me, shape + (3,)).reshape(N, 3), segment_array(segments),
        frame_array(base, gravity, tool_offset), jac, True)
    Fz, M, frames, dFz, dM = [], [], [], [], []
    for k, seg in enumerate(segments):
        F = seg.floors
        Fz.append(out[:, k, :F, 0].reshape(shape + (F,)))
        M.append(out[:, k, :F, 1:].reshape(shape + (F, 2)))
        frames.append((rots[:, k, :F + 1].reshape(shape + (F + 1, 3, 3)),
                       pts[:, k, :2 * F + 1].reshape(shape + (2 * F + 1, 3))))
        if jac:
            dFz.append(dout[:, k, :F, 0].reshape(shape + (F, 3 * K)))
            dM.append(dout[:, k, :F, 1:].reshape(shape + (F, 2, 3 * K)))
    R_tip = frames[-1][0][..., -1, :, :]
    return Loads(Fz=Fz, M=M, frames=frames, tool=(R_tip, ptool.reshape(shape + (3,))),
                 dFz=dFz if jac else None, dM=dM if jac else None)


def check_shapes(name, value, shape):
    a = np.asarray(value, dtype=float)
    if a.shape[-len(shape):] != shape:
        raise RangeError(f"{name} has shape {a.shape}: must end with {shape}")
    if not np.all(np.isfinite(a)):
        raise RangeError(f"{name} must be finite (no NaN or inf)")
    return a
