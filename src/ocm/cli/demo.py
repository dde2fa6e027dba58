"""`ocm demo`: the paper's pipeline, into one folder.

Actuator model (the literal Table 1 design ``paper``) -> lookup tables (``paper`` and the
calibrated ``paper_fit``) -> manipulator workspace and experiments on the digital twin (the
calibrated ``paper_fit`` robot, in the paper's 0-30 kPa regime) -> a Markdown report
(``OUT/report.md``) with a Table-2-style comparison and plots.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import click

from ocm.actuator import Actuator, info
from ocm.cli.actuator import write_curves
from ocm.cli.values import SEED
from ocm.design import PAPER, PAPER_FIT

PAPER_ROM = {"extent_mm": [160, 160, 80], "l_max_mm": 157.79, "theta_max_rad": 0.788}


def _pipeline_section(act_info: dict, fit_info: dict, lut_summary: str, rom: dict, t: dict) -> list[str]:
    """Report lines for the stages before the experiments."""
    bf = act_info["blocked_force_N"]
    bff = fit_info["blocked_force_N"]
    ext = ", ".join(f"{v * 1e3:.1f}" for v in rom["extent_m"])
    return [
        "## Actuator, lookup tables, workspace",
        "",
        f"Design `paper` (Table 1): h_max = {act_info['h_max_m'] * 1e3:.2f} mm per layer, "
        f"eps* = {act_info['eps_star']:.3f}, "
        f"rest volume {act_info['rest_volume_m3'] * 1e6:.2f} cm^3, "
        f"effective area {act_info['effective_area_m2'] * 1e6:.0f} mm^2, "
        f"blocked force {bf['10000']:.1f} / {bf['20000']:.1f} / {bf['30000']:.1f} N at 10 / 20 / 30 kPa "
        f"({t['actuator']:.1f} s). Design `paper_fit` (the same pattern, k_b and k_h fitted to the robot's "
        f"workspace): axial stiffness at rest {fit_info['axial_stiffness_at_rest_N_per_m']:.0f} N/m "
        f"(`paper`: {act_info['axial_stiffness_at_rest_N_per_m']:.0f} N/m), "
        f"blocked force {bff['10000']:.1f} / {bff['20000']:.1f} / "
        f"{bff['30000']:.1f} N.",
        "",
        "![axial](actuator/axial.png)",
        "![bending](actuator/bending.png)",
        "![volume](actuator/volume.png)",
        "![backbone](actuator/backbone.png)",
        "",
        "Lookup table `lut/paper.npz` (built once per machine at install, `python -m ocm.warm`):",
        "",
        "```",
        lut_summary.strip(),
        "```",
        "",
        f"Workspace of the `paper_fit` robot over the paper's 16^3 grid (0-30 kPa, 2 kPa steps), no payload, "
        f"{rom['n_distinct']} distinct tool positions ({t['workspace']:.1f} s): "
        f"extent {ext} mm (paper {' x '.join(map(str, PAPER_ROM['extent_mm']))} mm), "
        f"l_max = {rom['l_max_m'] * 1e3:.1f} mm (eq. 40; the paper prints {PAPER_ROM['l_max_mm']} mm, eq. 40 on "
        f"its box gives 240 mm), "
        f"theta_max = {rom['theta_max_rad']:.3f} rad (paper {PAPER_ROM['theta_max_rad']} rad), "
        f"{rom['saturated_fraction'] * 100:.1f} % of the points at a strain limit (docs/model.md section 7 "
        f"explains the differences).",
        "",
        "![workspace](workspace/workspace.png)",
        "",
    ]


def actuator_step(out: Path) -> tuple[dict, dict, float]:
    """Step 1: the actuator model's figures (Table 1's ``paper``) and both designs' info.
    Returns (info of ``paper``, info of ``paper_fit``, seconds)."""
    t0 = time.perf_counter()
    act = Actuator(PAPER)
    act_info = info(act)
    fit_info = info(Actuator(PAPER_FIT))
    (out / "actuator_info.json").write_text(json.dumps({"paper": act_info, "paper_fit": fit_info}, indent=2))
    write_curves(act, out / "actuator")
    return act_info, fit_info, time.perf_counter() - t0


def workspace_step(out: Path) -> tuple[dict, float]:
    """Step 3: the ``paper_fit`` robot's workspace over the paper's 16^3 pressure grid.
    Returns (rom.json's figures plus ``n_distinct``, seconds)."""
    import numpy as np

    from ocm.lut import default_lut
    from ocm.robot.model import Robot
    from ocm.robot.workspace import sweep, write

    t0 = time.perf_counter()
    ws = sweep(Robot("paper_fit", lut=default_lut(PAPER_FIT, progress=False)))
    rom = write(ws, out / "workspace")
    rom["n_distinct"] = int(len(np.unique(np.round(ws.position, 7), axis=0)))
    return rom, time.perf_counter() - t0


def _workers() -> int:
    """Processes of the demo: the CPUs this process may use, 2 to 4."""
    return max(2, min(4, len(os.sched_getaffinity(0))))


@click.command("demo")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), default=Path("out"), show_default=True)
@click.option("--seed", type=SEED, default=0, show_default=True, help="Seed of the digital twin.")
@click.option("--quick", is_flag=True, help="Shorter experiments (a smoke run).")
def command(out: Path, seed: int, quick: bool) -> None:
    """Run the whole pipeline (Table 1's `paper` OCM, the calibrated `paper_fit` robot) into OUT.

    The steps run side by side in worker processes (the CPUs this process may use, 2 to 4); the
    lookup tables come from the cache that `python -m ocm.warm` fills at install.

    Example: ocm demo --out out
    """
    from ocm.experiments import finish_experiments, submit_experiments, worker_pool
    from ocm.lut import default_lut
    from ocm.viewer import views

    out.mkdir(parents=True, exist_ok=True)
    t = {}
    t_start = time.perf_counter()
    workers = _workers()
    click.echo(f"ocm demo: {workers} worker processes")
    with worker_pool(workers) as pool:
        f_act = pool.submit(actuator_step, out)
        futures = submit_experiments(pool, out / "experiments", seed, quick)
        f_ws = pool.submit(workspace_step, out)
        f_views = pool.submit(views.export_static, out / "views")

        t0 = time.perf_counter()
        lut = default_lut(PAPER, progress=False)  # built at install (python -m ocm.warm), cached
        (out / "lut").mkdir(exist_ok=True)
        lut.save(out / "lut" / "paper.npz")
        default_lut(PAPER_FIT, progress=False).save(out / "lut" / "paper_fit.npz")
        t["lut"] = time.perf_counter() - t0
        act_info, fit_info, t["actuator"] = f_act.result()
        click.echo(f"[1/4] actuator model: info and curves in {out / 'actuator'} ({t['actuator']:.1f} s)")
        click.echo(f"[2/4] lookup tables: {out / 'lut'} (paper, paper_fit, from the cache) ({t['lut']:.1f} s)")
        rom, t["workspace"] = f_ws.result()
        click.echo(f"[3/4] workspace: {out / 'workspace'} ({t['workspace']:.1f} s)")
        results = finish_experiments(out, out / "experiments", futures, t_start)
        runtimes = {k: results[k]["runtime_s"] for k in results if k != "runtime_s"}  # wall s in its worker
        t["experiments"] = sum(runtimes.values())
        click.echo(f"[4/4] experiments on the digital twin: {out / 'experiments'} ({t['experiments']:.1f} s of "
                   f"work, done {time.perf_counter() - t_start:.1f} s after the start)")

    report = out / "report.md"
    head, _, rest = report.read_text().partition("## Table 2, side by side")
    rest = "## Table 2, side by side" + rest
    section = _pipeline_section(act_info, fit_info, lut.summary(), rom, t)
    report.write_text(head + "\n".join(section) + "\n" + rest)
    t0 = time.perf_counter()  # the 3-D views linked from the report (the pose and the OCM made in a worker)
    v = views.add_to_report(report, out / "experiments", out / "views", static=f_views.result())
    t["views_after_experiments"] = time.perf_counter() - t0
    click.echo(f"views: {views.summary(v)}; {t['views_after_experiments']:.1f} s after the experiments")
    t["wall"] = time.perf_counter() - t_start
    each = {k: round(v, 2) for k, v in runtimes.items()}
    (out / "demo_metrics.json").write_text(json.dumps({"timings_s": t, "experiments_s": each, "workers": workers,
                                                       "rom": rom}, indent=2))
    click.echo(f"report: {report} (total {t['wall']:.1f} s wall, {workers} processes)")
