"""`ocm experiment rom|triangle|circle|points|load-ramp|all`: the paper's experiments (Fig. 7,
Table 2) on the digital twin, each writing CSV logs, a metrics JSON and plots."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import click

from ocm.cli.out import out_dir
from ocm.cli.values import SEED, NonNegative

#: the twin's truth model (ocm.twin.plant.PLANTS; click names the flag and the choices on a bad value)
PLANT = click.option("--plant", type=click.Choice(["quasi-static", "dynamic", "stack"]), default="quasi-static",
                     show_default=True,
                     help="The twin's truth model (docs/model.md section 11); under `all`, for the five paper "
                          "experiments (max-load runs on the per-layer model, pick-place on its two-segment truth).")


def _options(f):
    for opt in reversed([
        out_dir("CSV logs, a metrics JSON, PNG plots", default=Path("out/experiments"), show_default=True,
                help="Folder for the experiment's CSV logs, NAME_metrics.json and plots (`ocm report --out DIR` "
                     "reads them there)."),
        click.option("--seed", type=SEED, default=0, show_default=True, help="Twin seed (mismatch, noise, targets)."),
        click.option("--robot", default="paper_fit", show_default=True, metavar="NAME|FILE",
                     help="Robot config (built-in name or TOML file)."),
        click.option("--quick", is_flag=True, help="Shorter runs (1 cycle, 4 targets, 8^3 sweep, short ramp)."),
        click.option("--kp", type=NonNegative(), default=None, help="Proportional gain, all axes (default 0.4)."),
        click.option("--ki", type=NonNegative("1/s"), default=None, help="Integral gain 1/s, all axes (default 6)."),
        click.option("--kd", type=NonNegative("s"), default=None, help="Derivative gain s, all axes (default 0.05)."),
        click.option("--lead", type=NonNegative("s"), default=None, help="Feed-forward lead in s (default 0.2)."),
        click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON."),
        click.option("--view", is_flag=True,
                     help="Stream the running loop to a 3-D viewer on 127.0.0.1:8765 (its newest tick, 30 times a "
                          "second of wall time: the twin runs faster than real time)."),
        PLANT,
    ]):
        f = opt(f)
    return f


def _setup(seed, robot, kp, ki, kd, lead, plant="quasi-static"):
    from ocm.experiments import common
    from ocm.twin.plant import TwinConfig

    g = common.GAINS
    changes = {k: (v,) * 3 for k, v in (("kp", kp), ("ki", ki), ("kd", kd)) if v is not None}
    settings = {"gains": dataclasses.replace(g, **changes) if changes else g}
    if lead is not None:
        settings["lead_s"] = lead
    return common.twin_setup(robot, seed, TwinConfig(plant=plant), **settings)


#: Unit suffix of a metrics key -> (factor, unit) of its value on screen.
DISPLAY = {"_m": (1e3, "mm"), "_rad": (1.0, "rad"), "_s": (1.0, "s"), "_pct": (1.0, "%"), "_N": (1.0, "N")}
SHOWN = ("rmse", "orientation", "force", "mean_", "max_", "rise_", "settling_")


def shown(key: str, value) -> str | None:
    """A metric for the screen, ``name = value unit`` with the key's unit suffix (SI) replaced by the
    unit shown (lengths in mm): ``rmse_open_loop_m`` 0.0052 -> ``rmse_open_loop = 5.200 mm``."""
    for suffix, (factor, unit) in DISPLAY.items():
        if key.endswith(suffix) and isinstance(value, float):
            relative = " (relative)" if suffix == "_pct" else ""  # beside the same metric in mm or N
            return f"{key[:-len(suffix)]}{relative} = {value * factor:.4g} {unit}"
    return None


def _print(name, metrics, out, as_json):
    if as_json:
        from ocm.experiments.common import jsonable

        click.echo(json.dumps(jsonable(metrics), indent=2, sort_keys=True))
        return
    click.echo(f"{name}: outputs in {out} (metrics in SI: {name}_metrics.json)")
    for k in sorted(metrics):
        line = shown(k, metrics[k]) if k.startswith(SHOWN) else None
        if line:
            click.echo(f"  {line}")
    for k, v in metrics.get("status", {}).items():
        if v != "completed":
            click.echo(f"  {k}: {v}")


@click.group("experiment")
def command() -> None:
    """The paper's experiments on the digital twin (Fig. 7, Table 2)."""


