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

import math
from dataclasses import dataclass

import numpy as np

from ocm.compiling import njit, register_jitable
from ocm.errors import RangeError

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
# Horner coefficients (highest power first) of f_n(t) = sum_k (-t)^k / (2k + n)! (n = 1, 2) and of
# their t-derivatives f_n'(t) = sum_{k>=1} (-1)^k k t^(k-1) / (2k + n)!; 13 terms: below 1e-16
# relative for theta <= 2 rad (t <= 4); larger bends use the closed forms
_NTERMS = 13
_T_SERIES = 4.0
_COEF = np.array([[1.0 / math.factorial(2 * k + n) for k in reversed(range(_NTERMS))] for n in (1, 2)])
_DCOEF = np.array([[(-1) ** k * k / math.factorial(2 * k + n) for k in reversed(range(1, _NTERMS))] for n in (1, 2)])


@njit(cache=True, inline="always")
def bending_functions(t):
    """f1 = sin(theta)/theta and f2 = (1 - cos theta)/theta^2 of t = theta^2, exact at 0.

    A polynomial (Horner) for t <= 4, the closed forms above it.
    """
    if t > _T_SERIES:
        th = math.sqrt(t)
        return math.sin(th) / th, (1.0 - math.cos(th)) / t
    f1 = _COEF[0, 0]
    f2 = _COEF[1, 0]
    mt = -t
    for q in range(1, _NTERMS):
        f1 = f1 * mt + _COEF[0, q]
        f2 = f2 * mt + _COEF[1, q]
    return f1, f2


@njit(cache=True, inline="always")
def bending_derivatives(t, f1, f2):
    """df1/dt = (f3 - f2)/2 and df2/dt = (2 f4 - f3)/2 (f3, f4 as in ocm.robot.kinematics) at t = theta^2,
    from their series for t <= 4, else from the closed forms f3 = (1 - f1)/t, f4 = (1/2 - f2)/t."""
    if t > _T_SERIES:
        f3 = (1.0 - f1) / t
        f4 = (0.5 - f2) / t
        return 0.5 * (f3 - f2), 0.5 * (2.0 * f4 - f3)
    h1 = _DCOEF[0, 0]
    h2 = _DCOEF[1, 0]
    for q in range(1, _NTERMS - 1):
        h1 = h1 * t + _DCOEF[0, q]
        h2 = h2 * t + _DCOEF[1, q]
    return h1, h2


@njit(cache=True)
def load_work(K, Fmax):
    """Work arrays for :func:`point_loads` of a robot with K segments of at most Fmax floors
    (views of one allocation)."""
    n = 3 * K
    A, Q = 2 * Fmax + 1, Fmax + 1
    buf = np.zeros(K * A * 3 * (1 + n) + K * Q * 9 * (1 + n) + 3 * (1 + n) + K * Fmax * 3 * (1 + n)
                   + 6 * n + K * A * 6 + 27)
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
    fb = buf[o:o + K * A * 6].reshape((K, A, 6))  # 10: bending functions per arc point
    o += K * A * 6
    sc = buf[o:o + 27].reshape((3, 3, 3))  # 11: scratch
    return (pts, dpts, rots, drots, ptool, dptool, out, dout, dca, dcr, fb, sc)


