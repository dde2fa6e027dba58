"""`ocm lut build|info|query`: lookup tables of the inverse maps (paper eqs. 24, 25, 36).

Numbers on the command line are SI unless they carry a unit suffix: ``--pressure 10kPa``,
``--force 500mN``, ``--length 40mm``, ``--moment 20Nmm``, ``--phi 30deg``.
"""

from __future__ import annotations

import json
import re
import warnings

import click

from ocm.cli.out import made_file, out_file
from ocm.compiling import interpret

_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z%·.\-_]*)\s*$")


class Quantity(click.ParamType):
    """A number with an optional unit suffix, converted to SI (``si`` is the SI unit)."""

    name = "quantity"

    def __init__(self, si: str, what: str):
        self.si = si
        self.what = what

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        from ocm.datafiles import UNIT_FACTORS, norm_unit

        m = _NUMBER.match(str(value))
        if not m:
            self.fail(f"{value!r} is not a number with an optional unit (e.g. 10kPa, 2.5N, 40mm)", param, ctx)
        x, unit = float(m.group(1)), m.group(2)
        if not unit:
            return x
        if unit == "%":
            unit = "pct"
        u = UNIT_FACTORS.get(norm_unit(unit))
        if u is None or u[0] != self.si:
            want = self.si or "a dimensionless fraction (or %)"
            self.fail(f"{value!r}: unit {unit!r} is not a unit of {self.what} (expected {want})", param, ctx)
        return x * u[1]


PRESSURE = Quantity("Pa", "pressure")
FORCE = Quantity("N", "force")
LENGTH = Quantity("m", "length")
MOMENT = Quantity("Nm", "moment")
ANGLE = Quantity("rad", "angle")
STRAIN = Quantity("", "strain")


@click.group("lut")
def command() -> None:
    """Lookup tables: build, inspect and query the inverse maps of an OCM design."""


@command.command("build")
@click.option("--design", "design_src", default=None, metavar="FILE|NAME",
              help="Design TOML file with a [design] table, or a built-in name (default: paper).")
@out_file("paper.lut.npz", required=True, help="LUT file to write (.npz).")
@click.option("--model", type=click.Choice(["layer", "stack"]), default="layer", show_default=True,
              help="Forward model of the axial tables: the per-layer model or the N-layer stack solver.")
@click.option("--inner", type=click.Choice(["relaxed", "prescribed"]), default="relaxed", show_default=True,
              help="Inner nodes minimise the energy, or follow the kinematic path (F affine in P).")
@click.option("--grid", "grid_file", type=click.Path(exists=True, dir_okay=False), default=None,
              help="TOML file with a [lut] table of LUTGrid keys (see docs/model.md section 6).")
@click.option("--strain-min", type=STRAIN, default=None, help="Lowest strain (default -0.99).")
@click.option("--strain-max", type=STRAIN, default=None, help="Highest strain (default eps*).")
@click.option("--n-strain", type=int, default=None, help="Strain nodes of the forward table (default 129).")
@click.option("--pressure-min", type=PRESSURE, default=None, help="Lowest pressure (default 0 Pa).")
@click.option("--pressure-max", type=PRESSURE, default=None, help="Highest pressure (default 40 kPa).")
@click.option("--pressure-step", type=PRESSURE, default=None, help="Pressure step (default 2 kPa).")
@click.option("--n-force", type=int, default=None, help="Nodes of the inverted tables along the force (default 129).")
@click.option("--no-bending", is_flag=True, help="Skip the bending tables (faster).")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def build_cmd(design_src, out, model, inner, grid_file, strain_min, strain_max, n_strain, pressure_min,
              pressure_max, pressure_step, n_force, no_bending, quiet):
    """Tabulate the forward maps and pre-invert them; write a LUT file.

    Example: ocm lut build --out paper.lut.npz --pressure-max 40kPa
    """
    from ocm.config import build, read_toml
    from ocm.design import load_design
    from ocm.errors import DesignError, retold
    from ocm.lut import LUTGrid, build_lut

    design = load_design(design_src)
    spec = dict(read_toml(grid_file, "lut")) if grid_file else {}
    flags = {}  # grid key -> the key and the flag that set it, for the messages
    for key, val in (("strain_min", strain_min), ("strain_max", strain_max), ("n_strain", n_strain),
                     ("pressure_min_Pa", pressure_min), ("pressure_max_Pa", pressure_max),
                     ("pressure_step_Pa", pressure_step), ("n_force", n_force)):
        if val is not None:
            spec[key] = val
            flags[key] = f"{key} (--{key.removesuffix('_Pa').replace('_', '-')})"
    if no_bending:
        spec["bending"] = False
    with retold(flags, DesignError):
        grid = build(LUTGrid, spec, "lut grid")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            lut = build_lut(design, grid, model=model, progress=not quiet, inner=inner)
    lut.save(made_file(out))
    for w in caught:
        click.echo(f"warning: {w.message}", err=True)
    click.echo(lut.summary())
    click.echo(f"wrote {out}")


