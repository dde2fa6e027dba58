"""The fixed menu of what a sweep computes at each point: each item calls the library function
that owns the figure (one source per equation) and returns named SI values.

=============  ======================================================================
item           columns (and the function they come from)
=============  ======================================================================
``actuator``   h_max_m, eps_star, rest_volume_m3, effective_area_m2,
               axial_stiffness_at_rest_N_per_m, blocked_force_{10,20,30}kPa_N
               (:func:`ocm.actuator.info`, the ``ocm actuator info --json`` object)
``lut``        lut_force_err_N, lut_strain_err, lut_moment_err_Nm, lut_phi_err_rad,
               lut_selfcheck_ok, lut_notes: the self-check of the point's LUT on the
               spec's ``[lut]`` grid (:func:`ocm.lut.cached_lut`, built or read from the cache)
``workspace``  extent_{x,y,z}_m, l_max_m (eq. 40), theta_max_rad, saturated_fraction
               (:func:`ocm.robot.workspace.sweep` on the spec's ``[workspace]`` grid)
``squirm``     squirm_pressure_Pa (null if still stable at the highest pressure),
               stack_eigenvalue_at_max_N_per_m, stack_fold_margin_at_max_rad: the full N-layer
               model (:func:`ocm.stack.squirm_pressure`, :class:`ocm.stack.Stack`) at the spec's
               ``[squirm]`` strain, and its state at ``max_pressure_Pa``
``payload``    payload_capacity_kg: the largest payload the straight robot holds within
               the strain limits at some pressure of its range (bisection on
               :meth:`ocm.robot.model.Robot.check_hold`)
``experiment`` twin_seed, rmse_open_loop_m, rmse_closed_loop_m, experiment_metrics_json (every
               metric, JSON): :func:`ocm.experiments.run_experiment` of the spec's
               ``[experiment]`` on the digital twin of the point's robot (twin seed: the point's
               ``seed`` axis, else the spec's seed; the twin's truth is its own model with the
               mismatch it draws from that seed, not the controller's model; the mismatch and
               noise axes set the twin's :class:`ocm.twin.plant.TwinConfig`). The loop's
               deadline-miss counts are left out (wall clock); a loop that trips on its deadline
               (20 overruns in a row, a loaded machine) says so in the metrics' status
=============  ======================================================================

A point that raises records ``error`` = "ExceptionType: message" in its row and nulls in the
item columns; the sweep goes on.
"""

from __future__ import annotations

import tempfile
import time
import traceback
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from ocm import threads
from ocm.errors import RangeError

#: pressures of the blocked-force columns (Pa): those of :func:`ocm.actuator.info`
BLOCKED_PRESSURES = (10_000, 20_000, 30_000)


@dataclass
class Context:
    """What a menu item sees: the sweep and the point (designs and robots built on first use)."""

    sweep: object  # ocm.sweep.spec.Sweep
    point: object  # ocm.sweep.spec.Point

    @cached_property
    def design(self):
        return self.sweep.design_of(self.point)

    def lut(self, design):
        from ocm.lut import cached_lut

        return cached_lut(design, self.sweep.spec.lut, progress=False, quiet=True)

    @cached_property
    def robot_config(self):
        """The point's robot: its keys, and the point's design on every segment when the spec names
        a design or has design axes (else the robot's own designs)."""
        from ocm.design import design_to_toml
        from ocm.robot.config import make_robot

        data = self.sweep.robot_data(self.point)
        if not self.sweep.replaces_design(self.point):
            return make_robot(data)  # the robot's own designs
        with tempfile.TemporaryDirectory() as tmp:  # a segment names its design by built-in or file
            path = Path(tmp) / "design.toml"
            path.write_text(design_to_toml(self.design))
            for seg in data["segments"]:
                seg["design"] = str(path)
            return make_robot(data)  # loads (and keeps) the design while the file exists

    @cached_property
    def robot(self):
        """The point's :class:`ocm.robot.model.Robot` (LUTs on the spec's grid)."""
        from ocm.robot.model import Robot

        return Robot(self.robot_config, lut=self.lut)


def actuator_item(ctx: Context) -> dict:
    from ocm.actuator import Actuator, info

    d = info(Actuator(ctx.design))
    keys = ("h_max_m", "eps_star", "rest_volume_m3", "effective_area_m2", "axial_stiffness_at_rest_N_per_m")
    row = {k: d[k] for k in keys}  # the names of `ocm actuator info --json`
    for p in BLOCKED_PRESSURES:
        row[f"blocked_force_{p // 1000}kPa_N"] = d["blocked_force_N"][str(p)]
    return row


def lut_item(ctx: Context) -> dict:
    from ocm.lut import TOLERANCES

    lut = ctx.lut(ctx.design)
    chk = lut.meta.get("selfcheck", {})
    row = {f"lut_{k}": chk.get(k) for k in TOLERANCES}
    row["lut_selfcheck_ok"] = all(v <= TOLERANCES[k] for k, v in chk.items())
    row["lut_notes"] = len(lut.meta.get("notes", []))
    return row


