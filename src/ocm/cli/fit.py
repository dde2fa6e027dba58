"""`ocm fit axial|bending|hall DATA.csv --out FILE`: calibration from measured data.

CSV formats: the README, "Measured data: CSV formats" (columns carry SI unit suffixes; a ``direction``
column tags loading/unloading rows).
"""

from __future__ import annotations

from pathlib import Path

import click

from ocm.cli.out import made_file, out_file
from ocm.errors import retold

_design = click.option("--design", "design_src", default=None, metavar="FILE|NAME",
                       help="Initial design (TOML with a [design] table, or a built-in name; default: paper).")
_out = out_file("fitted.toml", required=True,
                help="TOML file to write: the fitted [design] and a [fit] table with errors and intervals.")
_inner = click.option("--inner", type=click.Choice(["relaxed", "prescribed"]), default="relaxed", show_default=True,
                      help="Inner nodes of the model used in the fit.")
_loss = click.option("--loss", type=click.Choice(["soft_l1", "huber", "cauchy", "arctan", "linear"]),
                     default="soft_l1", show_default=True, help="Robust loss of the least squares.")


@click.group("fit")
def command() -> None:
    """Fit model coefficients (k_b, k_h) to measured curves or robot workspace targets, or a Hall map."""


def _write(out: Path, text: str) -> None:
    made_file(out).write_text(text)
    click.echo(f"wrote {out}")


@command.command("axial")
@click.argument("data", type=click.Path(dir_okay=False))
@_design
@_out
@click.option("--area-scale", is_flag=True, help="Also fit a scale of the pressure part of the force.")
@_inner
@_loss
def axial_cmd(data, design_src, out, area_scale, inner, loss):
    """Fit k_b, k_h to force-strain-pressure curves (loading/unloading), eqs. 37-39.

    Example: ocm fit axial src/ocm/data/axial_example.csv --out fitted.toml
    """
    from ocm.calibration.fit import fit_axial_file
    from ocm.design import load_design

    with retold({"fit_axial": str(data), "k_h_N": "k_h_N (of --design)"}):
        res = fit_axial_file(data, load_design(design_src), fit_area_scale=area_scale, inner=inner, loss=loss)
    click.echo(res.summary())
    _write(out, res.to_toml())


@command.command("bending")
@click.argument("data", type=click.Path(dir_okay=False))
@_design
@_out
@_inner
@_loss
def bending_cmd(data, design_src, out, inner, loss):
    """Fit k_b, k_h to moment-angle curves at several initial strains (eqs. 37-39).

    Example: ocm fit bending src/ocm/data/bending_example.csv --out fitted.toml
    """
    from ocm.calibration.fit import fit_bending_file
    from ocm.design import load_design

    with retold({"fit_bending": str(data), "k_h_N": "k_h_N (of --design)"}):
        res = fit_bending_file(data, load_design(design_src), inner=inner, loss=loss)
    click.echo(res.summary())
    _write(out, res.to_toml())


@command.command("hall")
@click.argument("data", type=click.Path(dir_okay=False))
@out_file("hall.toml", required=True,
          help="TOML file to write: a [hall] table with the polynomial, its voltage range and the residuals.")
@click.option("--degree", type=click.IntRange(min=1), default=1, show_default=True,
              help="Polynomial degree of length(voltage), >= 1.")
@click.option("--loss", type=click.Choice(["linear", "soft_l1", "huber", "cauchy", "arctan"]), default="linear",
              show_default=True, help="Plain or robust least squares.")
def hall_cmd(data, out, degree, loss):
    """Fit the Hall sensor map voltage -> length (voltage_V, length_m columns).

    Example: ocm fit hall src/ocm/data/hall_example.csv --out hall.toml
    """
    import tomli_w

    from ocm.calibration.hall import fit_hall_file

    with retold({"fit_hall": str(data)}):
        cal = fit_hall_file(data, degree=degree, loss=loss)
    lo, hi = cal.v_range
    click.echo(f"Hall calibration, degree {cal.degree}, {cal.n_points} points over {lo:.4g}..{hi:.4g} V")
    click.echo("  length_m = " + " + ".join(f"{c:.6g} V^{i}" for i, c in enumerate(cal.coefficients)))
    click.echo(f"  residuals: rms {cal.residual_rms_m * 1e3:.4g} mm, max {cal.residual_max_m * 1e3:.4g} mm")
    _write(out, tomli_w.dumps({"hall": cal.to_dict()}))


@command.command("robot")
@click.argument("targets", metavar="TARGETS.toml|NAME")
@out_file("paper_fit.toml", required=True,
          help="TOML file to write: the fitted [design], the [robot] using it and a [fit] table.")
@click.option("--design-ref", default=None, metavar="NAME|FILE",
              help="Design reference written into the robot's segments (default: the --out file itself).")
@click.option("--max-nfev", type=int, default=60, show_default=True, help="Most residual evaluations of the fit.")
def robot_cmd(targets, out, design_ref, max_nfev):
    """Fit the OCM constants (k_b, k_h together, pressure area, spacer) to workspace targets.

    TARGETS is a TOML file with a [targets] table or the built-in set `paper` (Table 3's
    160 x 160 x 80 mm box, Table 2's theta_max 0.788 rad, 16 levels 0-30 kPa, <= 5 % of the sweep
    at a strain stop). The output is loadable by `--design FILE` and `--robot FILE`.

    [targets] keys (SI): robot, payload_kg, levels, pressure_min_Pa, pressure_max_Pa, extent_m = [dx, dy,
    dz], extent_rel_sigma, theta_max_rad, theta_rel_sigma, saturated_fraction_max, positions_csv
    (columns p1_Pa, p2_Pa, p3_Pa, x_m, y_m, z_m, as workspace.csv), position_sigma_m, free (of
    stiffness_scale, area_scale, spacer_m), start = {name = value}, fitted_name (docs/model.md
    section 7, "Calibrated design").

    Example: ocm fit robot paper --out paper_fit.toml
    """
    from ocm.calibration.robot_fit import fit_robot

    if max_nfev < 1:
        raise click.BadParameter("must be at least 1", param_hint="--max-nfev")
    res = fit_robot(targets, max_nfev=max_nfev)
    click.echo(res.summary())
    _write(out, res.to_toml(design_ref or Path(out).name))


from ocm.cli.fit_dynamics import command as _dynamics  # noqa: E402  (the dynamics fit lives in its own module)

command.add_command(_dynamics)
