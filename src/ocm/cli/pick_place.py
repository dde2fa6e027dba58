"""`ocm experiment pick-place`: the two-segment robot's five-step pick-and-place (Fig. 8D-F)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ocm.cli.out import out_dir
from ocm.cli.values import SEED, floats


@click.command("pick-place")
@click.option("--robot", default="two_segment_gripper_fit", show_default=True, metavar="NAME|FILE",
              help="A two-segment robot: built-in name or robot TOML file.")
@click.option("--seed", type=SEED, default=0, show_default=True, help="Twin seed (mismatch draws, noise).")
@click.option("--step-time", "step_s", type=float, default=5.0, show_default=True, metavar="S",
              help="Duration of each of the five steps (s).")
@click.option("--object", "obj", default="sphere:0.03", show_default=True, metavar="sphere:DIAMETER_m",
              help="The object to pick.")
@click.option("--mass", type=float, default=0.05, show_default=True, metavar="KG", help="Object mass (kg).")
@click.option("--friction", type=float, default=0.5, show_default=True, metavar="MU", help="Finger friction.")
@click.option("--object-at", default=None, metavar="X,Y,Z",
              help="Object position in the world (m); default: the built-in predefined position.")
@out_dir("pick_place.json, pick_place_*.csv, pick_place.png", default=Path("out/experiments"), show_default=True,
        help="Folder for pick_place.json, pick_place_*.csv, pick_place.png (`ocm report --out DIR` reads them "
             "there).")
@click.option("--serial", is_flag=True,
              help="Run both through the emulator over pseudo-terminals (board + 2 IMUs, a serial rig), in real time.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON.")
def pick_place_cmd(robot, seed, step_s, obj, mass, friction, object_at, out, serial, as_json):
    """Five-step pick-and-place on the chain twin, open and closed loop, metrics per step (Fig. 8D-F).

    Example: ocm experiment pick-place --out out/pick_place
    """
    from ocm.errors import RangeError
    from ocm.experiments.pick_place import grasp_span, run_experiment_pick_place

    shape, _, d = obj.partition(":")
    try:
        diameter = float(d)
    except ValueError:
        raise click.BadParameter(f"{obj!r}: expected sphere:DIAMETER_m", param_hint="--object") from None
    if shape != "sphere" or not (0 < diameter < 1):
        raise click.BadParameter(f"{obj!r}: expected sphere:DIAMETER_m with 0 < D < 1 m", param_hint="--object")
    if not (step_s == step_s and 0.5 <= step_s <= 120):
        raise click.BadParameter(f"{step_s!r} s: must be in [0.5, 120] s", param_hint="--step-time")
    if not (mass == mass and 0 <= mass <= 100):
        raise click.BadParameter(f"{mass!r} kg: must be in [0, 100] kg", param_hint="--mass")
    if not (friction == friction and 0 < friction <= 10):
        raise click.BadParameter(f"{friction!r}: must be in (0, 10]", param_hint="--friction")
    lo, hi = grasp_span()
    if not lo < diameter < hi:
        raise click.BadParameter(f"{obj!r}: a {diameter * 1e3:.4g} mm sphere is outside the gripper's span "
                                 f"({lo * 1e3:.4g}, {hi * 1e3:.4g}) mm (larger ones do not fit between the open "
                                 "fingers, smaller ones are not reached at the gripper's largest pressure)",
                                 param_hint="--object")
    at = None
    if object_at is not None:
        at = floats(object_at, "--object-at", 3)
    try:
        m = run_experiment_pick_place(out, robot, seed, step_s, diameter=diameter, mass=mass, mu=friction,
                                      object_position=at, serial=serial)
    except RangeError as exc:
        hint = ("--object-at places the object, the steps are offsets from it; --mass loads steps 4-5; --robot"
                if str(exc).startswith("step ") else "--robot, --object-at" if str(exc).startswith("robot ")
                else "--robot, --mass, --friction, --object")
        raise RangeError(f"{exc.message} ({hint})") from None
    if as_json:
        click.echo(json.dumps(m, indent=2))
        return
    click.echo(f"pick-place ({m['closed_loop']['robot']}, truth: {m['closed_loop']['truth']}); outputs in {out}")
    for key in ("open_loop", "closed_loop"):
        r = m[key]
        errs = ", ".join(f"{s['position_error_m'] * 1e3:.2f}" for s in r["steps"])
        click.echo(f"  {key.replace('_', ' ')}: step errors {errs} mm; grasp "
                   f"{'held' if r['grasp_success'] else 'FAILED'}; "
                   f"{r['duration_s']:.0f} s task in {r['runtime_s']:.1f} s")
        if r["status"] != "completed":
            click.echo(f"  {key.replace('_', ' ')}: {r['status']}")
