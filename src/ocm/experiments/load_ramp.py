"""Orientation holding under a rising load (paper Fig. 7G-I, Table 2): the tool load grows from
0.75 N to 1.80 N over 25 s while the controller holds the tip orientation.

The target is a bent configuration (bending angle 0.25 rad toward 30 degrees, backbone length
220 mm, 0.44 of the way down the calibrated robot's stroke), given as a step from rest at t = 0
under the initial 0.75 N; it is held for ``settle_s``, then the load ramps and is held for
``hold_s``. Open loop: the inverse model's pressures for the initial load, no feedback.
Closed loop: PD on the configuration from the Hall sensors and the IMU, with the inverse model's
feed-forward fed by the external force estimated from the
measured lengths and pressures (:mod:`ocm.control.force_estimation`, eqs. 22-23).

Metrics: the quaternion angle error (eq. 42) of the tip orientation against the target over
the ramp and hold (RMS, rad, and normalised by the bending range theta_max, eq. 43), the
position RMSE over the same span (``rmse_*_m``), the RMS angle between the estimated and the
true orientation over that span (``orientation_sensor_error_*_rad``, on a plant with ground truth:
the floor of a loop that closes on the estimate), rise and settling times of the orientation
error on the initial step, and the estimated against the true tool force (the estimate tared
on the known 0.75 N during the second half of the settling, as the loop's estimator is; the
untared bias is reported too).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocm.control.force_estimation import ForceEstimator, tool_force
from ocm.control.reference import quaternions
from ocm.experiments import common, plots
from ocm.metrics import normalized_quaternion_error, quaternion_error, step_response_times
from ocm.twin.mechanics import LoadSchedule

F0_N, F1_N, RAMP_S = 0.75, 1.80, 25.0
TARGET = dict(S_m=0.220, theta_rad=0.25, phi_rad=np.deg2rad(30.0))
PAPER = {"orientation_rmse_closed_loop_rad": 0.033, "orientation_rmse_closed_loop_pct": 3.15,
         "rise_time_s": 1.21, "settling_time_s": 2.55, "theta_max_rad": 0.788}


def theta_max(model, limits) -> float:
    """Largest bending angle (rad) of the model with one or two columns at the top of the ROM
    sweep's levels (the paper's 30 kPa, capped by the limits) or where they saturate."""
    from ocm.experiments.rom import ROM_MAX_PA
    from ocm.twin.equilibrium import saturation_pressure

    p = saturation_pressure(model, 0.0, min(limits.max_Pa, ROM_MAX_PA), 250.0)
    eq = model.equilibrium(np.array([[p, 0.0, 0.0], [p, p, 0.0]]))
    return float(np.max(np.hypot(eq.su[:, 1], eq.su[:, 2])))


def run_load_ramp(setup, out_dir, settle_s: float = 5.0, hold_s: float = 5.0, ramp_s: float = RAMP_S,
                  f0_N: float = F0_N, f1_N: float = F1_N, plot: bool = True) -> dict:
    """Run open and closed loop; writes logs, metrics and plots (unless not ``plot``) to ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model, dt = setup.model, setup.dt
    th, ph = TARGET["theta_rad"], TARGET["phi_rad"]
    target = np.array([TARGET["S_m"], th * np.cos(ph), th * np.sin(ph)])
    t_main = np.arange(int(round((settle_s + ramp_s + hold_s) / dt))) * dt
    t, su, start = common.with_approach(t_main, np.repeat(target[None], t_main.size, 0),
                                        common.rest_su(model, 0.0, f0_N), ramp_s=0.0, hold_s=0.0, dt=dt)
    t_ramp = (t[start] + settle_s, t[start] + settle_s + ramp_s)
    load = LoadSchedule.vertical_ramp(t_ramp[0], t_ramp[1], f0_N, f1_N, gravity=model.gravity)
    ref = common.build_reference(setup, t, su, tool_force_N=f0_N, what="orientation target")
    tare = (t[start] + 0.5 * settle_s, t_ramp[0], f0_N)
    fe = ForceEstimator(model, 0.0, dt, tau_s=0.3, initial_N=f0_N, tare=tare)
    runs = common.run_controllers(setup, ref, load, force_estimator=fe,
                                  table=common.inverse_table(setup, ref, w0_N=0.5 * (f0_N + f1_N)))
    q_target = quaternions(target[None])[0]
    tmax = theta_max(model, setup.limits)
    span = (t >= t_ramp[0]) & (t <= t[-1])
    metrics = {"experiment": "load_ramp", "source": setup.source, "position_source": common.position_source(runs),
               "status": common.status_of(runs), "load_N": [f0_N, f1_N], "ramp_s": [t_ramp[0], t_ramp[1]],
               "target_S_m": target[0], "target_ux_rad": target[1], "target_uy_rad": target[2],
               "theta_max_rad": tmax, "paper": PAPER, "gains": setup.gains.to_json(),
               "lead_s": setup.lead_s}
    # what the open loop must lose: the model's tilt change at the initial load's pressures as the load rises
    p0, _, _ = model.pressures_for(target[None], 0.0, f0_N * model.down)
    su1 = model.equilibrium(p0, 0.0, f1_N * model.down).su[0]
    metrics["model_open_loop_drift_rad"] = float(quaternion_error(quaternions(su1[None]), q_target[None])[0])
    angle, force = {}, {}
    for name, r in runs.items():
        n = r.log["t"].size
        w_raw, _ = tool_force(model, r.log["lengths_est"], r.log["p_meas"]) if n else (np.zeros(0), None)
        in_tare = (r.log["t"] >= tare[0]) & (r.log["t"] <= tare[1])
        w_hat = w_raw + (f0_N - w_raw[in_tare].mean() if in_tare.any() else 0.0)
        extra = {"w_est_raw_N": w_raw, "w_est_tared_N": w_hat}
        if r.truth is not None:
            force["true load"] = (r.log["t"], r.truth["tool_load_N"])
        force[f"estimate, {name}"] = (r.log["t"], w_hat)
        common.write_log(out / f"load_ramp_{name}.csv", r, ref, extra)
        metrics[f"deadline_misses_{name}"] = r.result.deadline_misses
        if not r.result.completed:
            metrics[f"rmse_{name}_m"] = float("nan")
            continue
        e_q = quaternion_error(r.quat, np.broadcast_to(q_target, r.quat.shape))
        angle[name] = e_q
        sel = span[:n]
        metrics[f"orientation_rmse_{name}_rad"] = float(np.sqrt(np.mean(e_q[sel] ** 2)))
        rmse_rad = metrics[f"orientation_rmse_{name}_rad"]
        metrics[f"orientation_rmse_{name}_pct"] = normalized_quaternion_error(rmse_rad, tmax)
        metrics[f"orientation_max_{name}_rad"] = float(np.max(e_q[sel]))
        ep = r.position[sel] - ref.position[:n][sel]
        metrics[f"rmse_{name}_m"] = float(np.sqrt(np.mean(np.sum(ep * ep, axis=1))))
        st = step_response_times(r.log["t"][:start + int(settle_s / dt)], e_q[:start + int(settle_s / dt)],
                                 e_q[0], 0.0)
        metrics[f"rise_time_{name}_s"], metrics[f"settling_time_{name}_s"] = st.rise_time, st.settling_time
        if r.truth is not None:
            e_s = quaternion_error(r.log["quat_est"][sel], r.truth["quat_base"][sel])  # the sensors' own error
            metrics[f"orientation_sensor_error_{name}_rad"] = float(np.sqrt(np.mean(e_s ** 2)))
            ew = w_hat[sel] - r.truth["tool_load_N"][sel]
            metrics[f"force_rmse_{name}_N"] = float(np.sqrt(np.mean(ew ** 2)))
            metrics[f"force_bias_{name}_N"] = float(np.mean(ew))
            metrics[f"force_raw_bias_{name}_N"] = float(np.mean(w_raw[sel] - r.truth["tool_load_N"][sel]))
    common.write_metrics(out / "load_ramp_metrics.json", metrics)
    if plot:
        plots.load_ramp(out / "load_ramp.png", ref, runs, angle, force, t_ramp, setup.source)
    return metrics
