"""Evaluation metrics of the paper (eqs. 37-43) and step-response times.

Pure numpy functions. SI units: forces in N (moments in N m work the same way,
the result then carries N m), positions in m, angles in rad, times in s.
Percentages are returned as numbers in percent (4.7 means 4.7 %).

Every function validates its inputs and raises :class:`ocm.errors.DataError` for
empty, mis-shaped or non-finite arrays and :class:`ocm.errors.RangeError` for a
scale (``l_max``, ``theta_max``, step size) that is not positive.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ocm.errors import DataError, RangeError

__all__ = [
    "HysteresisError",
    "ForceError",
    "RomSize",
    "StepTimes",
    "hysteresis_error",
    "mean_curve",
    "force_error",
    "rom_size",
    "normalized_position_error",
    "rmse",
    "quaternion_error",
    "normalized_quaternion_error",
    "step_response_times",
]


# --------------------------------------------------------------------------- helpers
def _array(x, name: str, *, min_size: int = 1) -> np.ndarray:
    """``x`` as a finite float array, or a DataError naming the argument."""
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name}: not a numeric array ({exc})") from exc
    if a.size < min_size:
        raise DataError(f"{name}: needs at least {min_size} value(s), got {a.size}")
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[:5].tolist()
        raise DataError(
            f"{name}: {int(bad.sum())} non-finite value(s) (NaN/inf), first at index(es) {idx}"
        )
    return a


def _same_shape(a: np.ndarray, b: np.ndarray, na: str, nb: str) -> None:
    if a.shape != b.shape:
        raise DataError(
            f"{na} has shape {a.shape} but {nb} has shape {b.shape}; they must be "
            "sampled at the same points"
        )


def _points(x, name: str) -> np.ndarray:
    """An (N, k) array of points; a 1-D array is read as N scalar points."""
    a = _array(x, name)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise DataError(f"{name}: expected shape (N, k) (e.g. (N, 3) positions), got {a.shape}")
    return a


def _positive(value, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise RangeError(f"{name} must be a finite positive number, got {value!r}")
    return v


# --------------------------------------------------------------------------- eq. 37
class HysteresisError(NamedTuple):
    """Result of :func:`hysteresis_error`.

    mean_percent
        ``mean(|F+ - F-|) / max(|F|) * 100`` (%), the paper's "average hysteresis error".
    mean_abs
        ``mean(|F+ - F-|)`` in the unit of the inputs (N for forces, N m for moments).
    pointwise_percent
        Signed eq. 37 at every sample, ``(F+ - F-) / max(|F|) * 100`` (%).
    scale
        The normalisation ``max(|F|)`` over *both* curves (unit of the inputs).
    """

    mean_percent: float
    mean_abs: float
    pointwise_percent: np.ndarray
    scale: float


def hysteresis_error(f_loading, f_unloading) -> HysteresisError:
    """Hysteresis error between loading and unloading curves (paper eq. 37).

    ``e_hyst = (F+ - F-) / max(|F|) * 100`` (%), evaluated pointwise on two curves
    sampled at the **same strains** (or bending angles): ``f_loading[i]`` and
    ``f_unloading[i]`` belong to the same abscissa. Interpolate beforehand if the
    measured curves are sampled differently.

    Normalisation: ``max(|F|)`` is the largest absolute value over **both** curves
    together (all samples of ``F+`` and ``F-``), one scalar for the whole pair.
    The reported mean is the mean of the **absolute** pointwise difference,
    ``mean(|F+ - F-|)``, returned both in the unit of the inputs (N; N m for
    moment curves) and divided by that normalisation (%); the signed pointwise
    values are returned too.

    Parameters
    ----------
    f_loading, f_unloading : array_like, same shape, N (or N m)
        Force (moment) on the loading and on the unloading branch.

    Raises
    ------
    DataError
        Shapes differ, empty or non-finite input, or both curves identically zero
        (no scale to normalise by).
    """
    fp = _array(f_loading, "f_loading")
    fm = _array(f_unloading, "f_unloading")
    _same_shape(fp, fm, "f_loading", "f_unloading")
    scale = float(max(np.max(np.abs(fp)), np.max(np.abs(fm))))
    if scale == 0.0:
        raise DataError("hysteresis_error: both curves are identically zero; max|F| = 0")
    diff = fp - fm
    mean_abs = float(np.mean(np.abs(diff)))
    return HysteresisError(
        mean_percent=mean_abs / scale * 100.0,
        mean_abs=mean_abs,
        pointwise_percent=diff / scale * 100.0,
        scale=scale,
    )


# --------------------------------------------------------------------------- eq. 38
def mean_curve(f_loading, f_unloading) -> np.ndarray:
    """Mean of the loading and unloading curves (paper eq. 38): ``(F+ + F-) / 2``.

    Both curves must be sampled at the same strains (same shape). Units are kept
    (N for forces, N m for the moment version ``(M+ + M-)/2``).
    """
    fp = _array(f_loading, "f_loading")
    fm = _array(f_unloading, "f_unloading")
    _same_shape(fp, fm, "f_loading", "f_unloading")
    return 0.5 * (fp + fm)


# --------------------------------------------------------------------------- eq. 39
class ForceError(NamedTuple):
    """Result of :func:`force_error`.

    mean_percent
        Mean of ``|F_model - F_meas| / |F_meas| * 100`` (%) over the points whose
        ``|F_meas|`` reaches the floor; NaN when no point does.
    mean_abs
        Mean of ``|F_model - F_meas|`` over **all** points (N, or N m).
    n_used
        Number of points in the relative mean.
    n_excluded
        Number of points left out of the relative mean (``|F_meas| < floor``).
    floor
        The absolute floor used (N, or N m).
    """

    mean_percent: float
    mean_abs: float
    n_used: int
    n_excluded: int
    floor: float


def force_error(f_model, f_measured, eps_floor: float = 0.05) -> ForceError:
    """Force (or moment) estimation error (paper eq. 39).

    ``e_F = |(F_model - F_meas) / F_meas| * 100`` (%) per point, averaged. Eq. 39
    divides by the measured force, which blows up near zero crossings; points with
    ``|F_meas| < eps_floor * max(|F_meas|)`` are therefore **excluded from the
    relative mean** and counted in ``n_excluded``. The absolute error
    ``mean |F_model - F_meas|`` (N) uses every point. The paper reports both
    (7.4 %, 0.77 N for the axial force).

    Parameters
    ----------
    f_model, f_measured : array_like, same shape, N (or N m)
    eps_floor : float, default 0.05
        The floor as a **fraction** of ``max(|F_meas|)`` (dimensionless, in [0, 1)).
        ``0`` keeps every non-zero point (exact zeros are always excluded).

    Returns
    -------
    ForceError
        ``mean_percent`` is NaN if no point reaches the floor (documented, not an
        exception: e.g. an all-zero measurement).
    """
    fe = _array(f_model, "f_model")
    fm = _array(f_measured, "f_measured")
    _same_shape(fe, fm, "f_model", "f_measured")
    frac = float(eps_floor)
    if not (0.0 <= frac < 1.0):
        raise RangeError(f"eps_floor is a fraction of max|F_measured| in [0, 1), got {eps_floor!r}")
    absm = np.abs(fm)
    floor = frac * float(np.max(absm))
    use = (absm >= floor) & (absm > 0.0)
    err = np.abs(fe - fm)
    n_used = int(use.sum())
    mean_percent = float(np.mean(err[use] / absm[use]) * 100.0) if n_used else float("nan")
    return ForceError(
        mean_percent=mean_percent,
        mean_abs=float(np.mean(err)),
        n_used=n_used,
        n_excluded=int(fm.size - n_used),
        floor=floor,
    )


# --------------------------------------------------------------------------- eq. 40
class RomSize(NamedTuple):
    """Result of :func:`rom_size`: ``l_max`` (m) and the extents ``(dx, dy, dz)`` (m)."""

    l_max: float
    extents: np.ndarray


def rom_size(points) -> RomSize:
    """Size of the range of motion (paper eq. 40).

    ``l_max = sqrt(dx^2 + dy^2 + dz^2)`` with ``d_i = max(x_i) - min(x_i)`` the total
    workspace range along each axis, from an (N, 3) array of tip positions (m).
    """
    p = _array(points, "points")
    if p.ndim != 2 or p.shape[1] != 3:
        raise DataError(f"points: expected shape (N, 3), got {p.shape}")
    extents = p.max(axis=0) - p.min(axis=0)
    return RomSize(l_max=float(np.linalg.norm(extents)), extents=extents)


# --------------------------------------------------------------------------- eq. 41
def normalized_position_error(x_est, x_meas, l_max: float) -> np.ndarray:
    """ROM-normalised position error per point (paper eq. 41).

    ``e_ROM,n = |X - X_hat| / l_max * 100`` (%), with ``|.|`` the Euclidean distance
    over the last axis. ``x_est``, ``x_meas``: (..., 3) positions (m); ``l_max`` (m)
    from :func:`rom_size`. Returns an array of shape (...).
    """
    a = _array(x_est, "x_est")
    b = _array(x_meas, "x_meas")
    _same_shape(a, b, "x_est", "x_meas")
    if a.shape[-1] != 3:
        raise DataError(f"positions: expected shape (..., 3), got {a.shape}")
    lm = _positive(l_max, "l_max")
    return np.linalg.norm(a - b, axis=-1) / lm * 100.0


def rmse(a, b) -> float:
    """Root-mean-square Euclidean distance between point sets (m for positions).

    ``sqrt(mean_i |a_i - b_i|^2)`` for (N, k) arrays (typically (N, 3) positions);
    a 1-D array is read as N scalar samples, giving the ordinary scalar RMSE.
    """
    pa = _points(a, "a")
    pb = _points(b, "b")
    _same_shape(pa, pb, "a", "b")
    return float(np.sqrt(np.mean(np.sum((pa - pb) ** 2, axis=1))))


# --------------------------------------------------------------------------- eqs. 42-43
def _unit_quaternions(q, name: str) -> np.ndarray:
    a = _array(q, name)
    if a.shape[-1] != 4:
        raise DataError(f"{name}: expected quaternions of shape (..., 4) (w, x, y, z), got {a.shape}")
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise DataError(f"{name}: zero quaternion (norm 0) cannot be normalised")
    return a / n


def quaternion_error(q_m, q_e) -> np.ndarray | float:
    """Rotation angle between measured and estimated orientations (paper eq. 42).

    ``e_q = 2 * arccos(|q_m . q_e|)`` (rad), in [0, pi]. Inputs are (..., 4)
    quaternions in scalar-first order ``(w, x, y, z)`` (the dot product itself does
    not depend on the order, as long as both use the same one); they are
    normalised first, and the absolute dot product is clipped to [0, 1] against
    rounding. ``q`` and ``-q`` describe the same rotation and give 0. Broadcasting
    applies; a single pair returns a float.

    Resolution: ``arccos`` near 1 limits the smallest resolvable angle to about
    ``1e-8`` rad in double precision, far below IMU noise.
    """
    a = _unit_quaternions(q_m, "q_m")
    b = _unit_quaternions(q_e, "q_e")
    try:
        dot = np.abs(np.sum(a * b, axis=-1))
    except ValueError as exc:
        raise DataError(f"q_m {a.shape} and q_e {b.shape} do not broadcast") from exc
    e = 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))
    return float(e) if e.ndim == 0 else e


def normalized_quaternion_error(e_q, theta_max: float) -> np.ndarray | float:
    """Quaternion error normalised by the maximum bending angle (paper eq. 43).

    ``e_q,n = e_q / theta_max * 100`` (%); ``e_q`` (rad) from :func:`quaternion_error`,
    ``theta_max`` (rad) > 0 (the paper's prototype: 0.788 rad).
    """
    e = _array(e_q, "e_q")
    tm = _positive(theta_max, "theta_max")
    out = e / tm * 100.0
    return float(out) if out.ndim == 0 else out


# --------------------------------------------------------------------------- step response
class StepTimes(NamedTuple):
    """Result of :func:`step_response_times` (s).

    rise_time
        Time between the first reaching of the lower and (afterwards) of the upper
        ``rise`` fraction of the step. NaN: the response never reaches the upper
        fraction (or never the lower one) within the record.
    settling_time
        Time, measured from ``t[0]`` (the step is taken as applied at ``t[0]``), at
        which the response enters the band for the last time, i.e. after which it
        never leaves ``|y - y_final| <= settle_band * |y_final - y0|`` again.
        ``0`` if it is inside the band over the whole record. NaN: the last sample
        is still outside the band (not settled within the record).
    t_rise_start, t_rise_end
        Absolute times of the two rise crossings (NaN when not reached).
    """

    rise_time: float
    settling_time: float
    t_rise_start: float
    t_rise_end: float


def _first_crossing(t: np.ndarray, p: np.ndarray, level: float, start: int = 0) -> tuple[float, int]:
    """First time at or after index ``start`` where ``p`` reaches ``level`` (linear interp)."""
    idx = np.flatnonzero(p[start:] >= level)
    if idx.size == 0:
        return float("nan"), -1
    i = int(idx[0]) + start
    if i == 0:
        return float(t[0]), 0
    p0, p1 = p[i - 1], p[i]
    w = (level - p0) / (p1 - p0) if p1 != p0 else 1.0
    return float(t[i - 1] + w * (t[i] - t[i - 1])), i


def step_response_times(
    t,
    y,
    y0,
    y_final,
    rise: tuple[float, float] = (0.1, 0.9),
    settle_band: float = 0.05,
) -> StepTimes:
    """Rise and settling times of a step response (scalar or vector signal).

    Parameters
    ----------
    t : array_like (T,), s
        Strictly increasing sample times; the step is applied at ``t[0]``.
    y : array_like (T,) or (T, k)
        The response (any unit, e.g. m for a tip position).
    y0, y_final : scalar or (k,)
        Start value and target of the step (same unit as ``y``).
    rise : (lo, hi), default (0.1, 0.9)
        Fractions of the step defining the rise time, ``0 <= lo < hi <= 1``.
    settle_band : float, default 0.05
        Half-width of the settling band as a fraction of the step size
        ``|y_final - y0|`` (Euclidean norm for vectors).

    Progress measure: for a scalar ``y`` the fraction of the step covered is
    ``p = (y - y0) / (y_final - y0)``; for a vector ``y`` of shape (T, k) it is the
    fraction of the distance covered, ``p = 1 - |y - y_final| / |y_final - y0|``
    (both agree until the response first overshoots). The rise crossings are
    found on ``p`` with linear interpolation between samples, and settling uses
    the distance ``|y - y_final|`` against ``settle_band * |y_final - y0|``, also
    interpolated. See :class:`StepTimes` for the meaning of NaN results.

    Raises
    ------
    DataError
        Bad shapes, fewer than 2 samples, non-finite values, non-increasing ``t``.
    RangeError
        Zero step (``y_final == y0``), or ``rise`` / ``settle_band`` out of range.
    """
    tt = _array(t, "t", min_size=2)
    if tt.ndim != 1:
        raise DataError(f"t: expected shape (T,), got {tt.shape}")
    if np.any(np.diff(tt) <= 0.0):
        raise DataError("t: sample times must be strictly increasing")
    yy = _array(y, "y")
    lo, hi = (float(v) for v in rise)
    if not (0.0 <= lo < hi <= 1.0):
        raise RangeError(f"rise fractions must satisfy 0 <= lo < hi <= 1, got {rise!r}")
    band = float(settle_band)
    if not (0.0 < band < 1.0):
        raise RangeError(f"settle_band is a fraction of the step in (0, 1), got {settle_band!r}")

    if yy.ndim == 1:
        if yy.shape[0] != tt.shape[0]:
            raise DataError(f"y has {yy.shape[0]} samples but t has {tt.shape[0]}")
        a0_arr = _array(y0, "y0")
        af_arr = _array(y_final, "y_final")
        if a0_arr.size != 1 or af_arr.size != 1:
            raise DataError("for a scalar response y of shape (T,), y0 and y_final must be scalars")
        a0, af = float(a0_arr.item()), float(af_arr.item())
        step = af - a0
        if step == 0.0:
            raise RangeError("step_response_times: zero step (y_final == y0)")
        p = (yy - a0) / step
        dist = np.abs(yy - af) / abs(step)
    elif yy.ndim == 2:
        if yy.shape[0] != tt.shape[0]:
            raise DataError(f"y has {yy.shape[0]} samples but t has {tt.shape[0]}")
        k = yy.shape[1]
        v0 = _array(y0, "y0")
        vf = _array(y_final, "y_final")
        if v0.shape not in ((), (k,)) or vf.shape not in ((), (k,)):
            raise DataError(
                f"y0 {v0.shape} and y_final {vf.shape} must be scalars or of shape ({k},)"
            )
        step = float(np.linalg.norm(vf - v0))
        if step == 0.0:
            raise RangeError("step_response_times: zero step (y_final == y0)")
        dist = np.linalg.norm(yy - vf, axis=1) / step
        p = 1.0 - dist
    else:
        raise DataError(f"y: expected shape (T,) or (T, k), got {yy.shape}")

    t_lo, i_lo = _first_crossing(tt, p, lo)
    if i_lo >= 0:
        t_hi, _ = _first_crossing(tt, p, hi, start=i_lo)
    else:
        t_hi = float("nan")
    rise_time = t_hi - t_lo  # NaN propagates

    outside = np.flatnonzero(dist > band)
    if outside.size == 0:
        settling = 0.0
    else:
        j = int(outside[-1])
        if j == tt.size - 1:
            settling = float("nan")
        else:
            d0, d1 = dist[j], dist[j + 1]
            w = (d0 - band) / (d0 - d1) if d0 != d1 else 1.0
            settling = float(tt[j] + w * (tt[j + 1] - tt[j]) - tt[0])
    return StepTimes(
        rise_time=float(rise_time),
        settling_time=settling,
        t_rise_start=float(t_lo),
        t_rise_end=float(t_hi),
    )
