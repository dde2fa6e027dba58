"""Two-segment pick-and-place: one closed-loop control step (estimate + PD) and the whole task's
speed against real time; with ``--serial``, the closed loop through the emulator over
pseudo-terminals (SerialRig, 7 channels, 2 IMUs) beside the direct chain twin, both with
``--step-s`` per step (truth: the chain twin in both). Prints the figures, then ONE JSON line.

Run: .venv/bin/python benchmarks/pick_place.py [--serial [--step-s 2]]
"""

from __future__ import annotations

import sys
from pathlib import Path

# benchmarks/serial.py is named like pyserial's package, which the rig imports: keep this folder off the path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

from ocm.calibration.hall import fit_hall  # noqa: E402
from ocm.control.chain_estimator import ChainEstimator  # noqa: E402
from ocm.control.chain_pd import ChainPD  # noqa: E402
from ocm.experiments.pick_place import plan, run_experiment_pick_place, run_pick_place  # noqa: E402
from ocm.lut import default_lut  # noqa: E402
from ocm.robot.model import Robot  # noqa: E402
from ocm.twin.chain import ChainTwin  # noqa: E402


def control_step_us(n: int = 2000) -> float:
    twin = ChainTwin(dt_s=0.01)
    model = Robot(twin.nominal, lut=default_lut)
    cals = [fit_hall(V[i], L[i]) for V, L in twin.hall_calibration() for i in range(3)]
    est, ctl = ChainEstimator(cals, twin.nominal.segments), ChainPD(model, 35e3, 0.01)
    ctl.start(ctl.set_point(plan(model)[1][1]))
    meas = twin.read()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        e = est.update(meas.t, meas.seq, meas.hall_V, meas.quat_wxyz)
        ctl.step(e.su)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def through_emulator(step_s: float) -> None:
    """Closed loop through the emulator and directly, the same seed and steps."""
    direct = run_pick_place(step_s=step_s)
    wire = run_pick_place(step_s=step_s, serial=True)
    for a, b in zip(direct["steps"], wire["steps"]):
        print(f"  step {a['step']} {a['name']:9s}: direct {a['position_error_m'] * 1e3:6.2f} mm, "
              f"through the emulator {b['position_error_m'] * 1e3:6.2f} mm")
    print(f"  grasp: direct {'held' if direct['grasp_success'] else 'failed'}, through the emulator "
          f"{'held' if wire['grasp_success'] else 'failed'}; status {wire['status']}; {wire['ticks']} ticks in "
          f"{wire['runtime_s']:.1f} s wall (load average {os.getloadavg()[0]:.1f})")
    print(json.dumps({"step_s": step_s, "direct_step_errors_m": [s["position_error_m"] for s in direct["steps"]],
                      "serial_step_errors_m": [s["position_error_m"] for s in wire["steps"]],
                      "direct_grasp": direct["grasp_success"], "serial_grasp": wire["grasp_success"],
                      "serial_status": wire["status"], "serial_ticks": wire["ticks"]}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--serial", action="store_true", help="closed loop through the emulator beside the direct twin")
    ap.add_argument("--step-s", type=float, default=2.0, help="seconds per step with --serial (default 2)")
    args = ap.parse_args()
    if args.serial:
        return through_emulator(args.step_s)
    us = control_step_us()
    print(f"{us:8.1f} us  median closed-loop control step (6 Hall + 2 IMU estimate, 6-channel PD; target <= 100 us)")
    t0, c0 = time.perf_counter(), time.process_time()
    m = run_experiment_pick_place(None)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    task = m["open_loop"]["duration_s"] + m["closed_loop"]["duration_s"]
    print(f"{task / wall:8.1f} x   real time: open + closed loop, {task:.0f} s of task in {wall:.1f} s wall "
          f"(target >= 20x; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"{task / cpu:8.1f} x   real time in this process's CPU time ({cpu:.2f} s): the figure on an idle core")
    t0, c0 = time.perf_counter(), time.process_time()
    run_experiment_pick_place(None)  # again in this process: the set points and the gripper's grasp cached
    wall2, cpu2 = time.perf_counter() - t0, time.process_time() - c0
    print(f"{task / wall2:8.1f} x   real time, a second experiment in this process ({task / cpu2:.1f} x in CPU time)")
    o, c = m["open_loop"], m["closed_loop"]
    for a, b in zip(o["steps"], c["steps"]):
        print(f"  step {a['step']} {a['name']:9s}: open {a['position_error_m'] * 1e3:6.2f} mm, "
              f"closed {b['position_error_m'] * 1e3:6.2f} mm; orientation {a['orientation_error_rad']:.4f} / "
              f"{b['orientation_error_rad']:.4f} rad")
    print(f"  grasp: open loop {'held' if o['grasp_success'] else 'failed'}, "
          f"closed loop {'held' if c['grasp_success'] else 'failed'}")
    print(json.dumps({"control_step_median_us": us, "realtime_factor": task / wall, "realtime_factor_cpu": task / cpu,
                      "second_run_realtime_factor": task / wall2, "second_run_realtime_factor_cpu": task / cpu2,
                      "load_average": os.getloadavg()[0],
                      "open_step_errors_m": [s["position_error_m"] for s in o["steps"]],
                      "closed_step_errors_m": [s["position_error_m"] for s in c["steps"]],
                      "open_grasp": o["grasp_success"], "closed_grasp": c["grasp_success"],
                      "closed_mean_m": c["mean_position_error_m"], "open_mean_m": o["mean_position_error_m"]}))


if __name__ == "__main__":
    main()
