"""`ocm actuator info|curves|show`: the per-layer OCM model at the command line."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import click
import numpy as np

from ocm.actuator import Actuator, info, surface
from ocm.cli.out import made_file, out_dir, out_file
from ocm.design import load_design
from ocm.plots import actuator as plots

design_option = click.option(
    "--design", "design_src", default=None, metavar="FILE|NAME",
    help="Design TOML file with a [design] table, or a built-in name (default: paper, Table 1).",
)
inner_option = click.option(
    "--inner", type=click.Choice(["relaxed", "prescribed"]), default="relaxed", show_default=True,
    help="Inner nodes minimise the energy at fixed length, or follow the kinematic path.",
)


@click.group("actuator")
def command() -> None:
    """The OCM actuator model (paper eqs. 1-23)."""


@command.command("info")
@design_option
@inner_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units).")
def info_cmd(design_src, inner, as_json):
    """What a design implies: geometry bounds, rest volume, effective area, blocked force.

    Example: ocm actuator info --json
    """
    data = info(Actuator(load_design(design_src), inner=inner))
    if as_json:
        click.echo(json.dumps(data, indent=2))
        return
    d = data["design"]
    click.echo(f"design {d['name']}: n = {d['n']}, N = {d['N']}, L = {d['L_m'] * 1e3:.2f} mm, "
               f"theta_d = {np.degrees(d['theta_d_rad']):.3f} deg, l0 = {d['l0_m'] * 1e3:.2f} mm")
    click.echo(f"  k_b = {d['k_b_N_per_m']:.6g} N/m, k_h = {d['k_h_N']:.6g} N, mass = {d['mass_kg'] * 1e3:.1f} g")
    click.echo(f"  h_max = {data['h_max_m'] * 1e3:.3f} mm per layer, eps* = {data['eps_star']:.4f}, "
               f"flat-foldable: {data['flat_foldable']}")
    click.echo(f"  rest volume = {data['rest_volume_m3'] * 1e6:.3f} cm^3, effective area dV/dl = "
               f"{data['effective_area_m2'] * 1e6:.1f} mm^2, "
               f"axial stiffness = {data['axial_stiffness_at_rest_N_per_m']:.1f} N/m")
    forces = ", ".join(f"{int(p) / 1e3:.0f} kPa: {f:.2f} N" for p, f in data["blocked_force_N"].items())
    click.echo(f"  blocked force (eps = 0, push): {forces}")
    click.echo(f"  per layer: {data['n_nodes']} nodes, {data['n_bars']} bars, {data['n_hinges']} hinges, "
               f"{data['n_facets']} facets; phi_max at rest = {data['phi_max_at_rest_rad']:.3f} rad")


def _write_csv(path: Path, header: list[str], rows) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def write_curves(act: Actuator, out: Path) -> dict:
    """The paper's actuator figures (PNG) and their data (CSV) into ``out``; returns file names."""
    out.mkdir(parents=True, exist_ok=True)
    d = act.design
    pressures = np.arange(16) * 2000.0
    strain = np.linspace(-0.6, 0.6, 61)
    force = act.force(strain[None, :], pressures[:, None])
    _write_csv(out / "axial.csv", ["pressure_Pa", "strain", "force_N"],
               ((f"{p:g}", f"{e:.6g}", f"{f:.9g}") for p, row in zip(pressures, force) for e, f in zip(strain, row)))
    plots.axial_curves(strain, pressures, force, out / "axial.png")

    curves = []
    for e0 in np.linspace(-0.6, 0.6, 16):
        phi = np.linspace(0.0, min(1.5, 0.95 * float(act.phi_max(d.l0_m * (1 + e0)))), 41)
        curves.append((e0, phi, act.bend(phi, d.l0_m * (1 + e0), 0.0).moment))
    _write_csv(out / "bending.csv", ["strain0", "phi_rad", "moment_Nm"],
               ((f"{e0:.6g}", f"{p:.6g}", f"{m:.9g}") for e0, phi, m in curves for p, m in zip(phi, m)))
    plots.bending_curves(curves, out / "bending.png")

    vol = []
    for e0 in np.linspace(-0.9, d.eps_star * 0.999, 12):
        phi = np.linspace(0.0, 0.99 * float(act.phi_max(d.l0_m * (1 + e0))), 31)
        vol.append((e0, phi / d.N, act.bend(phi, d.l0_m * (1 + e0), 0.0).volume_change / d.N))
    _write_csv(out / "volume.csv", ["strain0", "psi_rad", "volume_change_m3"],
               ((f"{e0:.6g}", f"{p:.6g}", f"{v:.9g}") for e0, psi, dv in vol for p, v in zip(psi, dv)))
    plots.volume_curves(vol, out / "volume.png")

    h = np.linspace(0.05, 0.999, 60) * d.h_max
    psi_max = 2 * np.arcsin(np.minimum(h / (2 * d.ring_radius), 1.0))  # delta_l -> h/2 with the chord held
    _, _, s_layer = act.bend_geometry(h, psi_max)
    _write_csv(out / "backbone.csv", ["h_m", "s_layer_m"], ((f"{a:.9g}", f"{b:.9g}") for a, b in zip(h, s_layer)))
    plots.backbone_curve(h, s_layer, out / "backbone.png")
    return {"axial": "axial.csv", "bending": "bending.csv", "volume": "volume.csv", "backbone": "backbone.csv"}


@command.command("curves")
@design_option
@inner_option
@out_dir("axial, bending, volume, backbone: CSV and PNG", required=True, help="Folder for the CSV and PNG files.")
def curves_cmd(design_src, inner, out):
    """Force-strain (Fig. 6C), moment-angle (Fig. 6D), volume (Fig. 3B), backbone (Fig. 3C).

    Writes axial.csv (pressure_Pa,strain,force_N), bending.csv (strain0,phi_rad,moment_Nm),
    volume.csv, backbone.csv and a PNG of each. Example: ocm actuator curves --out out/actuator
    """
    write_curves(Actuator(load_design(design_src), inner=inner), out)
    click.echo(f"wrote actuator curves to {out}")


@command.command("show")
@design_option
@click.option("--strain", "eps0", type=float, default=0.0, show_default=True, help="Backbone strain eps0.")
@click.option("--bend", "phi", type=float, default=0.0, show_default=True, help="Bending angle phi (rad).")
@click.option("--pressure", type=float, default=0.0, show_default=True, help="Gauge pressure (Pa).")
@out_file("cylinder.png", required=True, help="PNG file to write.")
def show_cmd(design_src, eps0, phi, pressure, out):
    """A 3-D picture of the folded cylinder (PNG).

    Example: ocm actuator show --strain 0.3 --bend 0.8 --out c.png
    """
    act = Actuator(load_design(design_src))
    points, facets = surface(act, phi, act.design.l0_m * (1 + eps0), pressure)
    plots.cylinder(points, facets, made_file(out),
                   title=f"eps0 = {eps0:g}, phi = {phi:g} rad, P = {pressure / 1e3:g} kPa")
    click.echo(f"wrote {out}")
