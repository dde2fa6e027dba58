"""Hall-effect length sensor calibration (voltage V -> length m)."""

import tomllib
from importlib import resources

import numpy as np
import pytest
import tomli_w

from ocm.calibration.hall import HallCalibration, fit_hall, fit_hall_file
from ocm.errors import DataError, DesignError, RangeError

# the example sensor: 64 mm at 1 V down to 16 mm at 4 V, i.e. L = 0.080 m - 0.016 m/V * V
C0, C1 = 0.080, -0.016


def test_exact_recovery_noise_free():
    v = np.linspace(1.0, 4.0, 10)
    cal = fit_hall(v, C0 + C1 * v)
    np.testing.assert_allclose(cal.coefficients, [C0, C1], rtol=1e-12, atol=1e-14)
    assert cal.degree == 1 and cal.n_points == 10
    assert cal.v_range == (1.0, 4.0)
    assert cal.residual_rms_m < 1e-14 and cal.residual_max_m < 1e-14
    assert cal.length(2.5) == pytest.approx(C0 + C1 * 2.5, rel=1e-12)
    assert isinstance(cal.length(2.5), float)
    np.testing.assert_allclose(cal.length([1.0, 4.0]), [0.064, 0.016], rtol=1e-12)


def test_exact_recovery_quadratic():
    v = np.linspace(1.0, 4.0, 12)
    c = [0.090, -0.022, 0.0012]  # derivative -0.022 + 0.0024 v < 0 on [1, 4]: monotone
    cal = fit_hall(v, c[0] + c[1] * v + c[2] * v**2, degree=2)
    np.testing.assert_allclose(cal.coefficients, c, rtol=1e-9, atol=1e-13)


def test_residuals_match_noise_level():
    rng = np.random.default_rng(7)
    sigma = 0.2e-3  # 0.2 mm
    v = np.linspace(1.0, 4.0, 400)
    L = C0 + C1 * v + rng.normal(0.0, sigma, v.size)
    cal = fit_hall(v, L)
    # RMS of least-squares residuals ~ sigma * sqrt((n - 2)/n); a 10 % band is ~ 3.5 sigma of its spread
    assert cal.residual_rms_m == pytest.approx(sigma, rel=0.1)
    assert 2.0 * sigma < cal.residual_max_m < 5.0 * sigma
    assert cal.coefficients[1] == pytest.approx(C1, rel=0.01)


def test_robust_fit_ignores_outliers():
    rng = np.random.default_rng(3)
    v = np.linspace(1.0, 4.0, 40)
    L = C0 + C1 * v + rng.normal(0.0, 0.1e-3, v.size)
    L[[5, 20, 33]] += 0.01  # three 10 mm outliers
    plain = fit_hall(v, L)
    robust = fit_hall(v, L, loss="soft_l1")
    grid = np.linspace(1.0, 4.0, 50)
    truth = C0 + C1 * grid
    dev_plain = np.max(np.abs(plain.length(grid) - truth))  # ~ 3 * 10 mm / 40 = 0.75 mm
    dev_robust = np.max(np.abs(robust.length(grid) - truth))
    assert dev_plain > 0.5e-3
    assert dev_robust < 0.1e-3
    # residuals are reported over all points, outliers included
    assert robust.residual_max_m > 0.009


def test_inverse_round_trip():
    v = np.linspace(1.0, 4.0, 10)
    lin = fit_hall(v, C0 + C1 * v)
    quad = fit_hall(v, 0.090 - 0.022 * v + 0.0012 * v**2, degree=2)
    volts = np.linspace(1.0, 4.0, 31)
    for cal in (lin, quad):
        np.testing.assert_allclose(cal.voltage(cal.length(volts)), volts, rtol=0, atol=1e-10)
        lengths = np.linspace(*cal.length_range, 17)
        np.testing.assert_allclose(cal.length(cal.voltage(lengths)), lengths, rtol=0, atol=1e-12)
        assert isinstance(cal.voltage(0.04), float)
    assert lin.voltage(0.048) == pytest.approx(2.0)
    assert lin.increasing is False


