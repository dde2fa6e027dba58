"""Bad input is refused with a message naming what is wrong, before anything runs: sensor
tables in the wrong unit, numbers that are not plain ASCII, configs with bools or strings
for numbers, unreadable TOML, CLI values beyond the rig limits or the link's capacity;
and what a run writes is valid JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.errors import DataError, DesignError
from test_rig_faults import FakePort, fake_port  # noqa: F401  (fake_port: a fixture)

# --------------------------------------------------------------------------- sensor tables


def test_hall_table_with_rows_in_mv_is_refused_with_their_lines(tmp_path):
    """Half the voltage_V column in mV (the audit's case): refused, naming the lines."""
    from ocm.calibration.hall import fit_hall_file

    v = np.linspace(1.0, 4.0, 10)
    L = 0.06 - 0.01 * v
    cells = [f"{x * 1000 if i >= 5 else x:.4f},{y:.6f}" for i, (x, y) in enumerate(zip(v, L))]
    path = tmp_path / "hall.csv"
    path.write_text("voltage_V,length_m\n" + "\n".join(cells) + "\n")
    with pytest.raises(DataError) as info:
        fit_hall_file(path)
    text = str(info.value)
    assert "voltage_V" in text and "5 value(s) outside 0..5 V" in text
    assert "line(s) 7, 8, 9, 10, 11" in text and "line 7: 2666" in text


def test_hall_fit_refuses_lengths_in_mm():
    from ocm.calibration.hall import fit_hall

    with pytest.raises(DataError, match="length_m value"):
        fit_hall([1.0, 2.0, 3.0], [60.0, 50.0, 40.0])


def test_rig_hall_calibration_with_a_millivolt_range_is_refused():
    """A [[hall]] table fitted on mV (v_range 1000..4000) would widen the sensor-fault window."""
    from ocm.hardware.rig import load_rig

    hall = {"coefficients": [0.07, -1e-5], "degree": 1, "v_range": [1000.0, 4000.0], "residual_rms_m": 1e-4,
            "residual_max_m": 2e-4, "n_points": 10}
    with pytest.raises(DesignError, match=r"hall = .*\[1\]: HallCalibration: v_range .* outside 0..5 V"):
        load_rig({"board": {"port": "x", "n_hall": 1}, "channels": {"hall": [1]}, "hall": [hall]})


@pytest.mark.parametrize("cell", ["1_000", "\uff11\uff12", "1\u0662", "\u0661.5"])
def test_csv_numbers_must_be_ascii_without_separators(tmp_path, cell):
    """float() reads '1_000', full-width and Arabic-Indic digits; the table format does not."""
    from ocm.datafiles import read_table

    path = tmp_path / "t.csv"
    path.write_text(f"force_N\n1.5\n{cell}\n", encoding="utf-8")
    with pytest.raises(DataError, match=r"line 3, column 'force_N'.*not a number.*ASCII"):
        read_table(path, {"force_N": ""})


def test_csv_plain_numbers_still_read(tmp_path):
    from ocm.datafiles import read_table

    path = tmp_path / "t.csv"
    path.write_text("force_N\n1\n-2.5\n+.5\n3e-2\n4.E+1\n")
    np.testing.assert_array_equal(read_table(path, {"force_N": ""})["force_N"], [1, -2.5, 0.5, 0.03, 40.0])


# --------------------------------------------------------------------------- configs


DESIGN = "[design]\nL_m = 0.03\ntheta_d_rad = 0.6\nN = {N}\nl0_m = 0.02\nk_b_N_per_m = 3000.0\nk_h_N = 0.01\n"


@pytest.mark.parametrize("value", ["true", '"10"', "10.0"])
def test_design_integer_key_is_strict(tmp_path, value):
    from ocm.design import load_design

    path = tmp_path / "d.toml"
    path.write_text(DESIGN.format(N=value))
    with pytest.raises(DesignError, match=r"N = .*valid integer"):
        load_design(path)


def test_design_with_a_plain_integer_loads(tmp_path):
    from ocm.design import load_design

    path = tmp_path / "d.toml"
    path.write_text(DESIGN.format(N=10))
    assert load_design(path).N == 10


@pytest.mark.parametrize("limits", [{"max_Pa": True}, {"max_Pa": "40000"}, {"rate_Pa_per_s": False}])
def test_rig_numbers_are_strict(limits):
    from ocm.hardware.rig import load_rig

    with pytest.raises(DesignError, match=r"limits\.\w+ = .*valid number"):
        load_rig({"board": {"port": "x"}, "limits": limits})


def test_rig_quaternions_from_toml_arrays_stay_strict():
    from ocm.hardware.rig import load_rig

    cfg = load_rig({"board": {"port": "x"}, "imu": [{"port": "y", "mount_wxyz": [1, 0, 0, 0]}]})
    assert cfg.imu[0].mount_wxyz == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(DesignError, match="mount_wxyz"):
        load_rig({"board": {"port": "x"}, "imu": [{"port": "y", "mount_wxyz": [True, 0, 0, 0]}]})


def _cli(args):
    from ocm.cli import cli

    return CliRunner().invoke(cli, args, catch_exceptions=True)


def test_toml_with_invalid_utf8_and_a_directory_give_clean_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'[design]\nname = "\xff\xfe"\n')
    res = _cli(["actuator", "info", "--design", str(bad)])
    assert isinstance(res.exception, DesignError) and "not UTF-8 text (byte 0xff at offset 17)" in str(res.exception)
    res = _cli(["actuator", "info", "--design", str(tmp_path)])
    assert isinstance(res.exception, DesignError) and "is a directory" in str(res.exception)


