"""Constant-curvature kinematics of three-actuator continuum segments (paper eq. 26; Webster & Jones 2010).

Conventions (SI units: m, rad)
------------------------------
* A segment has three actuator columns at radial distance ``d`` from the backbone axis, at
  angles ``gamma_i = gamma_1 + (i - 1) 2 pi / 3`` (i = 1, 2, 3) in the x-y plane of the segment
  base frame, measured from +x (default ``gamma_1 = 0``: column 1 on +x).
* Configuration ``(S, theta, phi)``: backbone arc length ``S`` (m); bending angle ``theta >= 0``
  (rad), the total rotation of the tip frame; bending direction ``phi`` (rad), the direction in
  the base x-y plane toward which the tip moves (the centre of curvature lies on that side).
  Columns on the ``phi`` side are inside the bend and shorter (eq. 26)::

      l_i = S - theta d cos(gamma_i - phi)

  The paper swaps the names theta/phi between eq. 26 and eq. 31; here theta is always the
  bending angle and phi the bending direction.
* Smooth coordinates ``(S, ux, uy)`` with the bending vector ``u = theta (cos phi, sin phi)``,
  linear in the lengths: ``S = mean(l)``, ``u = -(2 / (3 d)) sum_i l_i (cos gamma_i, sin gamma_i)``.
  Both are evaluated on the differences ``l_i - l_1`` (exact because the column directions sum to
  zero), so equal lengths give exactly ``u = 0`` and ``S = l_1``. ``phi = atan2(uy, ux)``, and
  ``phi = 0`` when ``theta = 0``.
* Tip transform ``T = Rz(phi) [Ry(theta), ((S/theta)(1 - cos theta), 0, (S/theta) sin theta)] Rz(-phi)``,
  written analytically in ``(S, ux, uy)`` with ``t = theta^2 = ux^2 + uy^2``::

      R = exp([w]x),  w = (-uy, ux, 0)        (rotation vector perpendicular to the bending direction)
        = I + f1 [w]x + f2 [w]x^2
        = [[1 - f2 ux^2,  -f2 ux uy,    f1 ux ],
           [ -f2 ux uy,  1 - f2 uy^2,   f1 uy ],
           [ -f1 ux,     -f1 uy,      1 - f2 t]]
      p = S (f2 ux, f2 uy, f1)

  with the even, entire bending functions ``f_n(theta) = sum_k (-t)^k / (2k + n)!``::

      f1 = sin(theta)/theta,  f2 = (1 - cos theta)/theta^2,
      f3 = (theta - sin theta)/theta^3,  f4 = (cos theta - 1 + theta^2/2)/theta^4,

  evaluated by their Taylor series (Horner, N_TERMS terms: below 1e-16 relative) for
  ``t <= T_SERIES`` (theta <= 2 rad; exact at theta = 0: f1 = 1, f2 = 1/2) and by the closed forms
  above it, so ``T`` is C-infinity in ``(S, ux, uy)`` and never divides by zero. Their
  t-derivatives are ``f1' = (f3 - f2)/2`` and ``f2' = (2 f4 - f3)/2``.
* One source for the compiled kernels and the arrays: the bending functions and the arc transform
  are ``register_jitable`` functions of scalars (:func:`bending_f12`, :func:`bending_f34`,
  :func:`arc_rotation`, :func:`arc_position`; the pattern of :mod:`ocm.elements`). The compiled
  statics and FK (:mod:`ocm.robot.statics`, :mod:`ocm.robot.fast`) inline them; called from
  Python they are plain functions (the control loop's scalar kinematics, :mod:`ocm.robot.segment`);
  the array functions below evaluate the same series and closed forms on whole batches.
* Arrays: every function broadcasts over leading batch dimensions, e.g. lengths ``(..., 3)`` give
  transforms ``(..., 4, 4)``. Quaternions are scalar first ``(w, x, y, z)``, Hamilton product.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from ocm.compiling import register_jitable
from ocm.errors import DesignError, RangeError

T_SERIES = 4.0  # theta^2 (rad^2) up to which f_n uses its Taylor series (theta <= 2 rad)
N_TERMS = 13  # Taylor terms of f_n: the first one left out is below 1e-16 f_n at t = T_SERIES
# Horner coefficients (1/(2k + 1)!, 1/(2k + 2)!) of (f1, f2) and (1/(2k + 3)!, 1/(2k + 4)!) of (f3, f4)
# in powers of -theta^2, highest first
_C12, _C34 = (tuple((1.0 / math.factorial(2 * k + n), 1.0 / math.factorial(2 * k + n + 1))
                    for k in reversed(range(N_TERMS))) for n in (1, 3))


# ----------------------------------------------------------------------------- validation

def _require(ok, name, value, allowed, error=RangeError):
    """Raise ``error`` naming ``name``, its first offending value and what is allowed, unless all ``ok``."""
    if ok is True or (ok is not False and ok.all()):
        return
    bad = ~np.broadcast_to(ok, np.shape(value))
    first = np.asarray(value, dtype=float)[bad].flat[0]
    where = f" at index {tuple(int(i) for i in np.argwhere(bad)[0])}" if bad.ndim else ""
    raise error(f"{name} = {first!r}{where} is not allowed: must be {allowed}")


def _array(name, value, tail=(), positive=False):
    """``value`` as a float array whose trailing shape is ``tail``, finite (and > 0 if ``positive``)."""
    a = np.asarray(value, dtype=float)
    if a.shape[a.ndim - len(tail):] != tail or a.ndim < len(tail):
        dims = ", ".join(["..."] + [str(n) for n in tail])
        raise RangeError(f"{name} has shape {a.shape}: {name} must have shape ({dims})")
    if positive:
        _require((a > 0) & (a < np.inf), name, a, "finite and > 0 m")
    else:
        _require(np.isfinite(a), name, a, "finite (no NaN or inf)")
    return a


def _design(d, gamma1):
    """Validated column radius ``d`` (m, > 0) and angle ``gamma1`` (rad) as floats."""
    d, gamma1 = float(d), float(gamma1)
    _require(0 < d < math.inf, "d", d, "finite and > 0 m (column radius)", DesignError)
    _require(math.isfinite(gamma1), "gamma1", gamma1, "finite (rad, angle of column 1)", DesignError)
    return d, gamma1


@functools.lru_cache(maxsize=64)
def _column_directions(gamma1):
    """Read-only (2, 3) array of (cos gamma_i, sin gamma_i) for the three columns."""
    gamma = gamma1 + np.arange(3) * (2 * np.pi / 3)
    directions = np.stack([np.cos(gamma), np.sin(gamma)])
    directions.flags.writeable = False
    return directions


# ----------------------------------------------------------------------------- lengths <-> configuration

def lengths_to_su(l, d, gamma1=0.0):
    """Smooth configuration ``(S, ux, uy)`` (m, rad, rad) from column lengths ``l`` (..., 3) in m (eq. 26).

    ``S = mean(l)``, ``u = -(2/(3d)) sum_i l_i (cos gamma_i, sin gamma_i)``, computed on ``l_i - l_1``.
    """
    l = _array("l", l, (3,), positive=True)
    d, gamma1 = _design(d, gamma1)
    dl = l[..., 1:] - l[..., :1]
    ux, uy = np.moveaxis(dl @ (-2.0 / (3.0 * d) * _column_directions(gamma1)[:, 1:].T), -1, 0)
    return l[..., 0] + dl.sum(axis=-1) / 3.0, ux, uy


def su_to_lengths(S, ux, uy, d, gamma1=0.0):
    """Column lengths (..., 3) in m from ``(S, ux, uy)`` (m, rad, rad) (eq. 26), inverse of lengths_to_su.

    ``l_i = S - d (ux cos gamma_i + uy sin gamma_i)``.
    """
    d, gamma1 = _design(d, gamma1)
    S, ux, uy = _array("S", S), _array("ux", ux), _array("uy", uy)
    u = np.stack(np.broadcast_arrays(ux, uy), axis=-1)
    l = S[..., None] - d * (u @ _column_directions(gamma1))
    _require(l > 0, "l (from S, ux, uy)", l, "> 0 m: the bend theta*d must stay below S")
    return l


def lengths_to_config(l, d, gamma1=0.0):
    """``(S, theta, phi)`` from column lengths ``l`` (..., 3) in m (eq. 26).

    Arc length ``S`` (m), bending angle ``theta = |u| >= 0`` (rad), bending direction
    ``phi = atan2(uy, ux)`` in [-pi, pi] (rad), ``phi = 0`` for a straight segment.
    """
    S, ux, uy = lengths_to_su(l, d, gamma1)
    theta = np.hypot(ux, uy)
    return S, theta, np.where(theta == 0, 0.0, np.arctan2(uy, ux))[()]


def config_to_lengths(S, theta, phi, d, gamma1=0.0):
    """Column lengths (..., 3) in m from ``(S, theta, phi)`` (m, rad, rad) (eq. 26).

    ``l_i = S - theta d cos(gamma_i - phi)``; the exact inverse of :func:`lengths_to_config`.
    """
    theta, phi = _array("theta", theta), _array("phi", phi)
    _require(theta >= 0, "theta", theta, ">= 0 rad (bend the other way with phi + pi)")
    return su_to_lengths(S, theta * np.cos(phi), theta * np.sin(phi), d, gamma1)


# ----------------------------------------------------------------------------- transforms

@register_jitable
def _horner_pair(t, C):
    """Two series in -t evaluated together by Horner's rule, coefficients C ((c_a, c_b), ...) highest first."""
    mt = -t
    a = b = 0.0
    for ca, cb in C:
        a = a * mt + ca
        b = b * mt + cb
    return a, b