def test_out_of_range_voltage():
    v = np.linspace(1.0, 4.0, 10)
    cal = fit_hall(v, C0 + C1 * v)
    # a margin of 5 % of the 3 V span (0.15 V) is extrapolated
    assert cal.length(4.1) == pytest.approx(C0 + C1 * 4.1)
    with pytest.raises(RangeError, match=r"voltage 4\.5 V is outside the calibrated range 1\.\.4 V"):
        cal.length([2.0, 4.5])
    with pytest.raises(RangeError, match="clamp=True"):
        cal.length(0.5)
    # clamp: clipped to the calibrated range, no extrapolation
    np.testing.assert_allclose(cal.length([0.5, 4.5], clamp=True), [0.064, 0.016])
    with pytest.raises(RangeError, match="length"):
        cal.voltage(0.1)
    assert cal.voltage(0.1, clamp=True) == pytest.approx(1.0)
    with pytest.raises(DataError, match="non-finite"):
        cal.length(np.nan)


def test_non_monotone_data_refused():
    v = np.linspace(1.0, 4.0, 12)
    L = 0.02 + 0.01 * (v - 2.5) ** 2  # a parabola with its vertex in the middle of the range
    with pytest.raises(DataError, match="not monotone over the calibrated range"):
        fit_hall(v, L, degree=2)
    # a degree-1 fit of a flat response has no slope to invert
    with pytest.raises(DataError, match="not monotone"):
        fit_hall(v, np.full_like(v, 0.03))


def test_too_few_points_refused():
    with pytest.raises(DataError, match="need at least 3"):
        fit_hall([1.0, 2.0], [0.06, 0.05])
    with pytest.raises(DataError, match=r"3 point\(s\) are too few for degree 2; need at least 4"):
        fit_hall([1.0, 2.0, 3.0], [0.06, 0.05, 0.045], degree=2)
    with pytest.raises(DataError, match="distinct voltage"):
        fit_hall([1.0, 1.0, 1.0], [0.06, 0.05, 0.04])


def test_bad_options_and_shapes():
    v = np.linspace(1.0, 4.0, 5)
    with pytest.raises(DesignError, match="degree"):
        fit_hall(v, C0 + C1 * v, degree=0)
    with pytest.raises(DesignError, match="loss"):
        fit_hall(v, C0 + C1 * v, loss="l2")
    with pytest.raises(DataError, match="same length"):
        fit_hall(v, v[:-1])
    with pytest.raises(DataError, match="non-finite"):
        fit_hall(np.append(v, np.nan), np.append(v, 1.0))


def test_dict_and_toml_round_trip():
    v = np.linspace(1.0, 4.0, 10)
    cal = fit_hall(v, 0.090 - 0.022 * v + 0.0012 * v**2, degree=2)
    text = tomli_w.dumps({"hall": cal.to_dict()})
    back = HallCalibration.from_dict(tomllib.loads(text)["hall"])
    assert back == cal
    d = cal.to_dict()
    del d["v_range"]
    with pytest.raises(DataError, match="v_range"):
        HallCalibration.from_dict(d)
    d = cal.to_dict()
    d["coefficients"] = [0.02, 0.0, 0.01]  # 0.02 + 0.01 V^2 ... monotone on [1, 4]: accepted
    HallCalibration.from_dict(d)
    d["v_range"] = [-1.0, 1.0]  # vertex at 0 inside the range: refused
    with pytest.raises(DataError, match="not monotone"):
        HallCalibration.from_dict(d)


def test_shipped_example():
    # src/ocm/data/hall_example.csv: 20 rows, voltages linspace(1.0, 4.0, 20), lengths
    # 0.080 - 0.016 * V m plus Gaussian noise of 0.2 mm (numpy default_rng(20240501)),
    # i.e. 64 mm at 1 V down to 16 mm at 4 V.
    path = resources.files("ocm") / "data" / "hall_example.csv"
    cal = fit_hall_file(path)
    assert cal.n_points == 20
    assert cal.v_range == (1.0, 4.0)
    assert cal.coefficients[1] == pytest.approx(C1, rel=0.02)
    assert cal.coefficients[0] == pytest.approx(C0, rel=0.02)
    assert 0.05e-3 < cal.residual_rms_m < 0.4e-3