def workspace_item(ctx: Context) -> dict:
    from ocm.robot import workspace as ws

    robot, opt = ctx.robot, ctx.sweep.spec.workspace
    grid = ws.pressure_grid(robot.K, robot.p_min, min(opt.max_pressure_Pa, robot.p_max), opt.step_Pa)
    rom = ws.sweep(robot, grid, payload_kg=opt.payload_kg).rom()
    ex, ey, ez = rom["extent_m"]
    return {"extent_x_m": ex, "extent_y_m": ey, "extent_z_m": ez, "l_max_m": rom["l_max_m"],
            "theta_max_rad": rom["theta_max_rad"], "saturated_fraction": rom["saturated_fraction"]}


def squirm_item(ctx: Context) -> dict:
    from ocm.stack import Stack, squirm_pressure

    opt, design = ctx.sweep.spec.squirm, ctx.design
    stack, length = Stack(design), design.l0_m * (1.0 + opt.strain)
    top = stack.solve(length, opt.max_pressure_Pa)
    return {"squirm_pressure_Pa": squirm_pressure(stack, length, opt.max_pressure_Pa, opt.resolution_Pa),
            "stack_eigenvalue_at_max_N_per_m": stack.stability(top), "stack_fold_margin_at_max_rad": top.fold_margin}


def payload_item(ctx: Context) -> dict:
    robot, opt = ctx.robot, ctx.sweep.spec.payload

    def holds(m: float) -> bool:
        try:
            robot.check_hold(float(m))
        except RangeError:
            return False
        return True

    if not holds(0.0):
        return {"payload_capacity_kg": 0.0}
    if holds(opt.max_kg):
        raise RangeError(f"payload capacity above payload.max_kg = {opt.max_kg:g} kg: raise it in the spec")
    lo, hi = 0.0, opt.max_kg
    while hi - lo > opt.resolution_kg:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    return {"payload_capacity_kg": lo}


#: experiment metrics measured on the wall clock (they depend on the machine, not the point): left out
WALL_CLOCK_METRICS = ("deadline_misses", "runtime")


def experiment_item(ctx: Context) -> dict:
    import json

    from ocm.experiments import run_experiment, twin_setup
    from ocm.experiments.common import jsonable

    opt = ctx.sweep.spec.experiment
    seed = int(ctx.point.values.get("seed", ctx.sweep.spec.seed))
    setup = twin_setup(ctx.robot_config, seed, config=ctx.sweep.twin_config(ctx.point))
    with tempfile.TemporaryDirectory() as tmp:  # the experiment's own logs are not kept (nor its plots drawn)
        m = run_experiment(opt.name, setup, tmp, seed=seed, quick=opt.quick, plot=False)
    m = {k: v for k, v in m.items() if not k.startswith(WALL_CLOCK_METRICS)}
    return {"twin_seed": seed, "rmse_open_loop_m": m.get("rmse_open_loop_m"),
            "rmse_closed_loop_m": m.get("rmse_closed_loop_m"),
            "experiment_metrics_json": json.dumps(jsonable(m), sort_keys=True)}


@dataclass(frozen=True)
class Item:
    run: object  # Context -> dict of columns
    columns: dict  # column name -> pyarrow type


_F = pa.float64()
MENU: dict[str, Item] = {
    "actuator": Item(actuator_item, {
        "h_max_m": _F, "eps_star": _F, "rest_volume_m3": _F, "effective_area_m2": _F,
        "axial_stiffness_at_rest_N_per_m": _F, **{f"blocked_force_{p // 1000}kPa_N": _F for p in BLOCKED_PRESSURES}}),
    "lut": Item(lut_item, {"lut_force_err_N": _F, "lut_strain_err": _F, "lut_moment_err_Nm": _F,
                           "lut_phi_err_rad": _F, "lut_selfcheck_ok": pa.bool_(), "lut_notes": pa.int64()}),
    "workspace": Item(workspace_item, {"extent_x_m": _F, "extent_y_m": _F, "extent_z_m": _F, "l_max_m": _F,
                                       "theta_max_rad": _F, "saturated_fraction": _F}),
    "squirm": Item(squirm_item, {"squirm_pressure_Pa": _F, "stack_eigenvalue_at_max_N_per_m": _F,
                                 "stack_fold_margin_at_max_rad": _F}),
    "payload": Item(payload_item, {"payload_capacity_kg": _F}),
    "experiment": Item(experiment_item, {"twin_seed": pa.int64(), "rmse_open_loop_m": _F, "rmse_closed_loop_m": _F,
                                         "experiment_metrics_json": pa.string()}),
}


def run_point(sweep, point) -> dict:
    """One row: the point's index and axis values, every item's columns (null where the item
    raised), ``error`` (None if no item raised, else each item's error) and ``elapsed_s`` (wall time
    of the point, the one column that is not a result)."""
    t0 = time.perf_counter()
    row = {"point": point.index, **point.values}
    ctx = Context(sweep, point)
    errors = []
    for name in sweep.spec.compute:
        item = MENU[name]
        try:
            with threads.serial():  # one thread per point: the workers are the parallelism
                values = item.run(ctx)
        except Exception as exc:  # recorded in the row: one failing point never stops a sweep
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            errors.append(f"{name}: {type(exc).__name__}: {exc} ({Path(frame.filename).name}:{frame.lineno})")
            values = {}
        row.update({c: _plain(values.get(c)) for c in item.columns})
    row["error"] = "; ".join(errors) or None
    row["elapsed_s"] = time.perf_counter() - t0
    return row


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v