@register_jitable
def series12(t):
    """(f1, f2) of t = theta^2 by their Taylor series (Horner); for t <= T_SERIES. Floats or arrays."""
    return _horner_pair(t, _C12)


@register_jitable
def series34(t):
    """(f3, f4) of t = theta^2 by their Taylor series (Horner); for t <= T_SERIES. Floats or arrays."""
    return _horner_pair(t, _C34)


@register_jitable
def closed12(t):
    """(f1, f2) = (sin(theta)/theta, (1 - cos theta)/theta^2) at t = theta^2 > 0. Floats or arrays."""
    th = np.sqrt(t)
    return np.sin(th) / th, (1.0 - np.cos(th)) / t


@register_jitable
def closed34(t, f1, f2):
    """(f3, f4) = ((1 - f1)/t, (1/2 - f2)/t) at t = theta^2 > 0 (f_{n+2} = (1/n! - f_n)/t). Floats or arrays."""
    return (1.0 - f1) / t, (0.5 - f2) / t


@register_jitable
def bending_f12(t):
    """(f1, f2) of a scalar t = theta^2 (rad^2): the series up to T_SERIES, the closed forms above."""
    if t > T_SERIES:
        return closed12(t)
    return series12(t)


@register_jitable
def bending_f34(t, f1, f2):
    """(f3, f4) of a scalar t = theta^2 given its (f1, f2): the series up to T_SERIES, the closed forms above."""
    if t > T_SERIES:
        return closed34(t, f1, f2)
    return series34(t)