@njit(cache=True)
def _arcs(z, SG, W):
    """Arc points and plate rotations of every segment in the robot base frame (W[0], W[2])."""
    pts, rots, fb = W[0], W[2], W[10]
    for k in range(z.shape[0]):
        F = int(SG[k, SG_F])
        S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
        t0 = ux * ux + uy * uy
        Fp = int(SG[k - 1, SG_F]) if k > 0 else 0
        for m in range(2 * F + 1):
            a = m / (2.0 * F)
            t = (a * a) * t0
            f1, f2 = bending_functions(t)
            fb[k, m, 2] = f1
            fb[k, m, 3] = f2
            aS = a * S
            g = aS * a * f2
            x, y, w = g * ux, g * uy, aS * f1
            if k == 0:
                pts[0, m, 0] = x
                pts[0, m, 1] = y
                pts[0, m, 2] = w
            else:
                for i in range(3):
                    pts[k, m, i] = (rots[k - 1, Fp, i, 0] * x + rots[k - 1, Fp, i, 1] * y + rots[k - 1, Fp, i, 2] * w
                                    + pts[k - 1, 2 * Fp, i])
            if m % 2:
                continue
            vx, vy = a * ux, a * uy
            gx, gy = f2 * vx, f2 * vy
            r00, r01, r02 = 1.0 - gx * vx, -gx * vy, f1 * vx
            r11, r12, r22 = 1.0 - gy * vy, f1 * vy, 1.0 - f2 * t
            j = m // 2
            if k == 0:
                rots[0, j, 0, 0], rots[0, j, 0, 1], rots[0, j, 0, 2] = r00, r01, r02
                rots[0, j, 1, 0], rots[0, j, 1, 1], rots[0, j, 1, 2] = r01, r11, r12
                rots[0, j, 2, 0], rots[0, j, 2, 1], rots[0, j, 2, 2] = -r02, -r12, r22
            else:
                for i in range(3):
                    q0, q1, q2 = rots[k - 1, Fp, i, 0], rots[k - 1, Fp, i, 1], rots[k - 1, Fp, i, 2]
                    rots[k, j, i, 0] = q0 * r00 + q1 * r01 + q2 * -r02
                    rots[k, j, i, 1] = q0 * r01 + q1 * r11 + q2 * -r12
                    rots[k, j, i, 2] = q0 * r02 + q1 * r12 + q2 * r22


