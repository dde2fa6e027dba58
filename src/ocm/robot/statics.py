"""Statics of OCM segments: loads floor by floor and their sharing between the columns (eqs. 27-31).

Frames and angles are those of :mod:`ocm.robot.kinematics`: column i of a segment sits at
``d (cos gamma_i, sin gamma_i)`` in every plate frame of the segment, ``gamma_i = gamma_1 +
(i - 1) 2 pi/3``; ``theta`` is the bending angle, ``phi`` the bending direction, ``u = theta (cos
phi, sin phi)``. A column force is the compressive load the column carries, push positive, the
sign of ``F_A`` in :mod:`ocm.actuator`.

Model (docs/robot.md "Statics"):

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocm.errors import RangeError


# ----------------------------------------------------------------------------- eqs. 27-29

def column_directions(gamma1: float) -> tuple[np.ndarray, np.ndarray]:
    """(cos gamma_i, sin gamma_i) of the three columns, each shape (3,)."""
    g = gamma1 + np.arange(3) * (2.0 * np.pi / 3.0)
    return np.cos(g), np.sin(g)


def share(Fz, Mx, My, d, gamma1=0.0):
    """Column forces (..., 3) in N carrying axial load ``Fz`` (N) and moment ``(Mx, My)`` (N m).

    The inverse of :func:`resultant` (eqs. 27-29 for any gamma_1): ``Fz`` is the compressive load
    the three columns carry together and ``(Mx, My)`` the moment of the loads about the plate
    centre that they balance. Unique: the three equations are independent for d > 0.
    """
    c, s = column_directions(gamma1)
    Fz, Mx, My = (np.asarray(v, dtype=float)[..., None] for v in (Fz, Mx, My))
    return Fz / 3.0 + (2.0 / (3.0 * d)) * (My * c - Mx * s)


def resultant(F, d, gamma1=0.0):
    """Axial load and moment ``(Fz, Mx, My)`` balanced by column forces ``F`` (..., 3) (eqs. 27-28).

    ``Fz = sum F_i``; the column forces exert ``d sum F_i (sin gamma_i, -cos gamma_i)`` on the body
    above, which balances the loads' moment, so ``(Mx, My) = -d sum F_i (sin gamma_i, -cos gamma_i)``.
    """
    c, s = column_directions(gamma1)
    F = np.asarray(F, dtype=float)
    return F.sum(-1), -d * (F @ s), d * (F @ c)


# ----------------------------------------------------------------------------- geometry

# Horner coefficients 1/(2k + n)! (highest power first) of f_n(t) = sum_k (-t)^k / (2k + n)!;
# 13 terms: below 1e-16 relative for theta <= 2 rad (t <= 4); larger bends use the closed forms
_NTERMS = 13
_T_SERIES = 4.0
_COEF = {n: [1.0 / math.factorial(2 * k + n) for k in reversed(range(_NTERMS))] for n in (1, 2)}


def bending_functions(t):
    """f1 = sin(theta)/theta and f2 = (1 - cos theta)/theta^2 of t = theta^2 (any shape), exact at 0.

    A polynomial (Horner) for t <= 4 (cheaper than sin/cos on arrays), the closed forms above.
    """
    f1 = np.full_like(t, _COEF[1][0])
    f2 = np.full_like(t, _COEF[2][0])
    mt = -t
    for c1, c2 in zip(_COEF[1][1:], _COEF[2][1:]):
        f1 *= mt
        f1 += c1
        f2 *= mt
        f2 += c2
    big = t > _T_SERIES
    if np.any(big):
        th = np.sqrt(t[big])
        f1[big] = np.sin(th) / th
        f2[big] = (1.0 - np.cos(th)) / t[big]
    return f1, f2


def arc_points(S, ux, uy, alphas, rotations=None):
    """Rotation (..., A', 3, 3) and position (..., A, 3) of the PCC frames at arc fractions ``alphas``.

    The frame at fraction a of a segment (S, ux, uy) is the tip frame of the segment
    (a S, a ux, a uy) (the formula of :func:`ocm.robot.kinematics.segment_transform`).
    ``rotations``: indices into ``alphas`` where the rotation is wanted (default all).
    """
    a = np.asarray(alphas, dtype=float)
    S, ux, uy = (np.asarray(v, dtype=float)[..., None] for v in (S, ux, uy))
    t0 = ux * ux + uy * uy
    t = (a * a) * t0
    f1, f2 = bending_functions(t)
    aS = a * S
    shape = np.broadcast_shapes(t.shape, aS.shape)
    p = np.empty(shape + (3,))
    g = aS * a * f2
    p[..., 0] = g * ux
    p[..., 1] = g * uy
    p[..., 2] = aS * f1
    if rotations is not None:
        a, f1, f2, t = a[rotations], f1[..., rotations], f2[..., rotations], t[..., rotations]
    vx, vy = a * ux, a * uy
    gx, gy = f2 * vx, f2 * vy
    R = np.empty(np.broadcast_shapes(vx.shape, S.shape) + (3, 3))
    R[..., 0, 0] = 1.0 - gx * vx
    R[..., 0, 1] = -gx * vy
    R[..., 0, 2] = f1 * vx
    R[..., 1, 0] = R[..., 0, 1]
    R[..., 1, 1] = 1.0 - gy * vy
    R[..., 1, 2] = f1 * vy
    R[..., 2, 0] = -R[..., 0, 2]
    R[..., 2, 1] = -R[..., 1, 2]
    R[..., 2, 2] = 1.0 - f2 * t
    return R, p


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


@dataclass
class Loads:
    """Floor loads and what they are made of, one entry per segment (lists), batch leading."""

    Fz: list  # (..., F) axial load on each floor's columns + backbone (N), compression positive
    M: list  # (..., F, 2) moment of the loads about each floor's base plate centre, plate frame (N m)
    frames: list  # (R (..., F+1, 3, 3) at the plates, p (..., 2F+1, 3) at the arc points), robot base frame
    tool: tuple  # (R (..., 3, 3), p (..., 3)) tip orientation and tool point, robot base frame


def _rotmul(A, B):
    """A @ B for stacks of 3x3 (or 3xn) matrices, by components (faster than matmul for tiny matrices)."""
    return (A[..., :, 0, None] * B[..., None, 0, :] + A[..., :, 1, None] * B[..., None, 1, :]
            + A[..., :, 2, None] * B[..., None, 2, :])


def chain_frames(segments, su):
    """Frames of every segment in the robot base frame.

    ``su``: list of (S, ux, uy) per segment, each (...,). Returns per segment
    ``(R (..., F+1, 3, 3) at the plates, p (..., 2F+1, 3) at every arc point)``, base to tip.
    """
    R0 = p0 = None
    out = []
    for seg, (S, ux, uy) in zip(segments, su):
        Ra, pa = arc_points(S, ux, uy, seg.alphas, rotations=slice(0, None, 2))
        if R0 is None:
            R, p = Ra, pa
        else:
            R = _rotmul(R0[..., None, :, :], Ra)
            p = _rotmul(R0[..., None, :, :], pa[..., None])[..., 0] + p0[..., None, :]
        out.append((R, p))
        R0, p0 = R[..., -1, :, :], p[..., -1, :]
    return out


def floor_loads(segments, su, base, gravity, tool_offset, tool_mass, f_ext=None, m_ext=None) -> Loads:
    """Loads on every floor of every segment at configuration ``su`` (list of (S, ux, uy), each (...,)).

    ``base`` (4, 4) world pose of the robot base; ``gravity`` (3,) world (m/s^2); ``tool_offset``
    (3,) tool point in the tip frame (m); ``tool_mass`` (kg, scalar or (...,)) tool plus payload at
    the tool point; ``f_ext``/``m_ext`` (3,) or (..., 3): external force (N) at the tool point and
    moment (N m), world frame. Computed in the robot base frame (loads are frame-free).
    """
    Rb0 = np.asarray(base, dtype=float)[:3, :3]
    frames = chain_frames(segments, su)
    g = np.asarray(gravity, dtype=float) @ Rb0  # R^T g
    R_tip, p_tip = frames[-1][0][..., -1, :, :], frames[-1][1][..., -1, :]
    p_tool = p_tip + R_tip @ np.asarray(tool_offset, dtype=float)
    m_tool = np.asarray(tool_mass, dtype=float)
    fe = None if f_ext is None else np.asarray(f_ext, dtype=float) @ Rb0
    me = None if m_ext is None else np.asarray(m_ext, dtype=float) @ Rb0
    # mass above and first moment sum m p of everything above, accumulated from the tip
    m_above = m_tool
    c_above = m_tool[..., None] * p_tool
    Fz, M = [None] * len(segments), [None] * len(segments)
    for k in range(len(segments) - 1, -1, -1):
        seg = segments[k]
        R, p = frames[k]
        mb = seg.body_masses
        nb = 2 * seg.floors
        # reverse cumulative sums over this segment's bodies (alphas[1:]), tip first
        mrev = np.cumsum(mb[::-1])
        crev = np.cumsum(mb[::-1, None] * p[..., :0:-1, :], axis=-2)  # (..., 2F, 3), tip first
        idx = nb - 1 - 2 * np.arange(seg.floors)  # floor j's first body above is index 2j
        m_f = m_above[..., None] + mrev[idx]  # (..., F)
        c_f = c_above[..., None, :] + crev[..., idx, :]  # (..., F, 3)
        o = p[..., 0:-1:2, :]  # base plates (..., F, 3)
        Rb = R[..., :-1, :, :]  # (..., F, 3, 3)
        # force on the body above: m g + f_ext; moment about o: (sum m p - m o) x g + (p_tool - o) x f_ext
        force = m_f[..., None] * g
        mom = np.cross(c_f - m_f[..., None] * o, g)
        if fe is not None:
            force = force + fe[..., None, :]
            mom = mom + np.cross(p_tool[..., None, :] - o, fe[..., None, :])
        if me is not None:
            mom = mom + me[..., None, :]
        # plate-frame components: the columns of Rb are the plate axes
        Fz[k] = -(Rb[..., 0, 2] * force[..., 0] + Rb[..., 1, 2] * force[..., 1] + Rb[..., 2, 2] * force[..., 2])
        Mx = Rb[..., 0, 0] * mom[..., 0] + Rb[..., 1, 0] * mom[..., 1] + Rb[..., 2, 0] * mom[..., 2]
        My = Rb[..., 0, 1] * mom[..., 0] + Rb[..., 1, 1] * mom[..., 1] + Rb[..., 2, 1] * mom[..., 2]
        M[k] = np.stack([Mx, My], axis=-1)
        m_above = m_f[..., 0]
        c_above = c_f[..., 0, :]
    return Loads(Fz=Fz, M=M, frames=frames, tool=(R_tip, p_tool))


def check_shapes(name, value, shape):
    a = np.asarray(value, dtype=float)
    if a.shape[-len(shape):] != shape:
        raise RangeError(f"{name} has shape {a.shape}: must end with {shape}")
    if not np.all(np.isfinite(a)):
        raise RangeError(f"{name} must be finite (no NaN or inf)")
    return a
