"""`ocm report`: the Markdown report of the experiments (Table 2 side by side, plots)."""

from __future__ import annotations

from pathlib import Path

import click

from ocm.cli.out import out_dir
from ocm.cli.values import SEED


@click.command("report")
@out_dir("report.md", default=Path("out/experiments"), show_default=True,
         help="Folder with the experiments' NAME_metrics.json (`ocm experiment NAME --out DIR`); report.md goes "
              "there too.")
@click.option("--run", "rerun", is_flag=True, help="Run every experiment on the twin into DIR first (several "
              "minutes; as `ocm experiment all`).")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Twin seed when running.")
@click.option("--quick", is_flag=True, help="Shorter runs when running.")
@click.option("--compare", multiple=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              metavar="DIR", help="Another run's folder (e.g. `ocm experiment all --plant stack --out DIR`), tabled "
                                  "beside this one per truth (when reading, not with --run); repeatable.")
def command(out: Path, rerun: bool, seed: int, quick: bool, compare: tuple) -> None:
    """Write DIR/report.md from the metrics in DIR; with --run, run every experiment first. The report
    links self-contained 3-D views (DIR/views/*.html: a replay per experiment, a pose, an OCM) and shows
    a still of each kind (headless chromium; without it the report says so).

    It says which metrics files it reads and what it runs. Example: ocm report --out out/experiments;
    the three truths side by side: ocm report --out out/quasi --compare out/dynamic --compare out/stack
    """
    from ocm.experiments import EXPERIMENTS, SYSTEMS, run_all_experiments
    from ocm.experiments.report import FILES, load_metrics, write_report
    from ocm.experiments.report_systems import FILES as SYSTEM_FILES
    from ocm.experiments.report_systems import load_systems

    names = {**FILES, **SYSTEM_FILES}  # what the report reads: Table 2's experiments, then max-load and pick-place
    found = {} if rerun else {**load_metrics(out), **load_systems(out)}
    if rerun:
        click.echo(f"running the OCM fit and every experiment ({', '.join((*EXPERIMENTS, *SYSTEMS))}) on the "
                   f"digital twin (seed {seed}{', quick' if quick else ''}) into {out}, then the report...")
        run_all_experiments(out, seed, quick, experiments_dir=out)
        path = out / "report.md"
    elif not found:
        hint = (f"; {out / 'experiments'} has them (the layout of `ocm demo`): give --out {out / 'experiments'}"
                if load_metrics(out / "experiments") else "")
        raise click.UsageError(f"--out {out}: no metrics files ({', '.join(names.values())}){hint}. Run the "
                               f"experiments first (ocm experiment all --out {out}) or give --run")
    else:
        missing = [n for n in names if n not in found]
        click.echo(f"reading {', '.join(names[n] for n in found)} from {out}"
                   + (f" (not found: {', '.join(names[n] for n in missing)})" if missing else ""))
        path = write_report(out, out, compare=compare)
    from ocm.viewer import views

    click.echo(views.summary(views.add_to_report(path, out, out / "views")))
    click.echo(f"report: {path}")