@njit(cache=True)
def _arcs_jac(z, SG, W):
    """Derivatives of the arc points and plate rotations w.r.t. every coordinate (W[1], W[3])."""
    dpts, rots, drots, fb, sc = W[1], W[2], W[3], W[10], W[11]
    dp, Rl, dR = sc[0], sc[1], sc[2]  # local d p/d(S, ux, uy) (rows), local rotation, its derivative
    K = z.shape[0]
    n = 3 * K
    for k in range(K):
        F = int(SG[k, SG_F])
        S, ux, uy = z[k, 0], z[k, 1], z[k, 2]
        t0 = ux * ux + uy * uy
        Fp = int(SG[k - 1, SG_F]) if k > 0 else 0
        for m in range(2 * F + 1):
            a = m / (2.0 * F)
            a2 = a * a
            t = a2 * t0
            f1, f2 = fb[k, m, 2], fb[k, m, 3]
            h1, h2 = bending_derivatives(t, f1, f2)
            # p = (a^2 S f2 u, a S f1) with dt/du_c = 2 a^2 u_c
            aS, a2S = a * S, a2 * S
            dtx, dty = 2.0 * a2 * ux, 2.0 * a2 * uy
            dp[0, 0], dp[0, 1], dp[0, 2] = a2 * f2 * ux, a2 * f2 * uy, a * f1
            dp[1, 0], dp[1, 1], dp[1, 2] = a2S * (h2 * dtx * ux + f2), a2S * h2 * dtx * uy, aS * h1 * dtx
            dp[2, 0], dp[2, 1], dp[2, 2] = a2S * h2 * dty * ux, a2S * (h2 * dty * uy + f2), aS * h1 * dty
            for c in range(3):
                q = 3 * k + c
                for i in range(3):
                    if k == 0:
                        dpts[0, m, i, q] = dp[c, i]
                    else:
                        dpts[k, m, i, q] = (rots[k - 1, Fp, i, 0] * dp[c, 0] + rots[k - 1, Fp, i, 1] * dp[c, 1]
                                            + rots[k - 1, Fp, i, 2] * dp[c, 2])
            if k > 0:  # a lower segment moves this one rigidly
                g = aS * a * f2
                x, y, w = g * ux, g * uy, aS * f1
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
            vx, vy = a * ux, a * uy
            gx, gy = f2 * vx, f2 * vy
            Rl[0, 0], Rl[0, 1], Rl[0, 2] = 1.0 - gx * vx, -gx * vy, f1 * vx
            Rl[1, 0], Rl[1, 1], Rl[1, 2] = -gx * vy, 1.0 - gy * vy, f1 * vy
            Rl[2, 0], Rl[2, 1], Rl[2, 2] = -f1 * vx, -f1 * vy, 1.0 - f2 * t
            for i in range(3):
                for l in range(3):
                    drots[k, j, i, l, 3 * k] = 0.0  # R does not depend on S
            for c in (1, 2):
                dvx = a if c == 1 else 0.0
                dvy = a if c == 2 else 0.0
                dt = dtx if c == 1 else dty
                df1, df2 = h1 * dt, h2 * dt
                dgx, dgy = df2 * vx + f2 * dvx, df2 * vy + f2 * dvy
                dR[0, 0] = -(dgx * vx + gx * dvx)
                dR[0, 1] = -(dgx * vy + gx * dvy)
                dR[0, 2] = df1 * vx + f1 * dvx
                dR[1, 0] = dR[0, 1]
                dR[1, 1] = -(dgy * vy + gy * dvy)
                dR[1, 2] = df1 * vy + f1 * dvy
                dR[2, 0] = -dR[0, 2]
                dR[2, 1] = -dR[1, 2]
                dR[2, 2] = -(df2 * t + f2 * dt)
                q = 3 * k + c
                for i in range(3):
                    for l in range(3):
                        if k == 0:
                            drots[0, j, i, l, q] = dR[i, l]
                        else:
                            drots[k, j, i, l, q] = (rots[k - 1, Fp, i, 0] * dR[0, l] + rots[k - 1, Fp, i, 1] * dR[1, l]
                                                    + rots[k - 1, Fp, i, 2] * dR[2, l])
            for q in range(3 * k):
                for i in range(3):
                    for l in range(3):
                        drots[k, j, i, l, q] = (drots[k - 1, Fp, i, 0, q] * Rl[0, l]
                                                + drots[k - 1, Fp, i, 1, q] * Rl[1, l]
                                                + drots[k - 1, Fp, i, 2, q] * Rl[2, l])
            for q in range(3 * k + 3, n):
                for i in range(3):
                    for l in range(3):
                        drots[k, j, i, l, q] = 0.0


