"""Calibration of k_b, k_h (ocm.calibration.fit) and `ocm fit axial|bending|hall`."""

import tomllib

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.actuator import Actuator
from ocm.calibration.fit import (
    fit_axial,
    fit_bending,
    pair_curves,
    read_axial,
    synthetic_axial,
    synthetic_bending,
    write_csv,
)
from ocm.cli import cli
from ocm.design import PAPER, load_design
from ocm.errors import DataError

TRUE = PAPER.replace(k_b_N_per_m=1500.0, k_h_N=0.13)
DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "src" / "ocm" / "data"


# ------------------------------------------------------------------ acceptance: recovery
def test_axial_fit_recovers_known_coefficients_within_3_percent():
    data = synthetic_axial(TRUE, noise=0.02, hysteresis=0.05, seed=4)
    res = fit_axial(data, PAPER)
    assert res.parameters["k_b_N_per_m"] == pytest.approx(1500.0, rel=0.03)
    assert res.parameters["k_h_N"] == pytest.approx(0.13, rel=0.03)
    lo, hi = res.ci95["k_b_N_per_m"]
    assert lo < 1500.0 < hi and lo < res.parameters["k_b_N_per_m"] < hi
    assert res.hysteresis.mean_percent == pytest.approx(5.0, abs=0.6)  # eq. 37 of the data
    assert res.error_after.mean_percent < res.error_before.mean_percent
    assert res.error_after.mean_percent < 2.0
    assert res.design.k_b_N_per_m == res.parameters["k_b_N_per_m"] and res.design.name == "paper-fit"


def test_bending_fit_recovers_known_coefficients_within_3_percent():
    data = synthetic_bending(TRUE, pressures=(0.0, 20e3), noise=0.02, hysteresis=0.05, seed=5)
    res = fit_bending(data, PAPER)
    assert res.parameters["k_b_N_per_m"] == pytest.approx(1500.0, rel=0.03)
    assert res.parameters["k_h_N"] == pytest.approx(0.13, rel=0.03)
    assert len(res.curves) == 6 and res.unit == "N m"
    assert res.error_after.mean_percent < res.error_before.mean_percent


def test_area_scale_is_recovered():
    act = Actuator(TRUE)
    e = np.tile(np.linspace(-0.6, 1.5, 15), 4)
    P = np.repeat([0.0, 10e3, 20e3, 30e3], 15)
    f0 = act.force(e, 0.0)
    F = f0 + 0.9 * (act.force(e, P) - f0)
    res = fit_axial({"strain": e, "pressure_Pa": P, "force_N": F}, TRUE, fit_area_scale=True)
    assert res.parameters["area_scale"] == pytest.approx(0.9, rel=1e-4)
    assert res.parameters["k_b_N_per_m"] == pytest.approx(1500.0, rel=1e-3)
    assert res.hysteresis is None  # no direction: the data are their own mean curve


# ------------------------------------------------------------------ eqs. 37-39 by hand
def test_pairing_and_eqs_37_38_on_a_hand_computed_case():
    # loading F+ = 10 - 10 eps at eps 0, .1, .2, .3; unloading F- = 9 - 10 eps sampled at other strains
    x = np.array([0.0, 0.1, 0.2, 0.3, 0.3, 0.25, 0.15, 0.05, 0.0])
    y = np.where(np.arange(9) < 4, 10 - 10 * x, 9 - 10 * x)
    loading = np.arange(9) < 4
    (c,) = pair_curves(x, y, {"pressure_Pa": np.full(9, 1e4)}, loading, {"pressure_Pa": 1.0})
    assert c.x.tolist() == [0.0, 0.1, 0.2, 0.3]
    assert c.unloading == pytest.approx([9.0, 8.0, 7.0, 6.0])  # interpolated exactly (linear)
    assert c.mean == pytest.approx([9.5, 8.5, 7.5, 6.5])  # eq. 38
    from ocm.metrics import hysteresis_error

    h = hysteresis_error(c.loading, c.unloading)  # eq. 37: |F+ - F-| = 1, max|F| = 10
    assert h.mean_abs == pytest.approx(1.0) and h.mean_percent == pytest.approx(10.0)


