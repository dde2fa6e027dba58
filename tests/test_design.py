"""Design validation and bad input to the actuator model: clear messages naming the key,
the value and what is allowed."""

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.actuator import Actuator
from ocm.cli import cli
from ocm.design import PAPER, design_to_toml, load_design, make_design
from ocm.errors import DesignError, RangeError

GOOD = PAPER.model_dump()


@pytest.mark.parametrize(
    "change, words",
    [
        ({"L_m": -0.03}, ["L_m", "-0.03", "greater than 0"]),
        ({"n": 2}, ["n", "2", "greater than or equal to 3"]),
        ({"theta_d_rad": 0.0}, ["theta_d_rad", "greater than 0"]),
        ({"theta_d_rad": math.pi / 2}, ["theta_d_rad", "less than 1.57"]),
        ({"N": 0}, ["N", "0", "greater than or equal to 1"]),
        ({"l0_m": 0.2}, ["l0_m/N", "0.02", "h_max"]),
        ({"k_b_N_per_m": float("nan")}, ["k_b_N_per_m", "nan", "finite number"]),
        ({"colour": "red"}, ["colour", "unknown key", "allowed keys"]),
        ({"strain_max": 3.0}, ["strain_max", "eps*"]),
        ({"N": "ten"}, ["N", "ten", "integer"]),
    ],
)
def test_bad_designs_are_refused_with_a_clear_message(change, words):
    with pytest.raises(DesignError) as exc:
        make_design({**GOOD, **change})
    for w in words:
        assert w in str(exc.value)


@pytest.fixture(scope="module")
def act():
    return Actuator(PAPER)


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda a: a.force(2.5, 0.0), ["strain 2.5", "geometric range", "2.1066]"]),
        (lambda a: a.force(-1.0, 0.0), ["strain -1", "(-1"]),
        (lambda a: a.force(np.nan, 0.0), ["strain", "NaN"]),
        (lambda a: a.force(0.0, -2e5), ["pressure", "vacuum"]),
        (lambda a: a.force(0.0, np.inf), ["pressure", "finite"]),
        (lambda a: a.bend(2.0, a.design.l0_m), ["bending angle 2", "[0, 1.88", "delta_l", "h/2"]),
        (lambda a: a.bend(-0.1, a.design.l0_m), ["bending angle -0.1"]),
        (lambda a: a.check_strain(0.7, limit="operating"), ["0.7", "operating range", "[-0.6, 0.6]"]),
    ],
)
def test_bad_model_input_is_refused(act, call, words):
    with pytest.raises(RangeError) as exc:
        call(act)
    for w in words:
        assert w in str(exc.value)


def test_unknown_inner_mode(act):
    with pytest.raises(RangeError, match="relaxed"):
        Actuator(PAPER, inner="magic")


def test_design_toml_round_trip_and_file_errors(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text(design_to_toml(PAPER.replace(name="copy", k_h_N=0.2)))
    d = load_design(path)
    assert d.k_h_N == 0.2 and d.digest != PAPER.digest
    assert load_design(None) is PAPER and load_design("paper") is PAPER
    with pytest.raises(DesignError, match="neither a built-in"):
        load_design(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("[design\nL_m = 1")
    with pytest.raises(DesignError, match="not valid TOML"):
        load_design(tmp_path / "bad.toml")
    (tmp_path / "empty.toml").write_text("[robot]\nd_m = 1\n")
    with pytest.raises(DesignError, match=r"missing table \[design\]"):
        load_design(tmp_path / "empty.toml")


def test_cli_info_json_and_error_exit(tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["actuator", "info", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    for key in ("h_max_m", "eps_star", "flat_foldable", "rest_volume_m3", "effective_area_m2", "blocked_force_N",
                "n_nodes", "n_bars", "n_hinges"):
        assert key in data
    assert data["h_max_m"] == pytest.approx(0.030 * math.tan(math.pi / 8))
    assert (data["n_nodes"], data["n_bars"], data["n_hinges"]) == (16, 40, 32)
    assert set(data["blocked_force_N"]) == {"10000", "20000", "30000"}
    assert 10 <= data["blocked_force_N"]["30000"] <= 40
    bad = tmp_path / "bad.toml"
    bad.write_text(design_to_toml(PAPER).replace("n = 4", "n = 2"))
    res = runner.invoke(cli, ["actuator", "info", "--design", str(bad)])
    assert res.exit_code != 0
    assert "n" in str(res.exception)


def test_cli_curves_write_the_paper_figures(tmp_path):
    res = CliRunner().invoke(cli, ["actuator", "curves", "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    rows = np.genfromtxt(tmp_path / "axial.csv", delimiter=",", names=True)
    assert rows.dtype.names == ("pressure_Pa", "strain", "force_N")
    assert len(np.unique(rows["pressure_Pa"])) == 16 and rows["pressure_Pa"].max() == 30000
    assert rows["strain"].min() == pytest.approx(-0.6) and rows["strain"].max() == pytest.approx(0.6)
    at_rest = rows[(rows["pressure_Pa"] == 0) & (np.abs(rows["strain"]) < 1e-9)]
    assert abs(at_rest["force_N"][0]) < 1e-9
    bend = np.genfromtxt(tmp_path / "bending.csv", delimiter=",", names=True)
    assert bend.dtype.names == ("strain0", "phi_rad", "moment_Nm")
    assert len(np.unique(bend["strain0"])) == 16
    for name in ("axial", "bending", "volume", "backbone"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000


def test_cli_show(tmp_path):
    out = tmp_path / "c.png"
    res = CliRunner().invoke(cli, ["actuator", "show", "--strain", "0.3", "--bend", "0.8", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.stat().st_size > 10_000
