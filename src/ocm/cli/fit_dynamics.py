"""`ocm fit dynamics LOG.csv --out FILE.toml`: damping and tube of the dynamic model from a step response."""

from __future__ import annotations

from pathlib import Path

import click


@click.command("dynamics")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE", help="Robot config.")
@click.option("--out", required=True, type=click.Path(dir_okay=False),
              help="TOML file to write: a [dynamics] table of the fitted values and residuals.")
def command(log, robot, out):
    """Fit the column damping and the tube (its chamber filling time) of the dynamic model to a step response.

    LOG is a CSV with t_s, x_world_m, y_world_m, z_world_m, p1..3_regulator_Pa and optionally
    p1..3_chamber_Pa (the trajectory.csv of `ocm simulate`; docs/model.md section 11). The logged
    regulator pressures drive the model; its tool positions (and chamber pressures) are fitted.

    Example: ocm fit dynamics src/ocm/data/step_example.csv --out dynamics.toml
    """
    from ocm.dynamics import DynamicModel
    from ocm.dynamics.identify import fit_dynamics, read_log
    from ocm.robot.segment import RobotModel

    data = read_log(log)
    fit = fit_dynamics(DynamicModel(RobotModel(robot)), data)
    click.echo(f"column damping {fit.column_damping_Ns_per_m:.4g} N s/m, tube inner diameter "
               f"{fit.tube_inner_diameter_m * 1e3:.4g} mm (time constant at rest "
               f"{fit.tube_time_constant_s * 1e3:.3g} ms); "
               f"residual {fit.rmse_position_m * 1e3:.4f} mm RMS over {fit.n_samples} samples")
    Path(out).write_text(fit.to_toml())
    click.echo(f"wrote {out}")