def _make(name, doc):
    @command.command(name.replace("_", "-"), help=doc)
    @_options
    def cmd(out, seed, robot, quick, kp, ki, kd, lead, as_json, view, plant):
        from ocm.experiments import run_experiment

        setup = _setup(seed, robot, kp, ki, kd, lead, plant)
        if view:
            from ocm.viewer import live

            proc, stream, url = live.start_viewer(robot)
            click.echo(f"live view: {url}")
            setup.make_plant = live.viewed(setup.make_plant, stream)
        try:
            _print(name, run_experiment(name, setup, out, seed, quick), out, as_json)
        finally:
            if view:
                live.stop_viewer(proc, stream)

    return cmd


_make("rom", "16^3 pressure sweep: model estimate vs measured tool pose (eqs. 40-43).\n\n"
             "Example: ocm experiment rom --out out/experiments")
_make("triangle", "Triangle on the z = -220 mm plane, 10 s per cycle, open vs closed loop.\n\n"
                  "Example: ocm experiment triangle --kp 0.4 --ki 6")
_make("circle", "Circle on the z = -220 mm plane, 10 s per cycle, open vs closed loop.\n\n"
                "Example: ocm experiment circle --quick")
_make("points", "10 random reachable targets with a 250 g payload, 10 s each; rise and settling times.\n\n"
                "Example: ocm experiment points --seed 3")
_make("load_ramp", "Hold the orientation while the tool load rises 0.75 -> 1.80 N over 25 s; force estimate.\n\n"
                   "Example: ocm experiment load-ramp")

from ocm.cli.max_load import max_load_cmd  # noqa: E402 (the vacuum lifting test: its own module)

command.add_command(max_load_cmd)
from ocm.cli.pick_place import pick_place_cmd  # noqa: E402 (the two-segment pick-and-place: its own module)

command.add_command(pick_place_cmd)


@command.command("all")
@out_dir("every experiment's files and report.md", default=Path("out/experiments"), show_default=True,
         help="Folder for every experiment's files and report.md.")
@click.option("--seed", type=SEED, default=0, show_default=True)
@click.option("--quick", is_flag=True, help="Shorter runs.")
@PLANT
def all_cmd(out, seed, quick, plant):
    """Every experiment, max-load and pick-place on the twin, then the report.

    Example: ocm experiment all --plant dynamic --out out
    """
    from ocm.experiments import run_all_experiments

    res = run_all_experiments(out, seed, quick, experiments_dir=out, plant=plant)
    for name, m in res.items():
        if isinstance(m, dict):
            parts = [shown(k, m[k]) for k in ("rmse_open_loop_m", "rmse_closed_loop_m", "rmse_position_m")
                     if isinstance(m.get(k), float)]
            if name == "pick_place":
                parts = [f"mean step error {k.replace('_', ' ')} = {m[k]['mean_position_error_m'] * 1e3:.2f} mm, "
                         f"grasp {'held' if m[k]['grasp_success'] else 'failed'}" for k in ("open_loop", "closed_loop")]
            elif name == "ocm":
                parts = [shown(k, m[k]) for k in ("force_error_pct", "moment_error_pct")]
            elif name == "max_load":
                parts = [f"{m['max_payload_at_deepest_N']:.1f} N lifted at {-min(m['vacuum_Pa']) / 1e3:g} kPa "
                         f"(Table 3: {m['paper_table3_payload_N']:g} N)"]
            click.echo(f"{name}: {', '.join(parts)} ({m['runtime_s']:.1f} s)")
    click.echo(f"report: {out / 'report.md'} (total {res['runtime_s']:.1f} s)")