# one segment, in the plate frames: T(a)^-1 T(b) = T(b - a) on a constant-curvature arc
@njit(cache=True, inline="always")
def _mtv(R, v):
    """R^T v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[3] * v[1] + R[6] * v[2], R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
            R[2] * v[0] + R[5] * v[1] + R[8] * v[2])


@njit(cache=True, inline="always")
def _mv(R, v):
    """R v, R a row-major 9-tuple."""
    return (R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2])


@njit(cache=True, inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True, inline="always")
def _arc_p(a, f1, f2, S, ux, uy):
    """Arc point at fraction a (f1, f2 of t = a^2 |u|^2)."""
    aS = a * S
    g = aS * a * f2
    return (g * ux, g * uy, aS * f1)


@njit(cache=True, inline="always")
def _arc_dp(a, f1, f2, h1, h2, S, ux, uy):
    """d(arc point)/d(S, ux, uy): three 3-tuples (h1, h2: t-derivatives of f1, f2)."""
    a2 = a * a
    aS, a2S = a * S, a2 * S
    dtx, dty = 2.0 * a2 * ux, 2.0 * a2 * uy
    return ((a2 * f2 * ux, a2 * f2 * uy, a * f1),
            (a2S * (h2 * dtx * ux + f2), a2S * h2 * dtx * uy, aS * h1 * dtx),
            (a2S * h2 * dty * ux, a2S * (h2 * dty * uy + f2), aS * h1 * dty))


@njit(cache=True, inline="always")
def _arc_R(a, t, f1, f2, ux, uy):
    """Arc rotation at fraction a, row-major 9-tuple."""
    vx, vy = a * ux, a * uy
    gx, gy = f2 * vx, f2 * vy
    return (1.0 - gx * vx, -gx * vy, f1 * vx, -gx * vy, 1.0 - gy * vy, f1 * vy, -f1 * vx, -f1 * vy, 1.0 - f2 * t)


@njit(cache=True, inline="always")
def _arc_dR(a, t, f1, f2, h1, h2, ux, uy, c):
    """d(arc rotation)/du_c, c = 1 (ux) or 2 (uy), row-major 9-tuple."""
    vx, vy = a * ux, a * uy
    gx, gy = f2 * vx, f2 * vy
    dvx = a if c == 1 else 0.0
    dvy = a if c == 2 else 0.0
    dt = 2.0 * a * (vx if c == 1 else vy)
    df1, df2 = h1 * dt, h2 * dt
    dgx, dgy = df2 * vx + f2 * dvx, df2 * vy + f2 * dvy
    d01 = -(dgx * vy + gx * dvy)
    d02 = df1 * vx + f1 * dvx
    d12 = df1 * vy + f1 * dvy
    return (-(dgx * vx + gx * dvx), d01, d02, d01, -(dgy * vy + gy * dvy), d12, -d02, -d12, -(df2 * t + f2 * dt))


@njit(cache=True)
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
        f1, f2 = bending_functions(t)
        fb[0, m, 0], fb[0, m, 1], fb[0, m, 2], fb[0, m, 3] = a, t, f1, f2
        if jac:
            fb[0, m, 4], fb[0, m, 5] = bending_derivatives(t, f1, f2)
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


@njit(cache=True)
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


@njit(cache=True)
def _chain_loads(z, mt, fe, me, SG, FR, jac, W):
    """point_loads through the frames of every segment in the robot base frame (any K)."""
    pts, dpts, rots, drots, ptool, dptool, out, dout, dca, dcr = W[:10]
    K = z.shape[0]
    n = 3 * K
    _arcs(z, SG, W)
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
    Fmax = 0
    for k in range(K):
        Fmax = max(Fmax, int(SG[k, SG_F]))
    n = 3 * K
    W = load_work(K, Fmax)
    out = np.zeros((N, K, Fmax, 3))
    dout = np.zeros((N, K, Fmax, 3, n if jac else 0))
    pts = np.zeros((N, K, 2 * Fmax + 1, 3))
    rots = np.zeros((N, K, Fmax + 1, 3, 3))
    ptool = np.zeros((N, 3))
    for p in range(N):
        point_loads(z[p], mt[p], fe[p], me[p], SG, FR, jac, frames, W, W[6], W[7], W[10])
        out[p] = W[6]
        if jac:
            dout[p] = W[7]
        pts[p] = W[0]
        rots[p] = W[2]
        ptool[p] = W[4]
    return out, dout, pts, rots, ptool


@dataclass
class Loads:
    """Floor loads and what they are made of, one entry per segment (lists), batch leading."""

    Fz: list  # (..., F) axial load on each floor's columns + backbone (N), compression positive
    M: list  # (..., F, 2) moment of the loads about each floor's base plate centre, plate frame (N m)
    frames: list  # (R (..., F+1, 3, 3) at the plates, p (..., 2F+1, 3) at the arc points), robot base frame
    tool: tuple  # (R (..., 3, 3), p (..., 3)) tip orientation and tool point, robot base frame
    dFz: list = None  # (..., F, 3K) d Fz / dz (with jac=True), z = (S, ux, uy) of every segment
    dM: list = None  # (..., F, 2, 3K) d M / dz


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
        z, np.broadcast_to(m_tool, shape).reshape(N).copy(), np.broadcast_to(fe, shape + (3,)).reshape(N, 3).copy(),
        np.broadcast_to(me, shape + (3,)).reshape(N, 3).copy(), segment_array(segments),
        frame_array(base, gravity, tool_offset), jac)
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
