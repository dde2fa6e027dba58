"""What the command line says when it is misused: every error names the flag (or the file key)
and what is allowed, never a Python name (``clamp=True``, ``payload_kg``, ``array(...)``,
pydantic's "Value error"); ``--out`` is a FILE or a DIR as the command says; `ocm report`
says what it reads. Run through ``ocm.cli.main`` as the ``ocm`` executable runs."""

from __future__ import annotations

import ast
import json
import os
import re
import sys
from pathlib import Path

import pytest

from ocm import __version__ as ocm_version
from ocm import cli as cli_module
from ocm.cli import REMEDIES, cli_message, main
from ocm.errors import RangeError

SRC = Path(cli_module.__file__).parents[1]
#: What a Python name looks like in a message: an argument with a Python value, a numpy repr,
#: a traceback or pydantic's wording.
LEAK = re.compile(r"\b[a-z_][a-z0-9_]*=(True|False|None)\b|\barray\(|np\.|float64|Traceback|Value error|"
                  r"\(top level\)|\bkwargs?\b|\bpayload_kg\b|\bsaturate=|\bclamp=|\b[a-z_]+\([a-z_]+(, [a-z_]+)+\)|"
                  r"\bfit_[a-z]+:|\bat index\b")


def ocm(monkeypatch, capsys, *args) -> tuple[int, str]:
    """Run ``ocm ARGS`` in this process: (exit code, stdout + stderr)."""
    monkeypatch.setattr(sys, "argv", ["ocm", *map(str, args)])
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return code, out.out + out.err


@pytest.fixture(scope="module")
def lut_file(tmp_path_factory):
    from ocm.design import PAPER
    from ocm.lut import default_lut

    path = tmp_path_factory.mktemp("lut") / "paper.npz"
    default_lut(PAPER, progress=False).save(path)
    return path


def _bad_design(tmp: Path) -> Path:
    from ocm.design import PAPER, design_to_toml

    path = tmp / "bad.toml"  # l0 > N h_max: refused by the design's own (model-level) check
    path.write_text(design_to_toml(PAPER).replace("l0_m = 0.04", "l0_m = 0.2"))
    return path


def _csv(tmp: Path, name: str, text: str) -> Path:
    (tmp / name).write_text(text)
    return tmp / name