@register_jitable
def bending_dt(f2, f3, f4):
    """(df1/dt, df2/dt) = ((f3 - f2)/2, (2 f4 - f3)/2), the t-derivatives of f1, f2 (t = theta^2)."""
    return 0.5 * (f3 - f2), 0.5 * (2.0 * f4 - f3)


@register_jitable
def arc_rotation(ux, uy, t, f1, f2):
    """Tip rotation ``R = I + f1 [w]x + f2 [w]x^2``, ``w = (-uy, ux, 0)``, of bending vector (ux, uy)
    (rad) with t = ux^2 + uy^2 and its f1, f2: a row-major 9-tuple. Floats or arrays."""
    gx, gy = f2 * ux, f2 * uy
    return (1.0 - gx * ux, -gx * uy, f1 * ux, -gx * uy, 1.0 - gy * uy, f1 * uy, -f1 * ux, -f1 * uy, 1.0 - f2 * t)


@register_jitable
def arc_position(S, ux, uy, f1, f2):
    """Tip position ``p = S (f2 ux, f2 uy, f1)`` (m) of an arc of length S (m) and bending vector
    (ux, uy) (rad) with its f1, f2: a 3-tuple. Floats or arrays."""
    return S * (f2 * ux), S * (f2 * uy), S * f1