def _load(path, design_src=None):
    from ocm.lut import ActuatorLUT

    design = None
    if design_src is not None:
        from ocm.design import load_design

        design = load_design(design_src)
    return ActuatorLUT.load(path, design)


@command.command("info")
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the metadata as JSON.")
def info_cmd(path, as_json):
    """Provenance, ranges and notes of a LUT file (validated on load)."""
    lut = _load(path)
    if as_json:
        click.echo(json.dumps(lut.meta, indent=2, sort_keys=True))
    else:
        click.echo(lut.summary())


@command.command("query")
@click.argument("path", type=click.Path(dir_okay=False))
@click.option("--force", type=FORCE, default=None, help="Axial force F_A (N, push positive).")
@click.option("--pressure", type=PRESSURE, default=None, help="Gauge pressure (Pa).")
@click.option("--strain", type=STRAIN, default=None, help="Strain (dimensionless).")
@click.option("--moment", type=MOMENT, default=None, help="Bending moment (N m).")
@click.option("--length", "length", type=LENGTH, default=None, help="Backbone length s (m), with --moment/--phi.")
@click.option("--phi", type=ANGLE, default=None, help="Bending angle (rad), with --length.")
@click.option("--clamp", is_flag=True, help="Clamp to the table instead of refusing queries outside it.")
@click.option("--design", "design_src", default=None, metavar="FILE|NAME",
              help="Refuse the LUT unless it was built for this design.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI).")
def query_cmd(path, force, pressure, strain, moment, length, phi, clamp, design_src, as_json):
    """Query a LUT: strain, pressure or force (eqs. 24, 36), bending angle or moment (eq. 25).

    Which inputs you give selects the map; a warning says when the query's strain is outside
    the design's operating range (strain_min, strain_max):

    \b
      --force F --pressure P   strain (eq. 24)
      --force F --strain E     pressure (eq. 36)
      --strain E --pressure P  force (forward)
      --moment M --length S    bending angle (eq. 25; --pressure, default 0)
      --phi A --length S       moment (forward; --pressure, default 0)
    """
    lut = _load(path, design_src)
    with interpret():  # one query: the kernels' Python source, no numba start-up
        _query(lut, force, pressure, strain, moment, length, phi, clamp, as_json)


def _query(lut, force, pressure, strain, moment, length, phi, clamp, as_json):
    given = {k for k, v in dict(force=force, pressure=pressure, strain=strain, moment=moment, length=length,
                                phi=phi).items() if v is not None}
    if given == {"force", "pressure"}:
        q, name, unit = lut.strain(force, pressure, clamp), "strain", ""
    elif given == {"force", "strain"}:
        q, name, unit = lut.pressure(force, strain, clamp), "pressure_Pa", "Pa"
    elif given == {"strain", "pressure"}:
        q, name, unit = lut.force(strain, pressure, clamp), "force_N", "N"
    elif given in ({"moment", "length"}, {"moment", "length", "pressure"}):
        q, name, unit = lut.phi(moment, length, pressure or 0.0, clamp), "phi_rad", "rad"
    elif given in ({"phi", "length"}, {"phi", "length", "pressure"}):
        q, name, unit = lut.moment(phi, length, pressure or 0.0, clamp), "moment_Nm", "N m"
    else:
        raise click.UsageError(
            "give one of: --force and --pressure; --force and --strain; --strain and --pressure; "
            "--moment and --length [--pressure]; --phi and --length [--pressure]"
            + (f" (got: {', '.join('--' + g for g in sorted(given))})" if given else "")
        )
    value, inside, operating = float(q.value), bool(q.inside), bool(q.in_operating_range)
    if not operating:
        lo, hi = lut.operating_strain_range
        eps = {"strain": value, "force_N": strain, "pressure_Pa": strain}.get(name)
        if eps is None:  # a bending query: the initial strain of --length
            what = f"initial strain {length / lut.meta['design']['l0_m'] - 1:.6g} (--length)"
        else:
            what = f"strain {eps:.6g}"
        click.echo(f"warning: {what} is outside the design's operating range [{lo:g}, {hi:g}] "
                   f"(design {lut.design_name!r}: strain_min, strain_max); the table extends beyond it", err=True)
    if as_json:
        click.echo(json.dumps({name: value, "inside": inside, "in_operating_range": operating}))
    else:
        click.echo(f"{name.rsplit('_', 1)[0] if unit else name} = {value:.9g}{' ' + unit if unit else ''}"
                   f"{'' if inside else '  (outside the table: clamped)'}")


__all__ = ["command", "Quantity"]
