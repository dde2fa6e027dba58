"""`ocm simulate`: the twin's truth under held pressures (a step and a payload drop optional)."""

from __future__ import annotations

from pathlib import Path

import click

from ocm.cli.values import NonNegative, floats


@click.command("simulate")
@click.option("--plant", type=click.Choice(["quasi-static", "dynamic", "stack"]), default="dynamic", show_default=True,
              help="The twin's truth model.")
@click.option("--pressures", required=True, metavar="P1,P2,P3",
              help="Held pressures (Pa), within the twin's limits (0-35000 Pa).")
@click.option("--payload", type=NonNegative("kg"), default=0.0, show_default=True,
              help="Payload at the tool point (kg).")
@click.option("--duration", type=float, default=2.0, show_default=True, help="Simulated time (s).")
@click.option("--step-at", type=float, default=None, help="Time (s) of a pressure step to --step-pressures.")
@click.option("--step-pressures", default=None, metavar="P1,P2,P3", help="Pressures (Pa) after the step.")
@click.option("--drop-at", type=float, default=None, help="Time (s) at which the payload drops.")
@click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE", help="Robot config.")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("out/simulate"),
              show_default=True, help="Output directory (trajectory.csv, trajectory.png).")
def command(plant, pressures, payload, duration, step_at, step_pressures, drop_at, robot, out):
    """Simulate the twin's truth (no model mismatch) under held pressures: trajectory.csv and a plot.

    Example: ocm simulate --plant dynamic --pressures 15000,5000,0 --step-at 1 --step-pressures 0,0,0 --out out/sim
    """
    from ocm.errors import DesignError, retold
    from ocm.twin.simulate import plot, simulate, write_csv

    p = floats(pressures, "--pressures", 3)
    p2 = None if step_pressures is None else floats(step_pressures, "--step-pressures", 3)
    if (step_at is None) != (p2 is None):
        raise click.UsageError("--step-at and --step-pressures go together")
    if drop_at is not None and payload <= 0:
        raise click.UsageError("--drop-at needs --payload > 0")
    flags = {"duration": "--duration", "step pressures": "--step-pressures", "pressures": "--pressures",
             "step time": "--step-at", "drop time": "--drop-at"}
    with retold(flags, DesignError):  # the library's words for the flags
        sim = simulate(robot, p, duration, plant, payload, step_at, p2, drop_at)
    write_csv(sim, out / "trajectory.csv")
    plot(sim, out / "trajectory.png")
    end = sim.rows[-1]
    click.echo(f"{plant} truth, {duration:g} s: tool at ({end[1] * 1e3:.2f}, {end[2] * 1e3:.2f}, "
               f"{end[3] * 1e3:.2f}) mm (world) at the end; {out / 'trajectory.csv'}, {out / 'trajectory.png'}")
