"""`ocm report`: the Markdown report of the experiments (Table 2 side by side, plots)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("report")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("out"), show_default=True,
              help="Directory with experiments/ (from `ocm experiment all`); the report goes to OUT/report.md.")
@click.option("--run", "rerun", is_flag=True, help="Run every experiment on the twin first (also when none exist).")
@click.option("--seed", type=int, default=0, show_default=True, help="Twin seed when running.")
@click.option("--quick", is_flag=True, help="Shorter runs when running.")
def command(out: Path, rerun: bool, seed: int, quick: bool) -> None:
    """Write OUT/report.md from the metrics in OUT/experiments (running them if asked or missing).

    Example: ocm report --out out
    """
    from ocm.experiments import run_all_experiments
    from ocm.experiments.report import load_metrics, write_report

    exp = out / "experiments"
    if rerun or not load_metrics(exp):
        run_all_experiments(out, seed, quick)
        path = out / "report.md"
    else:
        path = write_report(out, exp)
    click.echo(f"report: {path}")
