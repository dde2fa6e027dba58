"""Hall-effect length sensor calibration: voltage (V) -> OCM length (m).

Each OCM carries a Hall-effect sensor and a magnet in its chamber; the sensor
voltage is close to linear in the magnet distance (paper, Supplemental
Information B). :func:`fit_hall` fits ``length_m = sum_i c_i * voltage_V**i``
(least squares, optionally robust) to measured pairs and returns a frozen
:class:`HallCalibration` that maps voltage to length and back, and that
round-trips through a TOML-compatible dict.

A calibration is only accepted if the fitted map is strictly monotone over the
calibrated voltage range, so that it is invertible there. It may rise or fall
(a Hall voltage usually falls as the magnet moves away).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.polynomial import Polynomial
from numpy.polynomial import polynomial as P

from ocm.errors import DataError, DesignError, RangeError

__all__ = ["HallCalibration", "fit_hall", "fit_hall_file", "HALL_COLUMNS", "HALL_RANGES", "RANGE_MARGIN",
           "ROBUST_LOSSES"]

#: Columns of a Hall calibration CSV (see :func:`ocm.datafiles.read_table`).
HALL_COLUMNS = {
    "voltage_V": "Hall sensor output voltage",
    "length_m": "reference OCM length (e.g. from the tensile tester)",
}

#: Plausible values of a calibration table (SI): a Hall voltage the board's ADC can read
#: (0..5 V, docs/protocol.md), an OCM column length between 0 and 1 m. A table outside them
#: is in another unit (mV, mm) and is refused, not fitted.
HALL_RANGES = {
    "voltage_V": (0.0, 5.0, "the board's Hall ADC input range"),
    "length_m": (1e-4, 1.0, "a plausible OCM length"),
}

#: Inputs may lie outside the calibrated range by this fraction of its span
#: (extrapolation) before :class:`RangeError` is raised.
RANGE_MARGIN = 0.05

#: Loss functions accepted by ``fit_hall(loss=...)`` (scipy.optimize.least_squares).
ROBUST_LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")

_KIND = "hall_polynomial"
_N_GRID = 1001


def _strictly_monotone(coefficients: np.ndarray, lo: float, hi: float) -> int:
    """+1 / -1 if the polynomial is strictly increasing / decreasing on [lo, hi], else 0."""
    v = np.linspace(lo, hi, _N_GRID)
    d = np.diff(P.polyval(v, coefficients))
    if np.all(d > 0):
        return 1
    if np.all(d < 0):
        return -1
    return 0


@dataclass(frozen=True)
class HallCalibration:
    """A fitted Hall sensor map ``length_m = sum_i coefficients[i] * voltage_V**i``.

    Attributes
    ----------
    coefficients : tuple[float, ...]
        Power-basis coefficients, lowest degree first (``c_i`` in m / V**i).
    degree : int
        Polynomial degree (``len(coefficients) - 1``).
    v_range : tuple[float, float]
        Calibrated voltage range ``(v_min, v_max)`` (V).
    residual_rms_m, residual_max_m : float
        RMS and maximum absolute length residual of the fit over all points (m).
    n_points : int
        Number of calibration points.
    """

    coefficients: tuple[float, ...]
    degree: int
    v_range: tuple[float, float]
    residual_rms_m: float
    residual_max_m: float
    n_points: int

    def __post_init__(self) -> None:
        c = tuple(float(x) for x in self.coefficients)
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "v_range", (float(self.v_range[0]), float(self.v_range[1])))
        if len(c) != int(self.degree) + 1 or self.degree < 1:
            raise DataError(
                f"HallCalibration: degree {self.degree} needs {int(self.degree) + 1} coefficients, "
                f"got {len(c)} (degree must be >= 1)"
            )
        if not all(np.isfinite(c)):
            raise DataError(f"HallCalibration: non-finite coefficient in {c}")
        lo, hi = self.v_range
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise DataError(f"HallCalibration: v_range must be (v_min, v_max) with v_min < v_max, got {self.v_range}")
        if _strictly_monotone(np.asarray(c), lo, hi) == 0:
            raise DataError(
                f"HallCalibration: the map {self._formula()} is not monotone over the calibrated "
                f"range {lo:.4g}..{hi:.4g} V, so lengths could not be read back unambiguously"
            )
        v_lo, v_hi, why = HALL_RANGES["voltage_V"]
        if lo < v_lo or hi > v_hi:
            raise DataError(
                f"HallCalibration: v_range {self.v_range} V lies outside {v_lo:g}..{v_hi:g} V ({why}): "
                f"calibrated on voltages in another unit (mV)?"
            )

    # ------------------------------------------------------------------ helpers
    def _formula(self) -> str:
        return "length_m = " + " + ".join(
            f"{c:.6g}" + ("" if i == 0 else " V" if i == 1 else f" V^{i}") for i, c in enumerate(self.coefficients)
        )

    @property
    def _c(self) -> np.ndarray:
        return np.asarray(self.coefficients)

    @property
    def increasing(self) -> bool:
        """True if the length grows with the voltage."""
        lo, hi = self.v_range
        return _strictly_monotone(self._c, lo, hi) > 0

    @property
    def length_range(self) -> tuple[float, float]:
        """Lengths (m) at the ends of the calibrated voltage range, as (min, max)."""
        a, b = P.polyval(np.asarray(self.v_range), self._c)
        return (float(min(a, b)), float(max(a, b)))

    @staticmethod
    def _check_range(x: np.ndarray, lo: float, hi: float, clamp: bool, what: str, unit: str) -> np.ndarray:
        if not np.all(np.isfinite(x)):
            raise DataError(f"{what}: non-finite value(s) (NaN/inf) among the inputs")
        if clamp:
            return np.clip(x, lo, hi)
        m = RANGE_MARGIN * (hi - lo)
        bad = (x < lo - m) | (x > hi + m)
        if np.any(bad):
            worst = x[bad].flat[0]
            raise RangeError(
                f"{what} {worst:.6g} {unit} is outside the calibrated range {lo:.6g}..{hi:.6g} {unit} "
                f"(+-{RANGE_MARGIN:.0%} margin allowed)",
                remedy=("hall_clamp", "recalibrate or pass clamp=True"))
        return x

    # ------------------------------------------------------------------ maps
    def length(self, voltage, clamp: bool = False):
        """Length (m) for sensor voltage(s) (V); vectorised, a scalar returns a float.

        Voltages may exceed the calibrated range by :data:`RANGE_MARGIN` of its span
        (the polynomial is extrapolated); beyond that :class:`RangeError` is raised,
        unless ``clamp=True``, which clips every voltage to the calibrated range
        (no extrapolation at all).
        """
        v = np.asarray(voltage, dtype=float)
        lo, hi = self.v_range
        v = self._check_range(v, lo, hi, clamp, "voltage", "V")
        out = P.polyval(v, self._c)
        return float(out) if out.ndim == 0 else out

    def voltage(self, length, clamp: bool = False):
        """Sensor voltage (V) that reads as the given length(s) (m); inverse of :meth:`length`.

        Degree 1: closed form ``(L - c0) / c1``. Higher degrees: a vectorised
        bisection on the voltage interval where the map is strictly monotone (the
        calibrated range, extended by the margin where it stays monotone), refined
        to machine precision. Lengths outside the calibrated length range by more
        than :data:`RANGE_MARGIN` of its span raise :class:`RangeError` unless
        ``clamp=True`` (clip to the calibrated length range).
        """
        L = np.asarray(length, dtype=float)
        lmin, lmax = self.length_range
        L = self._check_range(L, lmin, lmax, clamp, "length", "m")
        c = self._c
        if self.degree == 1:
            out = (L - c[0]) / c[1]
        else:
            lo, hi = self.v_range
            m = RANGE_MARGIN * (hi - lo)
            if _strictly_monotone(c, lo - m, hi + m) != 0:
                lo, hi = lo - m, hi + m
            f_lo, f_hi = P.polyval(lo, c), P.polyval(hi, c)
            if not np.all((L - f_lo) * (L - f_hi) <= 0):
                bad = L[(L - f_lo) * (L - f_hi) > 0].flat[0]
                raise RangeError(
                    f"length {bad:.6g} m is not reached by the calibration over {lo:.6g}..{hi:.6g} V"
                )
            a = np.full(L.shape, lo)
            b = np.full(L.shape, hi)
            sign = 1.0 if f_hi > f_lo else -1.0
            for _ in range(80):
                mid = 0.5 * (a + b)
                above = sign * (P.polyval(mid, c) - L) > 0
                b = np.where(above, mid, b)
                a = np.where(above, a, mid)
            out = 0.5 * (a + b)
        return float(out) if np.ndim(out) == 0 else out

    # ------------------------------------------------------------------ storage
    def to_dict(self) -> dict[str, Any]:
        """Plain dict (floats, ints, lists, str) for TOML storage (``tomli_w.dumps``)."""
        return {
            "kind": _KIND,
            "formula": "length_m = sum(coefficients[i] * voltage_V**i)",
            "coefficients": list(self.coefficients),
            "degree": int(self.degree),
            "v_range": list(self.v_range),
            "residual_rms_m": float(self.residual_rms_m),
            "residual_max_m": float(self.residual_max_m),
            "n_points": int(self.n_points),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "HallCalibration":
        """Inverse of :meth:`to_dict`; DataError naming missing or malformed keys."""
        need = ("coefficients", "degree", "v_range", "residual_rms_m", "residual_max_m", "n_points")
        missing = [k for k in need if k not in d]
        if missing:
            raise DataError(f"Hall calibration: missing key(s) {missing}; found {sorted(d)}")
        if d.get("kind", _KIND) != _KIND:
            raise DataError(f"Hall calibration: kind is {d.get('kind')!r}, expected {_KIND!r}")
        try:
            vr = [float(x) for x in d["v_range"]]
            if len(vr) != 2:
                raise ValueError("v_range needs two values")
            return cls(
                coefficients=tuple(float(x) for x in d["coefficients"]),
                degree=int(d["degree"]),
                v_range=(vr[0], vr[1]),
                residual_rms_m=float(d["residual_rms_m"]),
                residual_max_m=float(d["residual_max_m"]),
                n_points=int(d["n_points"]),
            )
        except (TypeError, ValueError) as exc:
            if isinstance(exc, DataError):
                raise
            raise DataError(f"Hall calibration: malformed value ({exc})") from exc


def fit_hall(
    voltage_V,
    length_m,
    degree: int = 1,
    *,
    loss: str = "linear",
    f_scale_m: float | None = None,
) -> HallCalibration:
    """Fit a Hall sensor calibration ``length = poly(voltage)``.

    Parameters
    ----------
    voltage_V : array_like (N,), V
        Sensor voltages.
    length_m : array_like (N,), m
        Reference lengths measured at the same time.
    degree : int, default 1
        Polynomial degree (>= 1); the paper's sensor is linear.
    loss : str, default "linear"
        ``"linear"``: ordinary least squares (``numpy.polynomial.Polynomial.fit``).
        ``"soft_l1"`` (or ``"huber"``, ``"cauchy"``, ``"arctan"``): robust fit with
        ``scipy.optimize.least_squares``, started from the least-squares solution.
    f_scale_m : float, optional
        Residual scale (m) of the robust loss; default ``1.4826 * MAD`` of the
        least-squares residuals (at least 1e-9 m).

    Returns
    -------
    HallCalibration
        Residuals (RMS, max) are over **all** points, outliers included.

    Raises
    ------
    DataError
        Shapes differ, non-finite values, fewer than ``degree + 2`` points (one more
        than needed for the fit, to estimate the residual), fewer than
        ``degree + 1`` distinct voltages, or a fit that is not strictly monotone
        over the calibrated voltage range.
    DesignError
        Bad ``degree`` or ``loss``.
    """
    if isinstance(degree, bool) or int(degree) != degree or degree < 1:
        raise DesignError(f"degree must be an integer >= 1, got {degree!r}")
    degree = int(degree)
    if loss not in ROBUST_LOSSES:
        raise DesignError(f"loss must be one of {ROBUST_LOSSES}, got {loss!r}")
    v = np.asarray(voltage_V, dtype=float)
    L = np.asarray(length_m, dtype=float)
    if v.ndim != 1 or L.ndim != 1 or v.shape != L.shape:
        raise DataError(f"voltage_V {v.shape} and length_m {L.shape} must be 1-D of the same length")
    n = v.size
    if n < degree + 2:
        raise DataError(
            f"fit_hall: {n} point(s) are too few for degree {degree}; need at least {degree + 2} "
            f"(degree + 1 to determine the polynomial, one more to estimate the residual)"
        )
    for name, a in (("voltage_V", v), ("length_m", L)):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DataError(f"fit_hall: non-finite {name} at index(es) {bad[:5].tolist()}")
        lo_ok, hi_ok, why = HALL_RANGES[name]
        bad = np.flatnonzero((a < lo_ok) | (a > hi_ok))
        if bad.size:
            raise DataError(
                f"fit_hall: {bad.size} {name} value(s) outside {lo_ok:g}..{hi_ok:g} ({why}) at index(es) "
                f"{bad[:5].tolist()} (e.g. {a[bad[0]]:g}): another unit (mV, mm)? convert them"
            )
    n_distinct = np.unique(v).size
    if n_distinct < degree + 1:
        raise DataError(
            f"fit_hall: only {n_distinct} distinct voltage(s); degree {degree} needs at least {degree + 1}"
        )
    lo, hi = float(v.min()), float(v.max())

    poly = Polynomial.fit(v, L, degree)  # scaled domain, well conditioned
    if loss != "linear":
        from scipy.optimize import least_squares

        win = poly.window
        dom = poly.domain
        x = (v - dom[0]) / (dom[1] - dom[0]) * (win[1] - win[0]) + win[0]
        r0 = L - poly(v)
        if f_scale_m is None:
            mad = float(np.median(np.abs(r0 - np.median(r0))))
            f_scale = max(1.4826 * mad, 1e-9)
        else:
            f_scale = float(f_scale_m)
            if not np.isfinite(f_scale) or f_scale <= 0:
                raise DesignError(f"f_scale_m must be a positive length in m, got {f_scale_m!r}")
        V = np.vander(x, degree + 1, increasing=True)
        res = least_squares(lambda c: V @ c - L, poly.coef, jac=lambda c: V, loss=loss, f_scale=f_scale, method="trf")
        poly = Polynomial(res.x, domain=dom, window=win)
    coef = poly.convert().coef  # power basis in volts
    coef = np.pad(coef, (0, degree + 1 - coef.size))  # convert() may drop trailing zeros
    resid = L - P.polyval(v, coef)
    if _strictly_monotone(coef, lo, hi) == 0:
        raise DataError(
            f"fit_hall: the degree-{degree} fit is not monotone over the calibrated range "
            f"{lo:.4g}..{hi:.4g} V (length does not rise or fall steadily with voltage); check "
            "the data for swapped columns or outliers, use a lower degree or loss='soft_l1'"
        )
    return HallCalibration(
        coefficients=tuple(float(c) for c in coef),
        degree=degree,
        v_range=(lo, hi),
        residual_rms_m=float(np.sqrt(np.mean(resid**2))),
        residual_max_m=float(np.max(np.abs(resid))),
        n_points=int(n),
    )


def fit_hall_file(path: str | Path, degree: int = 1, **kwargs: Any) -> HallCalibration:
    """Read a ``voltage_V,length_m`` CSV (:func:`ocm.datafiles.read_table`) and :func:`fit_hall` it."""
    from ocm.datafiles import read_table

    t = read_table(path, HALL_COLUMNS, ranges=HALL_RANGES)
    return fit_hall(t["voltage_V"], t["length_m"], degree, **kwargs)
