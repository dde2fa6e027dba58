"""`ocm robot workspace|fk|ik` (with the stand-in LUT)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from click.testing import CliRunner

import ocm.lut
from ocm.cli import cli
from robot_oracle import coarse_lut


@pytest.fixture(autouse=True)
def _coarse_lut(monkeypatch):
    monkeypatch.setattr(ocm.lut, "default_lut", coarse_lut)  # the LUT `ocm robot` passes to Robot


def _run(*args):
    res = CliRunner().invoke(cli, list(args), catch_exceptions=True)
    return res


def test_fk_ik_json_round_trip():
    res = _run("robot", "fk", "--pressures", "2000,0,1000", "--payload", "0.1", "--json")
    assert res.exit_code == 0, res.output
    fk = json.loads(res.output)
    assert set(fk) >= {"position_world_m", "quaternion_world_wxyz", "quaternion_base_wxyz", "pressures_Pa",
                       "lengths_m"}
    assert fk["pressures_Pa"] == [2000.0, 0.0, 1000.0] and len(fk["lengths_m"][0]) == 3
    target = ",".join(repr(v) for v in fk["position_world_m"])
    res = _run("robot", "ik", "--target", target, "--payload", "0.1", "--json")
    assert res.exit_code == 0, res.output
    ik = json.loads(res.output)
    assert np.allclose(ik["pressures_Pa"], [2000.0, 0.0, 1000.0], atol=1e-3)
    assert np.allclose(ik["position_world_m"], fk["position_world_m"], atol=1e-12)
    assert ik["clamped"] is False


def test_fk_bad_pressure_and_ik_unreachable_messages():
    res = _run("robot", "fk", "--pressures", "2000,0,90000")
    assert res.exit_code != 0 and "regulator range" in str(res.exception)
    res = _run("robot", "ik", "--target", "0.2,0,-0.2")
    assert res.exit_code != 0 and "nearest reachable point" in str(res.exception)
    res = _run("robot", "fk", "--pressures", "1,2")
    assert res.exit_code != 0 and "expected 3" in res.output
    res = _run("robot", "fk")
    assert res.exit_code != 0 and "--pressures-file" in res.output
    res = _run("robot", "ik", "--targets", "missing.csv")
    assert res.exit_code != 0 and "--out" in res.output


def test_fk_theta_agrees_with_its_quaternion():
    """theta of the JSON (per segment, its own base frame) is 2 acos|w| of the tip quaternion in the
    robot's base frame; the world quaternion is that rotation after the base's (hanging: pi about x)."""
    for P in ("2000,0,1000", "0,3000,500", "0,0,0"):
        fk = json.loads(_run("robot", "fk", "--pressures", P, "--json").output)
        qb = np.array(fk["quaternion_base_wxyz"])
        assert 2 * np.arccos(min(abs(qb[0]), 1.0)) == pytest.approx(fk["theta_rad"][0], abs=1e-7)
        assert fk["tilt_base_rad"] == pytest.approx(fk["theta_rad"][0], abs=1e-7)
        qw = np.array(fk["quaternion_world_wxyz"])  # (0, 1, 0, 0) qb
        assert np.allclose(qw, [-qb[1], qb[0], -qb[3], qb[2]], atol=1e-12) or \
            np.allclose(qw, [qb[1], -qb[0], qb[3], -qb[2]], atol=1e-12)


def test_help_states_units():
    for cmd in ("fk", "ik", "workspace"):
        text = _run("robot", cmd, "--help").output
        assert "Pa" in text or " m" in text
    assert "kg" in _run("robot", "fk", "--help").output


def test_workspace_files(tmp_path):
    out = tmp_path / "ws"
    res = _run("robot", "workspace", "--out", str(out), "--max-pressure", "6000", "--step", "2000")
    assert res.exit_code == 0, res.output
    rows = list(csv.reader((out / "workspace.csv").open()))
    assert rows[0] == ["p1_Pa", "p2_Pa", "p3_Pa", "x_world_m", "y_world_m", "z_world_m", "qw_world", "qx_world",
                       "qy_world", "qz_world", "tilt_base_rad", "saturated"]
    assert len(rows) == 1 + 4 ** 3
    data = np.array(rows[1:], dtype=float)
    assert np.allclose(np.linalg.norm(data[:, 6:10], axis=1), 1.0)
    # the tilt column is the rotation from the hanging base (quaternion (0, 1, 0, 0) in the world)
    q_base_tip = np.stack([data[:, 7], -data[:, 6], data[:, 9], -data[:, 8]], -1)  # q_base^-1 q, w first
    assert np.allclose(data[:, 10], 2 * np.arccos(np.clip(np.abs(q_base_tip[:, 0]), 0, 1)), atol=1e-7)
    rom = json.loads((out / "rom.json").read_text())
    ext = data[:, 3:6].max(0) - data[:, 3:6].min(0)
    assert np.allclose(rom["extent_m"], ext, atol=1e-8)
    assert rom["l_max_m"] == pytest.approx(np.linalg.norm(ext), rel=1e-6)
    assert 0.1 < rom["theta_max_rad"] < 1.5
    assert (out / "workspace.png").stat().st_size > 1000


@pytest.mark.parametrize(("p_max", "step", "levels"), [(30e3, 16e3, [0, 16e3]), (30e3, 40e3, [0]),
                                                      (30e3, 2e3, list(range(0, 30001, 2000))),
                                                      (0.3, 0.1, [0, 0.1, 0.2, 0.3])])
def test_workspace_levels_stop_at_the_highest_pressure(p_max, step, levels):
    """The levels never pass --max-pressure (0, 16 and 32 kPa for 30 kPa in 16 kPa steps was a
    bug), and reach it where the steps do, to rounding (0.1 + 0.2 != 0.3)."""
    from ocm.robot.workspace import pressure_grid, pressure_levels

    got = pressure_levels(0.0, p_max, step)
    assert np.allclose(got, levels, rtol=0, atol=1e-12) and got.max() <= p_max + 1e-12
    assert np.array_equal(np.unique(pressure_grid(2, 0.0, p_max, step)[:, :3]), got)


def test_the_systems_write_where_the_report_reads():
    """`ocm experiment max-load` and `pick-place` write, by default, into the folder `ocm experiment NAME`
    writes and `ocm report` reads."""
    ctx = cli.make_context("ocm", ["experiment", "--help"], resilient_parsing=True)
    group = cli.get_command(ctx, "experiment")
    defaults = {name: {p.name: p.default for p in group.get_command(ctx, name).params}["out"]
                for name in ("points", "max-load", "pick-place")}
    report = {p.name: p.default for p in cli.get_command(ctx, "report").params}["out"]
    assert set(map(str, defaults.values())) == {str(report)} == {"out/experiments"}, (defaults, report)


def test_ik_interprets_one_segment_and_compiles_several(monkeypatch):
    """One segment's IK is closed form: one target runs the kernels' Python source (no numba start-up).
    With several segments a missed descent restarts from a grid of 5**(3K) pressures, which takes
    minutes in Python: compiled, and the answer is the same round trip."""
    import ocm.cli.robot as robot_cli

    entered = []

    class Spy:  # stands in for compiling.interpret: records that a command entered it
        def __enter__(self):
            entered.append(True)

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr(robot_cli, "interpret", Spy)
    for name, P in (("paper", [2000.0, 0.0, 1000.0]), ("two_segment_gripper", [0.0, 2000.0, 4000.0, 0.0, 0.0, 0.0])):
        res = _run("robot", "fk", "--robot", name, "--pressures", ",".join(map(str, P)), "--json")
        assert res.exit_code == 0, res.output
        entered.clear()
        target = ",".join(repr(v) for v in json.loads(res.output)["position_world_m"])
        res = _run("robot", "ik", "--robot", name, "--target", target, "--json")
        assert res.exit_code == 0, res.output
        assert entered == ([True] if name == "paper" else [])
        ik = json.loads(res.output)
        assert np.allclose(ik["position_world_m"], [float(v) for v in target.split(",")], atol=1e-9)
