"""Position control with a payload (paper Fig. 7E-F, Table 2): 10 random reachable targets,
10 s each, with 250 g hanging at the tool point, open loop against closed loop.

Targets are drawn from the experiment's seed as configurations (bending angle 0.05..0.45 rad,
any direction, backbone length 5..50 mm above the loaded rest length) and kept only where the
controller's model reaches them with every pressure at least ``margin_Pa`` inside the limits:
reachable by construction. The reference steps from target to target, each given when its window starts (no feed-forward
lead: a target is not known in advance); both controllers know the payload.
Per target: the RMS error over the last ``steady_s`` of its window (the reported RMSE pools
these samples), and rise (10-90 %) and settling (5 % band) times of the step from where the
tool was when the target changed to where it settled (its mean over the last ``steady_s``;
the accuracy is the RMSE's business) (:func:`ocm.metrics.step_response_times`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ocm.errors import RangeError
from ocm.experiments import common, plots
from ocm.metrics import step_response_times
from ocm.twin.mechanics import LoadSchedule

PAYLOAD_KG = 0.250
WINDOW_S = 10.0
STEADY_S = 2.0
PAPER = {"rmse_open_loop_m": 14.29e-3, "rmse_closed_loop_m": 5.86e-3, "rise_time_s": 3.48, "settling_time_s": 7.32,
         "axis_error_closed_loop_m": [5.6e-3, 4.7e-3, 7.3e-3]}


def random_targets(setup, n: int, rng: np.random.Generator, payload_kg: float = PAYLOAD_KG, margin_Pa: float = 300.0):
    """(n, 3) configurations reachable by the model with every pressure ``margin_Pa`` inside the
    limits and no OCM at a strain limit (RangeError if too few candidates qualify)."""
    model, lim = setup.model, setup.limits
    rest = common.rest_su(model, payload_kg)
    m = 40 * n
    S = rest[0] + rng.uniform(0.005, 0.05, m)
    theta, phi = rng.uniform(0.05, 0.45, m), rng.uniform(-np.pi, np.pi, m)
    su = np.stack([S, theta * np.cos(phi), theta * np.sin(phi)], -1)
    P, ok, _ = model.pressures_for(su, payload_kg)
    lo, hi = lim.min_Pa + margin_Pa, lim.max_Pa - margin_Pa
    good = np.flatnonzero(ok & np.all((P >= lo) & (P <= hi), axis=1))
    if good.size < n:
        raise RangeError(f"only {good.size} of {m} random configurations are reachable with a {payload_kg} kg payload "
                         f"inside {lo:g}..{hi:g} Pa; widen the pressure limits or lower the payload")
    return su[good[:n]]


def run_points(setup, out_dir, n_targets: int = 10, seed: int = 0, window_s: float = WINDOW_S,
               payload_kg: float = PAYLOAD_KG, plot: bool = True) -> dict:
    """Run the targets open and closed loop; writes logs, metrics and plots (unless not ``plot``) to
    ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    setup = dataclasses.replace(setup, lead_s=0.0)
    dt = setup.dt
    targets_su = random_targets(setup, n_targets, np.random.default_rng(seed), payload_kg)
    per = int(round(window_s / dt))
    su = np.repeat(targets_su, per, axis=0)
    t = np.arange(su.shape[0]) * dt
    ref = common.build_reference(setup, t, su, payload_kg, what="target points")
    windows = [k * per for k in range(n_targets)]
    runs = common.run_controllers(setup, ref, LoadSchedule.constant(payload_kg))
    targets = ref.position[windows]
    metrics = {"experiment": "points", "source": setup.source, "position_source": common.position_source(runs),
               "status": common.status_of(runs), "n_targets": n_targets, "window_s": window_s, "steady_s": STEADY_S,
               "payload_kg": payload_kg, "targets_m": targets, "paper": PAPER, "gains": setup.gains.to_json(),
               "lead_s": setup.lead_s}
    steady = int(round(STEADY_S / dt))
    for name, r in runs.items():
        common.write_log(out / f"points_{name}.csv", r, ref)
        metrics[f"deadline_misses_{name}"] = r.result.deadline_misses
        if not r.result.completed:
            metrics[f"rmse_{name}_m"] = float("nan")
            continue
        idx = np.concatenate([np.arange(w + per - steady, w + per) for w in windows])
        e = r.position[idx] - ref.position[idx]
        metrics[f"rmse_{name}_m"] = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
        metrics[f"axis_error_{name}_m"] = np.sqrt(np.mean(e * e, axis=0))
        rise, settle = [], []
        for w in windows:
            y = r.position[w:w + per]
            start = r.position[w - 1] if w > 0 else r.position[0]
            st = step_response_times(r.log["t"][w:w + per], y, start, y[-steady:].mean(axis=0))
            rise.append(st.rise_time)
            settle.append(st.settling_time)
        metrics[f"rise_time_{name}_s"] = rise
        metrics[f"settling_time_{name}_s"] = settle
        for key, v in (("rise", rise), ("settling", settle)):
            metrics[f"mean_{key}_time_{name}_s"] = float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
        metrics[f"settled_targets_{name}"] = int(np.isfinite(settle).sum())
    common.write_metrics(out / "points_metrics.json", metrics)
    if plot:
        plots.points(out / "points.png", ref, runs, targets, windows, setup.source)
    return metrics