# --------------------------------------------------------------------------- ocm run before it runs


def _rig_file(tmp_path, port="/nonexistent/port"):
    path = tmp_path / "rig.toml"
    path.write_text(f'[board]\nport = "{port}"\n[limits]\nmax_Pa = 40000.0\n[safety]\nsensor_timeout_s = 5.0\n')
    return path


@pytest.mark.parametrize("args, words", [
    (["--duration", "inf"], "--duration inf"),
    (["--duration", "nan"], "--duration nan"),
    (["--pressure", "nan"], "--pressure nan: outside the rig limits 0..40000 Pa"),
    (["--pressure", "inf"], "--pressure inf"),
    (["--pressure", "1e9"], "--pressure 1e+09"),
    (["--pressure", "-5e3"], "--pressure -5000"),
    (["--rate-hz", "100000"], "--rate-hz 100000: must be > 0 and at most 161 Hz"),
    (["--rate-hz", "162"], "at most 161 Hz"),
    (["--rate-hz", "nan"], "--rate-hz nan"),
])
def test_run_refuses_values_beyond_the_rig_before_opening_it(tmp_path, args, words):
    """Refused before the port is opened (the port does not exist: opening it would be the error)."""
    res = _cli(["run", "--rig", str(_rig_file(tmp_path)), "hold", "--out", str(tmp_path / "out"), *args])
    assert isinstance(res.exception, DesignError), res.output
    assert words in str(res.exception)


def test_command_rate_limit_counts_set_ack_and_sens_bytes():
    """115200 baud, 8N1, 70 % of the link: SET (32 bytes) 252 Hz down; SENS (58 bytes) at
    100 Hz plus one ACK (14 bytes) per SET up: (8064 - 5800) / 14 = 161.7 Hz."""
    from ocm.hardware.protocol import encode_ack, encode_sensor_sample, encode_set_pressures
    from ocm.hardware.rig import command_rate_limit_Hz, load_rig

    set_b = len(encode_set_pressures(65535, [10.0] * 3))
    ack_b = len(encode_ack(65535))
    sens_b = len(encode_sensor_sample(999_999.999999, 65535, [5.0] * 3, [5.0] * 3))
    assert (set_b, ack_b, sens_b) == (32, 14, 58)
    budget = 0.7 * 115200 / 10
    board = load_rig({"board": {"port": "x"}}).board
    assert command_rate_limit_Hz(board) == pytest.approx(min(budget / set_b, (budget - 100 * sens_b) / ack_b))
    assert command_rate_limit_Hz(board) == pytest.approx(161.714, abs=1e-3)


def test_run_summary_is_valid_json_and_clamping_is_reported(fake_port, tmp_path, monkeypatch):  # noqa: F811
    """A one-step hold (rate undefined: NaN before) writes valid JSON with null; commands the
    rate limit changed are reported with the values commanded and sent."""
    from ocm.cli import hardware

    monkeypatch.setattr(FakePort, "stream", True)
    monkeypatch.setattr(hardware, "FAST_EXIT_ON_FAULT", False)
    out = tmp_path / "out"
    res = _cli(["run", "--rig", str(_rig_file(tmp_path, "fake")), "hold", "--out", str(out),
                "--duration", "0.01", "--rate-hz", "100", "--pressure", "20000"])
    assert res.exit_code == 0, (res.output, res.exception)
    summary = json.loads((out / "run_summary.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert summary["result"]["steps"] == 1 and summary["result"]["rate_Hz"] is None
    assert "command(s) changed by the rig limits" in res.output and "commanded [20000, 20000, 20000] Pa" in res.output
    assert not math.isnan(summary["result"]["period_p50_s"])
