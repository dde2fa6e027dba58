"""Rig configuration: the documented example loads, bad values give messages that name
the key, the value and the rule, and a port that cannot be opened says so."""

from __future__ import annotations

import copy
import math
import sys
import tomllib
from pathlib import Path

import pytest

from ocm.cli import main
from ocm.errors import DesignError
from ocm.hardware.rig import RigConfig, SerialRig, load_rig, sens_line_bytes
from ocm.hardware.rig_config import LINK_BUDGET

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rig.toml"


@pytest.fixture()
def example() -> dict:
    return tomllib.loads(EXAMPLE.read_text())


def test_example_rig_loads_with_every_section(example):
    cfg = load_rig(EXAMPLE)
    assert isinstance(cfg, RigConfig)
    assert cfg.n_channels == 3 and len(cfg.imu) == 1
    assert cfg.pressure_limits().max_Pa == 40e3
    assert cfg.pressure_limits().hardware_max_Pa == 0.5e6
    cals = cfg.hall_calibrations()
    assert len(cals) == 3 and cals[0].length(2.0) == pytest.approx(0.325)
    # every key of the example is a real key (the file is the documentation)
    assert set(example) <= set(RigConfig.model_fields)


def test_minimal_config_fills_defaults():
    cfg = load_rig({"board": {"port": "/dev/null"}})
    assert cfg.channels.pressure == [1, 2, 3] and cfg.channels.hall == [1, 2, 3]
    assert cfg.imu == [] and cfg.hall_calibrations() is None
    assert cfg.safety.sensor_timeout_s == 0.25 and cfg.safety.keepalive_s == 0.1


def test_pressure_limit_above_the_regulator_range_is_refused(example):
    example["limits"]["max_Pa"] = 600e3
    with pytest.raises(DesignError) as info:
        load_rig(example)
    msg = str(info.value)
    assert "limits" in msg and "max_Pa = 600000 Pa" in msg and "0..500000 Pa" in msg
    assert "regulator.p_max_Pa" in msg
    # also when the regulator is the smaller one and limits are defaults
    with pytest.raises(DesignError, match="above the regulator range 0..30000 Pa"):
        load_rig({"board": {"port": "x"}, "regulator": {"p_max_Pa": 30e3}})


@pytest.mark.parametrize(
    "patch, words",
    [
        ({"board": {"baud": 0}}, ["board.baud", "greater than 0"]),
        ({"board": {"n_pressure": 10}}, ["board.n_pressure", "9"]),
        ({"board": {"sample_rate_Hz": 1000}}, ["needs baud >=", "baud = 115200"]),
        ({"channels": {"pressure": [1, 1, 2]}}, ["channels", "appears twice"]),
        ({"channels": {"hall": [4]}}, ["channels", "1..3"]),
        ({"limits": {"min_Pa": 50e3}}, ["min_Pa", "below max_Pa"]),
        ({"limits": {"rate_Pa_per_s": -1}}, ["limits.rate_Pa_per_s"]),
        ({"safety": {"keepalive_s": 0.3}}, ["safety.keepalive_s", "0.25"]),
        ({"safety": {"sensor_timeout_s": 0.02}}, ["sensor_timeout_s", "3 sample periods"]),
        ({"regulator": {"monitor_V_hi": 0.5}}, ["monitor_V_hi", "above monitor_V_lo"]),
        ({"board": {"bogus": 1}}, ["board.bogus", "unknown key"]),
    ],
)
def test_bad_values_name_key_and_rule(example, patch, words):
    data = copy.deepcopy(example)
    for table, values in patch.items():
        data[table].update(values)
    with pytest.raises(DesignError) as info:
        load_rig(data)
    for word in words:
        assert word in str(info.value)


def test_imu_and_hall_tables_are_checked(example):
    data = copy.deepcopy(example)
    data["imu"][0]["n_fields"] = 3
    with pytest.raises(DesignError, match="fewer than the 4 orientation fields"):
        load_rig(data)
    data = copy.deepcopy(example)
    data["imu"][0]["mount_wxyz"] = [1.0, 1.0, 0.0, 0.0]
    with pytest.raises(DesignError, match="unit quaternion"):
        load_rig(data)
    data = copy.deepcopy(example)
    data["hall"] = data["hall"][:2]
    with pytest.raises(DesignError, match="2 calibrations for 3 Hall channels"):
        load_rig(data)
    data = copy.deepcopy(example)
    del data["hall"][1]["coefficients"]
    with pytest.raises(DesignError, match="missing key"):
        load_rig(data)


def _without_channels(example: dict, board: dict) -> str:
    """The example as TOML text with ``board`` patched and no [channels] table (its Hall
    calibrations then count against the board's n_hall)."""
    lines = ["[board]", *(f"{k} = {v!r}".replace("'", '"') for k, v in {**example["board"], **board}.items())]
    for cal in example["hall"]:
        lines += ["[[hall]]", *(f"{k} = {v!r}".replace("'", '"') for k, v in cal.items())]
    return "\n".join(lines) + "\n"


def test_a_board_error_is_reported_with_its_keys_not_hidden_by_the_hall_check(example, tmp_path, monkeypatch,
                                                                              capsys):
    """A [board] table that fails its link budget, in a file with Hall calibrations and no
    [channels]: the message is the board's (its keys and the baud it needs), from the
    library and from `ocm run --rig`, with no traceback."""
    path = tmp_path / "rig.toml"
    path.write_text(_without_channels(example, {"baud": 9600, "sample_rate_Hz": 100.0}))
    assert len(tomllib.loads(path.read_text())["hall"]) == 3
    need = math.ceil(sens_line_bytes(3, 3) * 10 * 100.0 / LINK_BUDGET)
    with pytest.raises(DesignError) as info:
        load_rig(path)
    msg = str(info.value)
    assert "board" in msg and "sample_rate_Hz = 100" in msg and f"needs baud >= {need}" in msg
    assert "baud = 9600" in msg and "calibrations" not in msg
    monkeypatch.setattr(sys, "argv", ["ocm", "run", "--rig", str(path), "hold"])
    with pytest.raises(SystemExit) as done:
        main()
    err = capsys.readouterr().err
    assert done.value.code not in (0, None) and f"needs baud >= {need}" in err and "baud = 9600" in err
    assert "Traceback" not in err and "TypeError" not in err
    # the same board with enough baud loads, and its three calibrations count against n_hall = 3
    path.write_text(_without_channels(example, {"baud": 115200}))
    assert len(load_rig(path).hall_calibrations()) == 3


def test_unreadable_file_and_link_budget_helper(tmp_path):
    with pytest.raises(DesignError, match="file not found"):
        load_rig(tmp_path / "missing.toml")
    assert 50 < sens_line_bytes(3, 3) < 80 and sens_line_bytes(9, 9) <= 130


def test_wrong_port_gives_a_clear_message(tmp_path):
    cfg = load_rig({"board": {"port": str(tmp_path / "ttyACM9")}})
    with pytest.raises(DesignError) as info:
        SerialRig(cfg)
    msg = str(info.value)
    assert "board.port" in msg and "ttyACM9" in msg and "cannot open" in msg
    assert "No such file" in msg and "ocm emulate" in msg
