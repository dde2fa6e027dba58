"""`ocm gripper info|grasp`: the three-finger origami gripper (paper Fig. 8A).

Units (SI): pressures in Pa (gauge), lengths in m, masses in kg; the text output uses mm, kPa, g.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from ocm.errors import RangeError

design_option = click.option("--design", default="paper_fit", show_default=True, metavar="FILE|NAME",
                             help="OCM design of the fingers: a built-in (paper, paper_fit) or a design TOML file.")
radius_option = click.option("--finger-radius", "r_base", type=float, default=0.045, show_default=True,
                             metavar="M", help="Distance of each finger's base centre from the gripper axis (m).")
pmax_option = click.option("--max-pressure", "p_max", type=float, default=40_000.0, show_default=True,
                           metavar="PA", help="Regulator's largest gauge pressure (Pa).")
out_option = click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
                          metavar="DIRECTORY", help="Write the JSON and the figure (PNG) here.")
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units).")


def _gripper(design, r_base, p_max):
    from ocm.design import load_design
    from ocm.gripper.grasp import Gripper, GripperConfig

    if not (r_base == r_base and 0 < r_base < 1.0):
        raise RangeError(f"--finger-radius {r_base!r} m: must be in (0, 1) m")
    if not (p_max == p_max and 0 < p_max <= 1e6):
        raise RangeError(f"--max-pressure {p_max!r} Pa: must be in (0, 1e6] Pa")
    des = load_design(design)
    try:
        return Gripper(GripperConfig(design=des.name, r_base_m=r_base, pressure_max_Pa=p_max), design=des)
    except RangeError as exc:
        raise RangeError(f"{exc} (--finger-radius, --design)") from None


def _write(out_dir, name, data, plot):
    if out_dir is None:
        return
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    plot(out_dir / f"{name}.png")
    click.echo(f"-> {out_dir / (name + '.json')}, {out_dir / (name + '.png')}", err=True)


@click.group("gripper")
def command() -> None:
    """The three-finger origami gripper (Fig. 8A): side-held bending OCMs, fingertip path, grasp."""


@command.command("info")
@design_option
@radius_option
@pmax_option
@out_option
@json_option
def info_cmd(design, r_base, p_max, out_dir, as_json):
    """Gripper geometry, span and the free fingertip path against pressure.

    Example: ocm gripper info --out out/gripper
    """
    from ocm.gripper.plot import plot_info

    g = _gripper(design, r_base, p_max)
    data = g.info()
    if as_json:
        click.echo(json.dumps(data, indent=2))
        _write(out_dir, "gripper_info", data, lambda p: plot_info(g, p))
        return
    lo, hi = data["span_diameter_m"]
    click.echo(f"{data['fingers']} fingers of design {data['design']!r} at {r_base * 1e3:.1f} mm from the axis, "
               f"inner side held at l0 = {data['l0_m'] * 1e3:.1f} mm")
    click.echo(f"object diameters {lo * 1e3:.2f} .. {hi * 1e3:.2f} mm; bending up to {data['phi_limit_rad']:.3f} rad")
    for row in data["tip_path"]:
        click.echo(f"  {row['pressure_Pa'] / 1e3:5.1f} kPa: phi = {row['phi_rad']:.4f} rad, fingertip radius "
                   f"{row['tip_radial_m'] * 1e3:6.2f} mm, depth {row['tip_z_m'] * 1e3:6.2f} mm")
    _write(out_dir, "gripper_info", data, lambda p: plot_info(g, p))


def _parse_object(text: str):
    from ocm.gripper.grasp import SHAPES

    shape, sep, value = text.partition(":")
    if not sep or shape not in SHAPES:
        raise click.BadParameter(f"{text!r}: expected SHAPE:DIAMETER_m with SHAPE one of {', '.join(SHAPES)}, "
                                 "e.g. sphere:0.03", param_hint="--object")
    try:
        d = float(value)
    except ValueError:
        raise click.BadParameter(f"{text!r}: the diameter {value!r} is not a number (m)",
                                 param_hint="--object") from None
    if not (d == d and 0 < d < 1.0):
        raise click.BadParameter(f"{text!r}: the diameter must be in (0, 1) m", param_hint="--object")
    return shape, d


@command.command("grasp")
@click.option("--object", "obj", required=True, metavar="SHAPE:DIAMETER_m",
              help="Object to grasp: sphere:D or cylinder:D (D in m; a cylinder's axis along the gripper's).")
@click.option("--mass", type=float, required=True, metavar="KG", help="Object mass (kg).")
@click.option("--friction", type=float, default=0.5, show_default=True, metavar="MU",
              help="Coulomb friction coefficient finger-object.")
@click.option("--pressure", type=float, default=None, metavar="PA",
              help="Gripper pressure (Pa); default: the least that holds the object.")
@design_option
@radius_option
@pmax_option
@out_option
@json_option
def grasp_cmd(obj, mass, friction, pressure, design, r_base, p_max, out_dir, as_json):
    """Grasp of a sphere or cylinder: contact points, normal force, holdable mass, pressure needed.

    Example: ocm gripper grasp --object sphere:0.03 --mass 0.05 --friction 0.5 --out out/gripper
    """
    from ocm.gripper.plot import plot_grasp

    shape, d = _parse_object(obj)
    if not (mass == mass and 0 <= mass <= 100.0):
        raise click.BadParameter(f"{mass!r} kg: must be in [0, 100] kg", param_hint="--mass")
    if not (friction == friction and 0 < friction <= 10.0):
        raise click.BadParameter(f"{friction!r}: must be in (0, 10]", param_hint="--friction")
    g = _gripper(design, r_base, p_max)
    if pressure is not None and not (pressure == pressure and 0 <= pressure <= p_max):
        raise click.BadParameter(f"{pressure!r} Pa: must be in [0, {p_max:g}] Pa (--max-pressure)",
                                 param_hint="--pressure")
    try:
        data = g.grasp(shape, d, mass, friction, pressure)
    except RangeError as exc:
        raise RangeError(f"{exc} (--object, --mass, --friction, --max-pressure)") from None
    if as_json:
        click.echo(json.dumps(data, indent=2))
        _write(out_dir, "grasp", data, lambda p: plot_grasp(g, data, p))
        return
    click.echo(f"{shape} {d * 1e3:.2f} mm, {mass * 1e3:.1f} g, mu = {friction:g}: touch at "
               f"{data['touch_pressure_Pa'] / 1e3:.2f} kPa (phi = {data['contact_angle_rad']:.4f} rad)")
    click.echo(f"pressure {data['pressure_Pa'] / 1e3:.2f} kPa: normal force {data['normal_force_N']:.3f} N per finger, "
               f"friction {data['friction_force_N']:.3f} N per finger")
    click.echo(f"holdable at {p_max / 1e3:g} kPa: {data['holdable_mass_at_max_kg'] * 1e3:.1f} g")
    _write(out_dir, "grasp", data, lambda p: plot_grasp(g, data, p))