def test_fit_reports_eqs_37_and_39_as_computed_by_hand():
    """Data = exact model of the initial design +- 0.5 N: hysteresis 1 N / max|F|, mean curve
    = the model, so eq. 39 is 0 before and after; with a 10 % stiffer k_h as start the
    before-error is the mean relative model difference, computed here directly."""
    act = Actuator(PAPER)
    e = np.linspace(-0.5, 1.2, 18)
    P = np.full(18, 20e3)
    F = act.force(e, P)
    data = {"strain": np.concatenate([e, e[::-1]]), "pressure_Pa": np.concatenate([P, P]),
            "force_N": np.concatenate([F + 0.5, (F - 0.5)[::-1]]), "loading": np.arange(36) < 18}
    res = fit_axial(data, PAPER)
    scale = max(np.abs(F + 0.5).max(), np.abs(F - 0.5).max())
    assert res.hysteresis.mean_abs == pytest.approx(1.0)
    assert res.hysteresis.mean_percent == pytest.approx(100.0 / scale)
    assert res.error_before.mean_abs == pytest.approx(0.0, abs=1e-9)
    assert res.parameters["k_b_N_per_m"] == pytest.approx(1300.0, rel=1e-6)
    start = PAPER.replace(k_h_N=0.11)
    res = fit_axial(data, start)
    Fs = Actuator(start).force(e, P)
    keep = np.abs(F) >= 0.05 * np.abs(F).max()  # eq. 39 floor (5 % of max|F_meas|)
    assert res.error_before.mean_percent == pytest.approx(np.mean(np.abs((Fs - F) / F)[keep]) * 100)
    assert res.error_before.mean_abs == pytest.approx(np.mean(np.abs(Fs - F)))
    assert res.parameters["k_h_N"] == pytest.approx(0.1, rel=1e-5)