@register_jitable
def arc_position_jac(S, ux, uy, f1, f2, h1, h2):
    """d p / d(S, ux, uy) of :func:`arc_position`: three 3-tuples (m/m, m/rad, m/rad); h1, h2 the
    t-derivatives of f1, f2 (:func:`bending_dt`), dt/du_c = 2 u_c. Floats or arrays."""
    return ((f2 * ux, f2 * uy, f1),
            (S * (2.0 * h2 * ux * ux + f2), S * (2.0 * h2 * ux * uy), S * (2.0 * h1 * ux)),
            (S * (2.0 * h2 * uy * ux), S * (2.0 * h2 * uy * uy + f2), S * (2.0 * h1 * uy)))


@register_jitable
def arc_rotation_du(ux, uy, t, f1, f2, h1, h2, c):
    """d R / d u_c of :func:`arc_rotation` (c = 1: ux, c = 2: uy), a row-major 9-tuple (1/rad);
    h1, h2 the t-derivatives of f1, f2 (:func:`bending_dt`)."""
    dvx = 1.0 if c == 1 else 0.0
    dvy = 1.0 - dvx
    dt = 2.0 * (ux if c == 1 else uy)
    df1, df2 = h1 * dt, h2 * dt
    gx, gy = f2 * ux, f2 * uy
    dgx, dgy = df2 * ux + f2 * dvx, df2 * uy + f2 * dvy
    d01 = -(dgx * uy + gx * dvy)
    d02 = df1 * ux + f1 * dvx
    d12 = df1 * uy + f1 * dvy
    return (-(dgx * ux + gx * dvx), d01, d02, d01, -(dgy * uy + gy * dvy), d12, -d02, -d12, -(df2 * t + f2 * dt))


def bending_arrays(t, high=False):
    """(f1, f2), or with ``high`` (f1, f2, f3, f4), of an array t = theta^2 (rad^2): the series up to
    T_SERIES, the closed forms above, element by element (the scalar :func:`bending_f12`, :func:`bending_f34`)."""
    if np.ndim(t) == 0:  # one value: the scalar functions on a float
        t = float(t)
        f12 = bending_f12(t)
        return f12 + bending_f34(t, *f12) if high else f12
    t = np.asarray(t, dtype=float)
    low = np.minimum(t, T_SERIES)
    f = series12(low) + (series34(low) if high else ())
    big = t > T_SERIES
    if not big.any():
        return f
    tb = np.maximum(t, T_SERIES)
    c = closed12(tb)
    c = c + (closed34(tb, *c) if high else ())
    return tuple(np.where(big, ci, fi) for ci, fi in zip(c, f))


def bending_function(n, t):
    """Bending function f_n = sum_k (-t)^k / (2k + n)! (n = 1..4) of t = theta^2 (rad^2), scalar or array."""
    return np.asarray(bending_arrays(t, high=n > 2)[n - 1])[()]


def _matrix(rows, shape):
    """Array (*shape, n_rows, n_cols) from nested rows of scalars or arrays broadcasting to ``shape``."""
    if not shape:
        return np.array(rows, dtype=float)
    out = np.empty(shape + (len(rows), len(rows[0])))
    for i, row in enumerate(rows):
        for j, value in enumerate(row):
            out[..., i, j] = value
    return out


