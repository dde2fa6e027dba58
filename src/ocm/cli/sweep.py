"""`ocm sweep SPEC.toml --out RESULTS.parquet` and `ocm sweep plot`: studies at scale on dask."""

from __future__ import annotations

from pathlib import Path

import click

from ocm.cli.out import out_file


class _SweepGroup(click.Group):
    """``ocm sweep SPEC.toml ...`` runs a sweep (the ``run`` subcommand, implied)."""

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@click.group("sweep", cls=_SweepGroup)
def command() -> None:
    """Design sweeps and seed batches on dask.distributed, results in Parquet (docs/sweep.md).

    \b
    ocm sweep SPEC.toml --out RESULTS.parquet [--scheduler ADDRESS] [--workers N]
    ocm sweep plot RESULTS.parquet --x COL --y COL [--color COL] [--pareto max,max]
    ocm sweep best RESULTS.parquet [--where EXPR] --maximize COL|--minimize COL --out DESIGN.toml
    """


@command.command("run")
@click.argument("spec_path", metavar="SPEC.toml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), metavar="RESULTS.parquet",
              help="Results file; if it exists and holds this spec's results, the sweep resumes.")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Address of a running dask scheduler (e.g. tcp://host:8786). Default: a LocalCluster on "
                   "127.0.0.1.")
@click.option("--workers", type=click.IntRange(min=1), default=None, metavar="N",
              help="LocalCluster worker processes (default: the CPUs available); not with --scheduler.")
@click.option("--retry-failed", is_flag=True, help="On resume, also rerun the points whose row has an error.")
@click.option("--timeout", "timeout_s", type=click.FloatRange(min=0, min_open=True), default=10.0,
              show_default=True, metavar="S", help="Seconds to wait for --scheduler to answer.")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def run_cmd(spec_path, out, scheduler, workers, retry_failed, timeout_s, no_progress):
    """Run the points of SPEC.toml not yet in --out; one row per point (error column if it failed).

    Ctrl-C leaves --out a valid Parquet file of the finished points: rerun the same command to resume.
    """
    from ocm.sweep import load_spec, runner

    if scheduler and workers:
        raise click.UsageError("--workers sizes the LocalCluster; with --scheduler the cluster has its own workers")
    sweep = load_spec(spec_path)
    try:
        s = runner.run(sweep, out, scheduler=scheduler, workers=workers, retry_failed=retry_failed,
                       progress=not no_progress, timeout_s=timeout_s)
    except KeyboardInterrupt:
        if not out.exists():
            click.echo(f"interrupted before any point finished: no {out} written", err=True)
            raise SystemExit(130) from None
        _, meta = runner.read_results(out)
        click.echo(f"interrupted: {meta['points_done']} of {meta['points_total']} points in {out} (a valid file); "
                   f"rerun the same command to resume", err=True)
        raise SystemExit(130) from None
    click.echo(f"{s.done} of {s.total} points in {out} ({s.ran} run now, {s.total - s.done} left, "
               f"{s.failed} with an error in column 'error'), {s.wall_s:.1f} s")


@command.command("plot")
@click.argument("results", metavar="RESULTS.parquet", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--x", "x", required=True, metavar="COL", help="Column on the horizontal axis.")
@click.option("--y", "y", required=True, metavar="COL", help="Column on the vertical axis.")
@click.option("--color", default=None, metavar="COL", help="Column that colours the points.")
@click.option("--pareto", default=None, metavar="SENSE,SENSE",
              help="Draw the Pareto front: max or min for --x, then for --y (e.g. max,max).")
@out_file("sweep.png", help="Figure file, PNG (default: RESULTS_Y_vs_X.png beside RESULTS).")
def plot_cmd(results, x, y, color, pareto, out):
    """Scatter of one results column against another, optionally coloured, with a Pareto front.

    Example: ocm sweep plot out/table1.parquet --x blocked_force_30kPa_N --y l_max_m --pareto max,max
    """
    from ocm.sweep import plot, runner

    sense = None
    if pareto is not None:
        sense = tuple(s.strip() for s in pareto.split(","))
        if len(sense) != 2 or any(s not in plot.SENSES for s in sense):
            raise click.BadParameter(f"{pareto!r}: expected two of max|min, e.g. max,max", param_hint="--pareto")
    table, meta = runner.read_results(results)
    out = out or results.with_name(f"{results.stem}_{y}_vs_{x}.png")
    drawn = plot.scatter(table, x, y, out, color=color, pareto=sense, title=meta.get("spec", {}).get("name"))
    front = f", Pareto front of {len(drawn['front'])} points (point {drawn['front']})" if sense else ""
    click.echo(f"wrote {out}: {drawn['points']} points{front}")


@command.command("best")
@click.argument("results", metavar="RESULTS.parquet", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--where", "expr", default=None, metavar="EXPR",
              help="Rows to choose from, e.g. 'saturated_fraction <= 0.05 and l_max_m > 0.2' (rows with an "
                   "error never qualify).")
@click.option("--maximize", default=None, metavar="COL", help="Choose the row with the largest COL.")
@click.option("--minimize", default=None, metavar="COL", help="Choose the row with the smallest COL.")
@out_file("best.toml", required=True,
          help="Design TOML of the chosen point (for --design of the other commands); with robot axes in "
                   "the spec also DESIGN_robot.toml (for --robot).")
def best_cmd(results, expr, maximize, minimize, out):
    """The best point of a results file: prints it and writes its design as a design TOML.

    Example: ocm sweep best out/table1.parquet --where 'saturated_fraction < 0.99' --maximize l_max_m --out best.toml
    """
    from ocm.design import design_to_toml
    from ocm.robot.config import robot_to_toml
    from ocm.sweep import runner, select
    from ocm.sweep.spec import ROBOT_KEYS, SEGMENT_KEYS

    if (maximize is None) == (minimize is None):
        raise click.UsageError("give one of --maximize COL or --minimize COL")
    table, meta = runner.read_results(results)
    row = table.to_pylist()[select.best(table, expr, maximize or minimize, maximize is not None)]
    sweep = runner.sweep_of(meta)
    point = sweep.points[row["point"]]
    design = sweep.design_of(point)
    label = f"{meta.get('spec', {}).get('name') or 'sweep'}_point{point.index}"  # the base's name would hide the change
    if design is not sweep.design:
        design = design.replace(name=f"{design.name}_{label}")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(design_to_toml(design))
    column = maximize or minimize
    click.echo(f"point {point.index}: " + ", ".join(f"{k} = {v:.6g}" for k, v in point.values.items())
               + f"; {column} = {row[column]:.6g}")
    click.echo(f"wrote {out} (design {design.name!r})")
    if any(k in SEGMENT_KEYS + ROBOT_KEYS for k in point.values):
        data = sweep.robot_data(point)
        data["name"] = f"{data['name']}_{label}"
        for seg in data["segments"]:
            seg["design"] = out.name  # relative to the robot file
        robot_out = out.with_name(out.stem + "_robot.toml")
        robot_out.write_text(robot_to_toml(sweep.robot.model_validate(data)))
        click.echo(f"wrote {robot_out} (its segments use {out.name})")