def test_two_column_format_and_toml_round_trip(tmp_path):
    act = Actuator(TRUE)
    e = np.linspace(-0.6, 1.5, 12)
    rows = ["strain,pressure_Pa,force_loading_N,force_unloading_N"]
    for p in (0.0, 15e3, 30e3):
        F = act.force(e, p)
        rows += [f"{a},{p},{f + 0.3},{f - 0.3}" for a, f in zip(e, F)]
    path = tmp_path / "cols.csv"
    path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "fit.toml"
    r = CliRunner().invoke(cli, ["fit", "axial", str(path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    d = load_design(out)
    assert d.k_b_N_per_m == pytest.approx(1500.0, rel=1e-4) and d.k_h_N == pytest.approx(0.13, rel=1e-4)
    fit = tomllib.loads(out.read_text())["fit"]
    assert fit["kind"] == "axial" and fit["n_curves"] == 3 and fit["hysteresis_abs"] == pytest.approx(0.6)
    assert fit["ci95"]["k_h_N"][0] <= fit["parameters"]["k_h_N"] <= fit["ci95"]["k_h_N"][1]


# ------------------------------------------------------------------ CLI on the shipped examples
def test_cli_fit_axial_example_recovers_the_generating_values(tmp_path):
    out = tmp_path / "axial.toml"
    r = CliRunner().invoke(cli, ["fit", "axial", str(DATA / "axial_example.csv"), "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "hysteresis (eq. 37)" in r.output and "force error (eq. 39) before" in r.output
    d = load_design(out)
    assert d.k_b_N_per_m == pytest.approx(1500.0, rel=0.03) and d.k_h_N == pytest.approx(0.13, rel=0.03)


def test_cli_fit_bending_and_hall_examples(tmp_path):
    r = CliRunner().invoke(cli, ["fit", "bending", str(DATA / "bending_example.csv"), "--out", str(tmp_path / "b.toml")])
    assert r.exit_code == 0, r.output
    d = load_design(tmp_path / "b.toml")
    assert d.k_b_N_per_m == pytest.approx(1500.0, rel=0.03) and d.k_h_N == pytest.approx(0.13, rel=0.03)
    r = CliRunner().invoke(cli, ["fit", "hall", str(DATA / "hall_example.csv"), "--out", str(tmp_path / "h.toml")])
    assert r.exit_code == 0, r.output
    assert "residuals: rms" in r.output
    hall = tomllib.loads((tmp_path / "h.toml").read_text())["hall"]
    assert hall["degree"] == 1 and hall["n_points"] == 20


# ------------------------------------------------------------------ bad input
def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "kind,text,message",
    [
        ("axial", "strain,force_N,direction\n0.1,1,loading\n", r"missing required column\(s\) 'pressure_Pa'"),
        ("axial", "strain,pressure_Pa\n0.1,0\n", r"missing the force column: expected 'force_N'"),
        ("axial", "strain,pressure_kPa,force_N\n0.1,10,1\n", r"multiply the values by 1000 .*'pressure_Pa'"),
        ("axial", "strain,pressure_Pa,force_mN\n0.1,0,1\n", r"column 'force_mN' has unit 'mN'.*0\.001"),
        ("axial", "strain,pressure_Pa,force_N\n0.1,0,1\n0.2,nan,2\n0.3,0,\n", r"2 row\(s\) with empty or NaN.*line"),
        ("axial", "strain,pressure_Pa,force_N,direction\n0.1,0,1,up\n", r"unknown direction 'up'"),
        ("axial", "strain,pressure_Pa,force_N,direction\n" + "".join(f"{e},0,{1 - e},loading\n" for e in (0, .1, .2)),
         r"needs at least 2 loading and 2 unloading rows, found 3 loading and 0 unloading"),
        ("axial", "strain,pressure_Pa,force_N\n10,0,1\n11,0,2\n12,0,3\n", r"strain outside the geometric range"),
        ("axial", "strain,pressure_Pa,force_N,force_loading_N\n0,0,1,1\n", r"either 'force_N'.*not both"),
        ("bending", "strain0,phi_deg,moment_Nm\n0,10,0.01\n", r"'phi_deg' has unit 'deg'.*0\.01745"),
        ("bending", "strain0,phi_rad,moment_Nm\n0,1,0.01\n0,2.5,0.02\n0,3,0.03\n", r"phi_max = s/R .*in radians"),
        ("bending", "strain0,phi_rad\n0,1\n", r"missing the moment column"),
    ],
)
def test_bad_csv_gives_a_clear_message(tmp_path, kind, text, message):
    path = _write(tmp_path, f"{kind}.csv", text)
    r = CliRunner().invoke(cli, ["fit", kind, str(path), "--out", str(tmp_path / "o.toml")])
    assert isinstance(r.exception, DataError), r.output
    assert __import__("re").search(message, str(r.exception)), str(r.exception)
    assert not (tmp_path / "o.toml").exists()


def test_cli_reports_errors_in_one_line_with_exit_code_2(tmp_path, capsys, monkeypatch):
    import sys

    from ocm.cli import main

    path = _write(tmp_path, "a.csv", "strain,pressure_Pa\n0.1,0\n")
    monkeypatch.setattr(sys, "argv", ["ocm", "fit", "axial", str(path), "--out", str(tmp_path / "o.toml")])
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "missing the force column" in err


def test_read_axial_and_write_csv_round_trip(tmp_path):
    data = synthetic_axial(TRUE, strains=np.linspace(0, 1, 5), pressures=(0.0, 1e4), seed=0)
    path = tmp_path / "x.csv"
    write_csv(path, data, ["strain", "pressure_Pa", "force_N"], "a comment")
    back = read_axial(path)
    assert np.allclose(back["force_N"], data["force_N"]) and (back["loading"] == data["loading"]).all()
    with pytest.raises(DataError, match="non-finite"):
        fit_axial({"strain": [0.0, 0.1, np.nan], "pressure_Pa": [0, 0, 0], "force_N": [1, 2, 3]}, PAPER)