CASES = {
    "lut query outside the table": (lambda t, lut: ["lut", "query", lut, "--force", "500", "--pressure", "10kPa"],
                                    ["outside the table", "--clamp", "ocm lut build --help"]),
    "lut query with two maps": (lambda t, lut: ["lut", "query", lut, "--force", "1"],
                                ["--force and --pressure", "(got: --force)"]),
    "lut query unit": (lambda t, lut: ["lut", "query", lut, "--force", "1", "--pressure", "10N"],
                       ["--pressure", "not a unit of pressure"]),
    "robot fk at a strain stop": (lambda t, lut: ["robot", "fk", "--robot", "paper", "--pressures", "30000,0,0"],
                                  ["strain", "--saturate"]),
    "robot fk negative payload": (lambda t, lut: ["robot", "fk", "--pressures", "0,0,0", "--payload", "-1"],
                                  ["--payload", "-1"]),
    "robot fk count": (lambda t, lut: ["robot", "fk", "--pressures", "1,2"], ["--pressures", "expected 3"]),
    "robot ik payload nan": (lambda t, lut: ["robot", "ik", "--target", "0,0,-0.2", "--payload", "nan"],
                             ["--payload", "nan"]),
    "design file": (lambda t, lut: ["actuator", "info", "--design", _bad_design(t)], ["l0_m", "h_max"]),
    "fk --out a folder": (lambda t, lut: ["robot", "fk", "--pressures-file", t / "p.csv", "--out", t],
                          ["--out", "is a directory", "one file", "fk.csv"]),
    "workspace --out a file": (lambda t, lut: ["robot", "workspace", "--out", lut],
                               ["--out", "is a file", "folder"]),
    "lut build --out a folder": (lambda t, lut: ["lut", "build", "--out", t], ["--out", "one file"]),
    "lut build grid flags": (lambda t, lut: ["lut", "build", "--out", t / "x.npz", "--pressure-min", "5kPa",
                                             "--pressure-max", "1kPa", "--quiet"],
                             ["pressure_max_Pa (--pressure-max) = 1000.0 must exceed pressure_min_Pa (--pressure-min)"]),
    "robot fk above the regulator range": (lambda t, lut: ["robot", "fk", "--pressures", "0,50000,0"],
                                           ["50000 Pa of segment 1 column 2", "[0, 40000] Pa", "pressure_max_Pa"]),
    "robot ik below the lowest pressure": (lambda t, lut: ["robot", "ik", "--target", "0,0,-0.1"],
                                           ["pressure below pressure_min_Pa", "0..40000 Pa"]),
    "fit hall too few rows": (lambda t, lut: ["fit", "hall", _csv(t, "h.csv", "voltage_V,length_m\n1,0.06\n2,0.05\n"),
                                              "--out", t / "h.toml"],
                              ["h.csv: 2 point(s) are too few for degree 1"]),
    "fit hall degree 0": (lambda t, lut: ["fit", "hall", _csv(t, "h.csv", "voltage_V,length_m\n1,0.06\n"),
                                          "--out", t / "h.toml", "--degree", "0"], ["--degree", "x>=1"]),
    "report on an empty folder": (lambda t, lut: ["report", "--out", t],
                                  ["--out", "no metrics files", "ocm experiment all --out", "--run"]),
    "workspace step too fine": (lambda t, lut: ["robot", "workspace", "--out", t, "--step", "1"],
                                ["--step 1 Pa gives 30001 levels", "at most 100 levels", "at least 303"]),
    "png --out not a png": (lambda t, lut: ["actuator", "show", "--out", t / "s.txt"],
                            ["--out", "must end in .png"]),
    "stack png --out not a png": (lambda t, lut: ["stack", "show", "--length", "0.04", "--out", t / "s.txt"],
                                  ["--out", "must end in .png"]),
    "negative seed": (lambda t, lut: ["experiment", "points", "--quick", "--seed", "-1", "--out", t],
                      ["--seed", "-1 is not in the range x>=0"]),
    "simulate negative payload": (lambda t, lut: ["simulate", "--pressures", "0,0,0", "--payload", "-1", "--out", t],
                                  ["--payload", "must be a finite number >= 0 kg"]),
    "fk file for more channels": (lambda t, lut: ["robot", "fk", "--pressures-file",
                                                  _csv(t, "six.csv", "p1_Pa,p2_Pa,p3_Pa,p4_Pa,p5_Pa,p6_Pa\n"
                                                       "0,0,0,9000,9000,0\n"), "--out", t / "fk.csv"],
                                  ["--pressures-file", "has column p4_Pa", "more channels than --robot has (3"]),
    "fk file bad cell": (lambda t, lut: ["robot", "fk", "--pressures-file",
                                         _csv(t, "bad.csv", "p1_Pa,p2_Pa,p3_Pa\n0,0,0\n1,abc,3\n"),
                                         "--out", t / "fk.csv"],
                         ["--pressures-file", "row 3, column p2_Pa: 'abc' is not a number"]),
    "pick-place at a strain stop": (lambda t, lut: ["experiment", "pick-place", "--robot", "two_segment_gripper",
                                                    "--step-time", "1", "--out", t],
                                    ["segment 1 column 1", "outside the operating range", "--robot"]),
    "robot fk nan pressure": (lambda t, lut: ["robot", "fk", "--pressures", "nan,0,0"],
                              ["--pressures", "every value must be a finite number"]),
    "robot ik payload too heavy": (lambda t, lut: ["robot", "ik", "--target", "0,0,-0.22", "--payload", "1.2"],
                                   ["--payload 1.2 kg is beyond what robot 'paper' can hold", "N of tension"]),
    "simulate step after the end": (lambda t, lut: ["simulate", "--pressures", "0,0,0", "--duration", "2",
                                                    "--step-at", "5", "--step-pressures", "0,0,0", "--out", t],
                                    ["--step-at 5.0 s must be in [0, 2) s", "--duration"]),
    "simulate nan pressure": (lambda t, lut: ["simulate", "--pressures", "nan,0,0", "--out", t],
                              ["--pressures", "every value must be a finite number"]),
    "simulate pressure above the twin": (lambda t, lut: ["simulate", "--pressures", "50000,0,0", "--out", t],
                                         ["--pressures", "[0, 35000] Pa"]),
    "robot unknown": (lambda t, lut: ["robot", "fk", "--robot", "nosuch", "--pressures", "0,0,0"],
                      ["--robot: robot 'nosuch'", "neither a built-in"]),
    "emulate rate": (lambda t, lut: ["emulate", "--model", "first-order", "--rate-hz", "0", "--duration", "1"],
                     ["--rate-hz = 0.0 must be in 10..1000"]),
    "empty list item": (lambda t, lut: ["experiment", "max-load", "--vacuum", "10000,", "--out", t],
                        ["--vacuum", "'' is not a number", "comma-separated numbers"]),
    "object-at nan": (lambda t, lut: ["experiment", "pick-place", "--object-at", "nan,0,-0.5", "--out", t],
                      ["--object-at", "every value must be a finite number"]),
    "negative step": (lambda t, lut: ["robot", "workspace", "--out", t, "--step", "-1"],
                      ["--step", "must be a finite number > 0 Pa"]),
    "still not a png": (lambda t, lut: ["view", "--export", t / "v.html", "--still", t / "v.txt"],
                        ["--still", "must end in .png"]),
    "lut query on a text file": (lambda t, lut: ["lut", "query", _csv(t, "t.npz", "p1_Pa\n1\n"), "--strain", "0",
                                                 "--pressure", "0"], ["not a .npz file", "ocm lut build"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_errors_name_the_flag_and_no_python_names(case, monkeypatch, capsys, tmp_path, lut_file):
    args, words = CASES[case]
    code, text = ocm(monkeypatch, capsys, *args(tmp_path, lut_file))
    assert code == 2, text
    for w in words:
        assert w in text, (w, text)
    assert not LEAK.search(text), text
    assert len(text.strip().splitlines()) <= 4, text  # a message, not a traceback or a help page


def test_every_library_remedy_has_the_command_lines_wording():
    """Every ``remedy=("argument", ...)`` raised in src has a REMEDIES entry naming a flag or a command."""
    used = set()
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.keyword) and node.arg == "remedy" and isinstance(node.value, ast.Tuple):
                used.add(ast.literal_eval(node.value.elts[0]))
    assert used == {"clamp", "saturate", "hall_clamp"}
    assert used <= set(REMEDIES)
    for name, text in REMEDIES.items():
        assert ("--" in text or "ocm " in text) and not LEAK.search(text), name


def test_remedy_is_python_in_python_and_flags_on_the_command_line():
    err = RangeError("strain 0.7 is outside the table", remedy=("clamp", "pass clamp=True to clamp"))
    assert str(err) == "strain 0.7 is outside the table; pass clamp=True to clamp"
    assert cli_message(err) == f"strain 0.7 is outside the table; {REMEDIES['clamp']}"
    assert cli_message(RangeError("no remedy")) == "no remedy"
    assert cli_message(RangeError("x", remedy=("not_a_flag", "use not_a_flag=1"))) == "x"


def test_out_file_folder_is_created_and_report_says_what_it_reads(monkeypatch, capsys, tmp_path):
    from ocm.experiments.common import write_metrics

    code, text = ocm(monkeypatch, capsys, "actuator", "show", "--out", tmp_path / "new" / "c.png")
    assert code == 0 and (tmp_path / "new" / "c.png").stat().st_size > 1000, text
    exp = tmp_path / "run"
    exp.mkdir()
    write_metrics(exp / "circle_metrics.json", {"rmse_open_loop_m": 0.005, "rmse_closed_loop_m": 0.0015,
                                                 "paper": {"rmse_open_loop_m": 7.62e-3, "rmse_closed_loop_m": 5.54e-3}})
    code, text = ocm(monkeypatch, capsys, "report", "--out", exp)
    assert code == 0, text
    assert f"reading circle_metrics.json from {exp}" in text and "not found: ocm_metrics.json, rom_metrics.json" in text
    report = (exp / "report.md").read_text()
    assert "| Circle tracking RMSE | 7.62 mm | 5.54 mm | 5.00 mm | 1.50 mm |" in report
    # a folder in the layout of `ocm demo` (OUT/experiments): the error points there
    code, text = ocm(monkeypatch, capsys, "report", "--out", tmp_path)
    assert code == 2 and f"give --out {exp.parent / 'experiments'}" not in text
    (tmp_path / "experiments").mkdir()
    write_metrics(tmp_path / "experiments" / "circle_metrics.json", json.loads((exp / "circle_metrics.json").read_text()))
    code, text = ocm(monkeypatch, capsys, "report", "--out", tmp_path)
    assert code == 2 and f"give --out {tmp_path / 'experiments'}" in text, text


def test_experiment_metrics_on_screen_carry_the_unit_shown():
    from ocm.cli.experiment import shown

    assert shown("rmse_open_loop_m", 0.0052) == "rmse_open_loop = 5.2 mm"
    assert shown("orientation_rmse_closed_loop_rad", 0.0076) == "orientation_rmse_closed_loop = 0.0076 rad"
    assert shown("mean_rise_time_open_loop_s", 1.25) == "mean_rise_time_open_loop = 1.25 s"
    assert shown("rmse_position_pct", 2.02) == "rmse_position (relative) = 2.02 %"  # beside rmse_position in mm
    assert shown("deadline_misses_open_loop", 3) is None


#: Unit suffixes of JSON keys, and the keys whose values have no unit (counts, labels, strains).
UNITS = ("_m", "_rad", "_s", "_Pa", "_N", "_Nm", "_kg", "_pct", "_per_s", "_m2", "_m3", "_N_per_m", "_Hz",
         "_fraction")
UNITLESS = re.compile(r"^(experiment|source|position_source|status|cycles|n_\w+|deadline_misses_\w+|"
                      r"settled_targets_\w+|saturated_points|iterations|saturated|clamped|kp|eps_star|"
                      r"flat_foldable|inner|name|design|frames|inside|in_operating_range|strain|"
                      r"S|ux|uy|r|rho|N|n|strain_(min|max)|\w+_scale|quaternion_\w+_wxyz|\d+)$")


def keys_without_units(data, path="") -> list[str]:
    """Keys of a JSON object whose numeric value has no unit suffix (recursively)."""
    bad = []
    for key, value in data.items():
        if isinstance(value, dict):
            bad += keys_without_units(value, f"{path}{key}.")
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool) or (
            isinstance(value, list) and value and all(isinstance(v, (int, float, list)) for v in value))
        if numeric and not key.endswith(UNITS) and not UNITLESS.match(key):
            bad.append(path + key)
    return bad


def test_json_outputs_carry_units_in_their_keys(monkeypatch, capsys):
    code, text = ocm(monkeypatch, capsys, "actuator", "info", "--json")
    assert code == 0 and keys_without_units(json.loads(text)) == []
    code, text = ocm(monkeypatch, capsys, "robot", "fk", "--pressures", "0,2000,4000", "--json")
    assert code == 0 and keys_without_units(json.loads(text)) == []
    from ocm.control.pd import Gains

    g = Gains(ki=(1.0, 2.0, 3.0)).to_json()
    assert keys_without_units(g) == [] and g["ki_per_s"] == [1.0, 2.0, 3.0]
    assert g["max_correction"] == {"S_m": 0.03, "ux_rad": 0.4, "uy_rad": 0.4}
    assert keys_without_units({"gains": {"ki": [1.0]}, "target_su": [0.2, 0.0, 0.1]}) == ["gains.ki", "target_su"]


def test_a_refused_still_leaves_no_page(monkeypatch, capsys, tmp_path):
    code, _ = ocm(monkeypatch, capsys, "view", "--export", tmp_path / "v.html", "--still", tmp_path / "v.txt")
    assert code == 2 and not (tmp_path / "v.html").exists()


def test_the_cli_keeps_the_callers_blas_and_plugin_settings(monkeypatch, capsys):
    """The CLI sets OPENBLAS_NUM_THREADS=1 and PYDANTIC_DISABLE_PLUGINS only where the caller has not."""
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    monkeypatch.setenv("PYDANTIC_DISABLE_PLUGINS", "some_plugin")
    code, out = ocm(monkeypatch, capsys, "--version")
    assert code == 0 and ocm_version in out
    assert os.environ["OPENBLAS_NUM_THREADS"] == "2" and os.environ["PYDANTIC_DISABLE_PLUGINS"] == "some_plugin"