def segment_transform(S, ux, uy):
    """Tip pose (..., 4, 4) of one segment in its base frame from ``(S, ux, uy)`` (m, rad, rad) (eq. 26).

    ``R = I + f1 [w]x + f2 [w]x^2`` with ``w = (-uy, ux, 0)``, ``p = S (f2 ux, f2 uy, f1)``;
    smooth through the straight case (``u = 0`` gives ``R = I``, ``p = (0, 0, S)``).
    """
    if isinstance(S, float) and isinstance(ux, float) and isinstance(uy, float):  # fast scalar path
        S, ux, uy = float(S), float(ux), float(uy)
        finite, shape = math.isfinite, ()
    else:
        S, ux, uy = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (S, ux, uy)))
        finite, shape = np.isfinite, S.shape
    _require(finite(S) & (S > 0), "S", S, "finite and > 0 m (arc length)")
    _require(finite(ux), "ux", ux, "finite (rad)")
    _require(finite(uy), "uy", uy, "finite (rad)")
    t = ux * ux + uy * uy
    f1, f2 = bending_f12(t) if not shape else bending_arrays(t)
    r = arc_rotation(ux, uy, t, f1, f2)
    p = arc_position(S, ux, uy, f1, f2)
    return _matrix(((r[0], r[1], r[2], p[0]),
                    (r[3], r[4], r[5], p[1]),
                    (r[6], r[7], r[8], p[2]),
                    (0.0, 0.0, 0.0, 1.0)), shape)


def segment_transform_from_lengths(l, d, gamma1=0.0):
    """Tip pose (..., 4, 4) of one segment from its column lengths ``l`` (..., 3) in m (eq. 26)."""
    return segment_transform(*lengths_to_su(l, d, gamma1))


def compose(*transforms):
    """Product ``T_1 @ T_2 @ ... @ T_n`` of homogeneous transforms (each (..., 4, 4), batches broadcast)."""
    if not transforms:
        raise RangeError("compose() got no transforms: pass at least one (..., 4, 4) array")
    checked = (_array(f"transforms[{i}]", T, (4, 4)) for i, T in enumerate(transforms))
    return functools.reduce(np.matmul, checked)


def _segments(lengths_per_segment, d_list, gamma_list):
    """Validated (l, d, gamma1) per segment; ``d_list``/``gamma_list`` may be one value for all segments."""
    n = len(lengths_per_segment)
    if n == 0:
        raise DesignError("lengths_per_segment = [] is not allowed: a chain needs at least one segment")

    def per_segment(name, values):
        a = np.asarray(values, dtype=float)
        if a.shape not in ((), (n,)):
            raise DesignError(f"{name} has shape {a.shape}: it must be a scalar or have one entry per "
                              f"segment, shape ({n},)")
        return np.broadcast_to(a, (n,))

    gammas = 0.0 if gamma_list is None else gamma_list
    return list(zip(lengths_per_segment, per_segment("d_list", d_list), per_segment("gamma_list", gammas)))


def chain_transform(lengths_per_segment, d_list, gamma_list=None, base=None, tool=None):
    """Pose (..., 4, 4) of the tool frame of segments in series: ``base @ T_1 @ ... @ T_n @ tool``.

    ``lengths_per_segment``: sequence of n arrays (..., 3) of column lengths (m), base to tip; each
    segment's base frame is the previous segment's tip frame. ``d_list`` (m) and ``gamma_list``
    (rad, default 0) per segment or one value for all; ``base``/``tool``: optional (..., 4, 4).
    """
    segments = _segments(lengths_per_segment, d_list, gamma_list)
    Ts = [segment_transform_from_lengths(l, d, g) for l, d, g in segments]
    return compose(*([] if base is None else [base]), *Ts, *([] if tool is None else [tool]))


# ----------------------------------------------------------------------------- Jacobians

