"""Range of motion (paper Fig. 7A, Table 2): every combination of 16 pressure levels per column
(16^3 = 4096 points) on the plant; the model's estimate against what the sensors measure.

For each combination the plant gets the pressures and settles (the twin jumps to its static
equilibrium, :meth:`ocm.twin.plant.DigitalTwin.settle`; any other plant waits ``settle_s``),
then the Hall sensors and the IMU are read and estimated (:mod:`ocm.control.estimator`): the
"measured" tool position and orientation X_hat, q_hat, as in the paper. The model's estimate
X, q is the forward model (eq. 35) at the applied pressures. Reported: the position RMSE and
its ROM-normalised value (eqs. 40-41; l_max of the model's cloud, the figure `ocm robot
workspace` gives, so one l_max throughout; the measured cloud's l_max beside it), the
quaternion error (eqs. 42-43) with theta_max the largest measured bending angle, over the whole
sweep and over the reduced ROM (|x|, |y| <= 50 mm, as the paper). The 16 levels are the paper's
0-30 kPa in 2 kPa steps (capped by the plant's limits).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocm.experiments import common, plots
from ocm.metrics import normalized_position_error, normalized_quaternion_error, quaternion_error, rom_size
from ocm.twin.mechanics import LoadSchedule

PAPER = {"rmse_position_m": 3.45e-3, "rmse_position_pct": 2.15, "rmse_quaternion_rad": 0.028,
         "rmse_quaternion_pct": 2.67, "l_max_m": 0.15779, "theta_max_rad": 0.788}
REDUCED_XY_M = 0.050
ROM_MAX_PA = 30e3  # Fig. 7A: 16 levels 0-30 kPa


def pressure_levels(setup, n: int = 16, top_Pa: float = ROM_MAX_PA) -> np.ndarray:
    """``n`` pressure levels (Pa) from the lower limit to ``top_Pa`` (the paper's 30 kPa), capped by
    the plant's upper limit."""
    lim = setup.limits
    return np.linspace(lim.min_Pa, min(top_Pa, lim.max_Pa), n)


def sweep(setup, levels, settle_s: float = 2.0):
    """Sweep every combination of ``levels`` on one plant. Returns (pressures (N, 3) applied,
    measured positions (N, 3), measured quaternions (N, 4), true positions or None)."""
    plant = setup.make_plant(LoadSchedule.constant())
    est = setup.estimator()
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    applied, pos, quat, truth_t = [], [], [], []
    try:
        for p in grid:
            applied.append(plant.send_pressures(p))
            if hasattr(plant, "settle"):
                plant.settle(settle_s)
            else:
                plant.wait_until(plant.time() + settle_s)
            e = est.update(plant.read())
            pos.append(e.position)
            quat.append(e.quat_base)
            truth_t.append(plant.time())
        truth = plant.truth.at(np.asarray(truth_t))["position"] if hasattr(plant, "truth") else None
    finally:
        plant.close()
    return np.asarray(applied), np.asarray(pos), np.asarray(quat), truth


def run_rom(setup, out_dir, n_levels: int = 16, plot: bool = True) -> dict:
    """The sweep, its metrics, CSV and plot (unless not ``plot``) in ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    levels = pressure_levels(setup, n_levels)
    P, X_hat, q_hat, X_true = sweep(setup, levels)
    eq = setup.model.equilibrium(P)
    X, q = eq.position, eq.quat_base
    rom = rom_size(X)  # eq. 40 on the model's cloud: the same l_max as `ocm robot workspace`, used in eq. 41
    rom_measured = rom_size(X_hat)
    theta = 2 * np.arctan2(np.linalg.norm(q_hat[:, 1:], axis=1), np.abs(q_hat[:, 0]))
    tmax = float(theta.max())
    err = np.linalg.norm(X - X_hat, axis=1)
    e_q = quaternion_error(q_hat, q)
    reduced = np.all(np.abs(X_hat[:, :2]) <= REDUCED_XY_M, axis=1)

    def block(sel):
        r = float(np.sqrt(np.mean(err[sel] ** 2)))
        rq = float(np.sqrt(np.mean(e_q[sel] ** 2)))
        e_n = normalized_position_error(X[sel], X_hat[sel], rom.l_max)  # eq. 41, per point
        return {"n_points": int(sel.sum()), "rmse_position_m": r,
                "rmse_position_pct": float(np.sqrt(np.mean(e_n ** 2))),
                "max_position_error_m": float(err[sel].max()), "rmse_quaternion_rad": rq,
                "rmse_quaternion_pct": normalized_quaternion_error(rq, tmax)}

    allp = np.ones(len(err), dtype=bool)
    metrics = {"experiment": "rom", "source": setup.source, "levels_Pa": levels, "l_max_m": rom.l_max,
               "extent_m": rom.extents, "l_max_measured_m": rom_measured.l_max,
               "extent_measured_m": rom_measured.extents, "theta_max_rad": tmax, "paper": PAPER, **block(allp),
               "reduced_rom": block(reduced), "saturated_points": int(eq.saturated.sum())}
    if X_true is not None:
        metrics["rmse_model_vs_truth_m"] = float(np.sqrt(np.mean(np.sum((X - X_true) ** 2, axis=1))))
        metrics["rmse_sensors_vs_truth_m"] = float(np.sqrt(np.mean(np.sum((X_hat - X_true) ** 2, axis=1))))
    cols = {"p1_Pa": P[:, 0], "p2_Pa": P[:, 1], "p3_Pa": P[:, 2]}
    for j, a in enumerate("xyz"):
        cols[f"model_{a}_world_m"] = X[:, j]
        cols[f"meas_{a}_world_m"] = X_hat[:, j]
        if X_true is not None:
            cols[f"true_{a}_world_m"] = X_true[:, j]
    for j, a in enumerate("wxyz"):
        cols[f"model_q{a}_base"] = q[:, j]
        cols[f"meas_q{a}_base"] = q_hat[:, j]
    cols["position_error_m"] = err
    cols["quaternion_error_rad"] = e_q
    common.write_csv(out / "rom.csv", cols)
    common.write_metrics(out / "rom_metrics.json", metrics)
    if plot:
        plots.rom(out / "rom.png", X, X_hat, err, setup.source)
    return metrics
