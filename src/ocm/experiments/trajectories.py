"""Trajectory tracking (paper Fig. 7B-D, Table 2): a triangle and a circle on a horizontal
plane, 10 s per cycle, open loop (inverse model only) against closed loop (PD on the sensors).

The paper's plane is "z = -100 mm" in its prototype's frame, whose origin it does not give;
its reduced range of motion spans z = 70..140 mm, so the plane lies 0.43 of the way down that
range. The calibrated robot's (``paper_fit``) tool point hangs 191..257 mm below the base over
0-30 kPa, so the plane sits at the same relative depth, z = -220 mm in the world (base) frame,
next to the depth where the reachable section is widest (a 52 mm circle fits inside 0.5-29 kPa;
docs/model.md section 8). Shapes are centred on the axis: a circle of radius 40 mm and an
equilateral triangle of circumradius 45 mm, one corner on +y (about half the 160 mm workspace
across, as in Fig. 7B/C), both traversed at constant speed. The robot first moves from rest to
the start point (2 s) and holds (1 s); the RMSE is over the cycles only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocm.control.reference import positions_to_su
from ocm.experiments import common, plots
from ocm.metrics import rmse
from ocm.twin.mechanics import LoadSchedule

PLANE_Z_M = -0.220
CIRCLE_RADIUS_M = 0.040
TRIANGLE_RADIUS_M = 0.045
PERIOD_S = 10.0
PAPER = {"triangle": {"rmse_open_loop_m": 15.30e-3, "rmse_closed_loop_m": 7.22e-3},
         "circle": {"rmse_open_loop_m": 7.62e-3, "rmse_closed_loop_m": 5.54e-3}}


def circle(t, radius=CIRCLE_RADIUS_M, z=PLANE_Z_M, period=PERIOD_S, center=(0.0, 0.0)) -> np.ndarray:
    """Tool positions (N, 3) (m) on a circle, counter-clockwise from +x, one turn per ``period`` (s)."""
    a = 2 * np.pi * np.asarray(t, float) / period
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a), np.full_like(a, z)], -1)


def triangle(t, radius=TRIANGLE_RADIUS_M, z=PLANE_Z_M, period=PERIOD_S, center=(0.0, 0.0)) -> np.ndarray:
    """Tool positions (N, 3) (m) on an equilateral triangle of circumradius ``radius``, corners at
    90, 210 and 330 degrees, at constant speed, one lap per ``period`` (s)."""
    ang = np.deg2rad([90.0, 210.0, 330.0, 450.0])
    corners = np.stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)], -1)
    s = 3.0 * (np.asarray(t, float) / period % 1.0)
    k = np.minimum(s.astype(int), 2)
    f = (s - k)[:, None]
    xy = corners[k] + f * (corners[k + 1] - corners[k])
    return np.concatenate([xy, np.full((xy.shape[0], 1), z)], -1)


SHAPES = {"triangle": triangle, "circle": circle}


def run_trajectory(setup, shape: str, out_dir, cycles: int = 3, plane_z_m: float = PLANE_Z_M, size_m=None,
                   plot: bool = True) -> dict:
    """Run one trajectory open and closed loop on ``setup``'s plants; writes logs, metrics, plots (unless
    not ``plot``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fn = SHAPES[shape]
    size = size_m or (CIRCLE_RADIUS_M if shape == "circle" else TRIANGLE_RADIUS_M)
    dt = setup.dt
    t_main = np.arange(int(round(cycles * PERIOD_S / dt))) * dt
    xyz = fn(t_main, size, plane_z_m)
    su_main = positions_to_su(setup.model, t_main, xyz, f"{shape} trajectory")
    t, su, start = common.with_approach(t_main, su_main, common.rest_su(setup.model), dt=dt)
    ref = common.build_reference(setup, t, su, what=f"{shape} trajectory")
    runs = common.run_controllers(setup, ref, LoadSchedule.constant())
    metrics = {
        "experiment": shape, "source": setup.source, "position_source": common.position_source(runs),
        "status": common.status_of(runs), "cycles": cycles, "period_s": PERIOD_S, "plane_z_m": plane_z_m,
        "size_m": size, "lead_s": setup.lead_s, "gains": setup.gains.to_json(),
        "paper": PAPER[shape],
    }
    for name, r in runs.items():
        metrics[f"rmse_{name}_m"] = common.position_rmse(r, ref, start)
        n = r.log["t"].size
        if r.result.completed:
            metrics[f"rmse_z_{name}_m"] = rmse(r.position[start:n, 2], ref.position[start:n, 2])
            err = np.linalg.norm(r.position[start:n] - ref.position[start:n], axis=1)
            metrics[f"max_error_{name}_m"] = float(np.max(err))
        metrics[f"deadline_misses_{name}"] = r.result.deadline_misses
        common.write_log(out / f"{shape}_{name}.csv", r, ref)
    common.write_metrics(out / f"{shape}_metrics.json", metrics)
    if plot:
        plots.trajectory(out / f"{shape}_xy.png", shape, ref, runs, start, setup.source)
        plots.z_and_pressures(out / f"{shape}_z_pressures.png", shape, ref, runs, setup.source)
    return metrics