def pose_jacobian(l, d, gamma1=0.0):
    """Exact Jacobian (..., 6, 3) of a segment's tip pose w.r.t. its column lengths ``l`` (..., 3) (m).

    Rows 0-2: ``dp/dl_j`` (m/m); rows 3-5: base-frame angular velocity ``omega_j`` (rad/m) with
    ``(dR/dl_j) R^T = [omega_j]x``. With ``B = du/dl = -(2/(3d)) (cos gamma_j, sin gamma_j)`` and
    ``dS/dl_j = 1/3``::

        dp/dS = (f2 ux, f2 uy, f1)
        dp/du = S [[f2 + g1 ux^2, g1 ux uy], [g1 ux uy, f2 + g1 uy^2], [s1 ux, s1 uy]]
        omega/du = J_l(w) dw/du = [[-f3 ux uy, f3 ux^2 - 1], [1 - f3 uy^2, f3 ux uy], [-f2 uy, f2 ux]]

    where ``s1 = f1'/theta = f3 - f2``, ``g1 = f2'/theta = 2 f4 - f3`` and ``J_l = I + f2 [w]x + f3 [w]x^2``
    is the left Jacobian of SO(3); all terms are polynomial in ``u`` times f_n(theta^2), so exact
    and smooth through the straight case.
    """
    d, gamma1 = _design(d, gamma1)
    S, ux, uy = lengths_to_su(l, d, gamma1)
    B = -2.0 / (3.0 * d) * _column_directions(gamma1)
    t = ux * ux + uy * uy
    f1, f2, f3, f4 = bending_arrays(t, high=True)
    s1, g1 = f3 - f2, 2.0 * f4 - f3  # 2 df1/dt, 2 df2/dt
    shape = np.shape(S)
    dp_dS = _matrix(((f2 * ux,), (f2 * uy,), (f1,)), shape)
    dp_du = np.asarray(S)[..., None, None] * _matrix(((f2 + g1 * ux * ux, g1 * ux * uy),
                                                      (g1 * ux * uy, f2 + g1 * uy * uy),
                                                      (s1 * ux, s1 * uy)), shape)
    dw_du = _matrix(((-f3 * ux * uy, f3 * ux * ux - 1.0),
                     (1.0 - f3 * uy * uy, f3 * ux * uy),
                     (-f2 * uy, f2 * ux)), shape)
    return np.concatenate([dp_dS / 3.0 + dp_du @ B, dw_du @ B], axis=-2)


def chain_jacobian(lengths_per_segment, d_list, gamma_list=None, base=None, tool=None):
    """Exact Jacobian (..., 6, 3 n) of the chain's tool pose w.r.t. all column lengths (m), base to tip.

    Rows 0-2: velocity of the tool point, rows 3-5: angular velocity, both in the frame ``base`` is
    given in (the chain base frame if ``base`` is None); arguments as :func:`chain_transform`.
    Segment k contributes ``R_k J_v + (R_k J_w) x (p_tool - p_k)`` and ``R_k J_w``, with ``R_k`` the
    orientation of its base frame and ``p_k`` the position of its tip.
    """
    segments = _segments(lengths_per_segment, d_list, gamma_list)
    Ts = [segment_transform_from_lengths(l, d, g) for l, d, g in segments]
    base = np.eye(4) if base is None else _array("base", base, (4, 4))
    frames = list(itertools.accumulate([base, *Ts], np.matmul))  # [k]: base of segment k, [k + 1]: its tip
    p_tool = (frames[-1] if tool is None else frames[-1] @ _array("tool", tool, (4, 4)))[..., :3, 3]
    columns = []
    for k, (l, d, g) in enumerate(segments):
        J, R = pose_jacobian(l, d, g), frames[k][..., :3, :3]
        Jw = R @ J[..., 3:, :]
        r = (p_tool - frames[k + 1][..., :3, 3])[..., :, None]
        columns.append(np.concatenate([R @ J[..., :3, :] + np.cross(Jw, r, axis=-2), Jw], axis=-2))
    return np.concatenate(np.broadcast_arrays(*columns), axis=-1)


# ----------------------------------------------------------------------------- rotations and quaternions

