"""`ocm stack solve|bend|show`: files, columns, units, and errors as one-line messages."""

import csv
import json

import numpy as np
from click.testing import CliRunner

from ocm.cli import cli
from ocm.design import PAPER
from ocm.stack import Stack


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_solve_writes_forces_layers_and_summary(tmp_path):
    out = tmp_path / "s"
    r = CliRunner().invoke(cli, ["stack", "solve", "--pressures", "0,20000", "--lengths", "0.04:0.03:3",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    force = rows(out / "force.csv")
    assert list(force[0]) == ["pressure_Pa", "length_m", "force_N"] and len(force) == 6
    direct = Stack(PAPER).solve(0.035, 20e3).force
    row = next(x for x in force if float(x["pressure_Pa"]) == 20e3 and np.isclose(float(x["length_m"]), 0.035))
    assert abs(float(row["force_N"]) - direct) <= 1e-9 * abs(direct)
    layers = rows(out / "layers.csv")
    assert list(layers[0]) == ["pressure_Pa", "length_m", "layer", "height_m"] and len(layers) == 6 * PAPER.N
    assert {int(x["layer"]) for x in layers} == set(range(1, PAPER.N + 1))
    first = [float(x["height_m"]) for x in layers[: PAPER.N]]
    assert abs(sum(first) - 0.04) < 1e-12  # axial state: heights add up to the length
    s = json.loads((out / "summary.json").read_text())
    for key in ("n_nodes", "n_bars", "n_hinges", "newton_iterations", "worst_residual_N",
                "smallest_fold_margin_rad", "wall_time_s"):
        assert key in s
    assert s["n_nodes"] == 4 * (3 * 10 + 1) and s["n_hinges"] == 8 * 4 * 10 + 4 * 9


def test_default_lengths_span_the_operating_range_in_1mm_steps(tmp_path):
    out = tmp_path / "d"
    r = CliRunner().invoke(cli, ["stack", "solve", "--pressures", "0", "--no-ring-creases", "--ends", "free",
                                 "--out", str(out)])
    assert r.exit_code == 0, r.output
    L = np.array([float(x["length_m"]) for x in rows(out / "force.csv")])
    assert L.min() == PAPER.l0_m * (1 + PAPER.strain_min) and L.max() == PAPER.l0_m * (1 + PAPER.strain_max)
    assert np.max(np.diff(L)) <= 1e-3 + 1e-15


def test_bend_and_show(tmp_path):
    r = CliRunner().invoke(cli, ["stack", "bend", "--length", "0.04", "--phis", "0:0.4:3", "--out",
                                 str(tmp_path / "b")])
    assert r.exit_code == 0, r.output
    b = rows(tmp_path / "b" / "bending.csv")
    assert list(b[0]) == ["pressure_Pa", "length_m", "phi_rad", "moment_Nm", "s_m"] and len(b) == 3
    assert float(b[0]["moment_Nm"]) == 0.0 and float(b[2]["moment_Nm"]) > 0
    png = tmp_path / "show.png"
    r = CliRunner().invoke(cli, ["stack", "show", "--length", "0.03", "--pressure", "10000", "--out", str(png)])
    assert r.exit_code == 0, r.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input_is_one_clear_error(tmp_path):
    r = CliRunner().invoke(cli, ["stack", "solve", "--lengths", "0.04:0.2:3", "--out", str(tmp_path / "x")])
    assert r.exit_code != 0 and "geometric range" in str(r.exception)
    r = CliRunner().invoke(cli, ["stack", "solve", "--lengths", "0.04:0.03", "--out", str(tmp_path / "x")])
    assert "START:STOP:COUNT" in str(r.exception)
    r = CliRunner().invoke(cli, ["stack", "bend", "--length", "0.02", "--phis", "0:3:2", "--out", str(tmp_path / "y")])
    assert "fold limit" in str(r.exception)
