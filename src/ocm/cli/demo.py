"""`ocm demo`: the paper's pipeline on the built-in Table 1 design, into one folder."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from ocm.actuator import Actuator, info
from ocm.cli.actuator import write_curves
from ocm.design import PAPER


@click.command("demo")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("out"), show_default=True)
def command(out: Path) -> None:
    """Run the pipeline on the paper design and write its outputs under OUT."""
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    act = Actuator(PAPER)
    (out / "actuator_info.json").write_text(json.dumps(info(act), indent=2))
    write_curves(act, out / "actuator")
    click.echo(f"actuator: info and curves in {out} ({time.perf_counter() - t0:.1f} s)")