def rotation_to_quaternion(R):
    """Unit quaternion (..., 4), scalar first with ``w >= 0``, of rotation matrices R (..., 3, 3).

    Shepperd's method: of the four candidates ``4 q_k q`` (rows of the symmetric matrix built from
    R), the one with the largest diagonal ``4 q_k^2`` is normalised, so no component is obtained
    from a small square root; accurate to rounding for every rotation.
    """
    R = _array("R", R, (3, 3))
    error = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(axis=(-2, -1))
    _require(error < 1e-6, "max|R R^T - I|", error, "< 1e-6 (R must be a rotation matrix)")
    _require(np.linalg.det(R) > 0, "det(R)", np.linalg.det(R), "+1 (a reflection is not a rotation)")
    r = [[R[..., i, j] for j in range(3)] for i in range(3)]
    tr = r[0][0] + r[1][1] + r[2][2]
    K = _matrix(((1 + tr, r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]),
                 (r[2][1] - r[1][2], 1 + 2 * r[0][0] - tr, r[0][1] + r[1][0], r[0][2] + r[2][0]),
                 (r[0][2] - r[2][0], r[0][1] + r[1][0], 1 + 2 * r[1][1] - tr, r[1][2] + r[2][1]),
                 (r[1][0] - r[0][1], r[0][2] + r[2][0], r[1][2] + r[2][1], 1 + 2 * r[2][2] - tr)), tr.shape)
    k = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(K, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def _quaternion(q, name="q"):
    """Validated unit quaternion (..., 4): finite, non-zero, normalised."""
    q = _array(name, q, (4,))
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    _require(norm > 1e-12, f"|{name}|", norm, "> 0 (a quaternion must be non-zero)")
    return q / norm


def quaternion_to_rotation(q):
    """Rotation matrices (..., 3, 3) of quaternions ``q = (w, x, y, z)`` (..., 4) (normalised first)."""
    w, x, y, z = np.moveaxis(_quaternion(q), -1, 0)
    return _matrix(((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                    (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
                    (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))), w.shape)


def quat_wxyz_to_xyzw(q):
    """Reorder quaternions (..., 4) from scalar-first (w, x, y, z) to scalar-last (x, y, z, w) (ROS/SciPy)."""
    q = _array("q", q, (4,))
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quaternion_conjugate(q):
    """Conjugate (w, -x, -y, -z) of quaternions (..., 4); the inverse rotation for unit quaternions."""
    return _array("q", q, (4,)) * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion_multiply(q1, q2):
    """Hamilton product ``q1 q2`` (..., 4) of scalar-first quaternions: rotation q2 first, then q1."""
    w1, x1, y1, z1 = np.moveaxis(_array("q1", q1, (4,)), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(_array("q2", q2, (4,)), -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def quaternion_angle_error(q1, q2):
    """Angle (rad, in [0, pi]) of the rotation between orientations q1 and q2 (..., 4) (paper eq. 42).

    Equals ``2 arccos(clip(|q1 . q2|, 0, 1))`` for unit quaternions; evaluated as
    ``2 atan2(|vec(q1* q2)|, |q1 . q2|)``, which keeps full precision for small errors, where arccos
    loses half the digits. Insensitive to the sign of either quaternion.
    """
    e = quaternion_multiply(quaternion_conjugate(_quaternion(q1, "q1")), _quaternion(q2, "q2"))
    return 2.0 * np.arctan2(np.linalg.norm(e[..., 1:], axis=-1), np.abs(e[..., 0]))


def to_spatialmath(T):
    """``spatialmath.SE3`` of transforms T (4, 4) or (..., 4, 4) (batch flattened into one SE3 of N poses).

    Needs the optional package ``spatialmath-python`` (imported here, not a dependency of ocm).
    """
    try:
        from spatialmath import SE3
    except ImportError as err:
        raise ImportError("to_spatialmath needs the optional package spatialmath: "
                          "pip install spatialmath-python") from err
    T = _array("T", T, (4, 4))
    return SE3(T, check=False) if T.ndim == 2 else SE3(list(T.reshape(-1, 4, 4)), check=False)
