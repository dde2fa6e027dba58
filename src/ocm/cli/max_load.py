"""`ocm experiment max-load`: the vacuum lifting test (paper Table 3: 10 N at 40 kPa)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ocm.cli.out import out_dir
from ocm.cli.values import floats


@click.command("max-load")
@click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE",
              help="Robot: a built-in (paper, paper_fit, ...) or a robot TOML file.")
@click.option("--vacuum", "vacuum", default="10000,20000,30000,40000", show_default=True, metavar="PA,...",
              help="Vacuum levels in Pa below atmosphere (positive numbers; gauge pressure = -value).")
@click.option("--regulator-min", type=float, default=-40_000.0, show_default=True, metavar="PA",
              help="The regulator's lowest gauge pressure (Pa, <= 0): the deepest vacuum it gives.")
@click.option("--stroke", type=float, default=0.010, show_default=True, metavar="M",
              help="Criterion: the mass must be held at least this far (m) above the unloaded rest pose.")
@out_dir("max_load.csv, max_load.json, max_load.png", default=Path("out/experiments"), show_default=True,
        help="Folder for max_load.csv, max_load.json, max_load.png (`ocm report --out DIR` reads them "
             "there).")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
def max_load_cmd(robot, vacuum, regulator_min, stroke, out, as_json):
    """Vacuum lifting test: the largest hanging mass lifted by --stroke at each vacuum (Table 3).

    Example: ocm experiment max-load --vacuum 20000,40000 --out out/max_load
    """
    from ocm.errors import RangeError
    from ocm.experiments.max_load import run_max_load

    levels = floats(vacuum, "--vacuum")
    if any(v <= 0 for v in levels):  # floats: at least one, every one finite
        raise click.BadParameter(f"{vacuum!r}: vacuum levels must be positive (Pa below atmosphere)",
                                 param_hint="--vacuum")
    if not (regulator_min == regulator_min and -101_325.0 <= regulator_min <= 0):
        raise click.BadParameter(f"{regulator_min!r}: must be in [-101325, 0] Pa gauge", param_hint="--regulator-min")
    deepest = max(levels)
    if -deepest < regulator_min:
        raise click.BadParameter(f"{deepest:g} Pa of vacuum is more than the regulator gives "
                                 f"({-regulator_min:g} Pa, --regulator-min)", param_hint="--vacuum")
    if not (stroke == stroke and 0 < stroke < 1.0):
        raise click.BadParameter(f"{stroke!r} m: must be in (0, 1) m", param_hint="--stroke")
    try:
        m = run_max_load(robot, out, [-v for v in levels], stroke_m=stroke, regulator_min_Pa=regulator_min)
    except RangeError as exc:
        raise RangeError(f"{exc} (--robot, --vacuum, --stroke)") from None
    if as_json:
        click.echo(json.dumps(m, indent=2))
        return
    click.echo(f"max-load ({m['robot']}): {m['criterion']}; outputs in {out}")
    for p, n in zip(m["vacuum_Pa"], m["max_payload_N"]):
        click.echo(f"  {-p / 1e3:5.1f} kPa vacuum: {n:7.2f} N ({n / 9.81 * 1e3:.0f} g)")
    ratio = "" if m["ratio_to_paper"] is None else f"; model / paper = {m['ratio_to_paper']:.2f}"
    click.echo(f"  paper (Table 3): {m['paper_table3_payload_N']:g} N at 40 kPa{ratio}")
