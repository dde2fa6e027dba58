"""Benchmark of ocm.robot.model on the built-in paper robot with the default LUT.

Prints: the 16^3 workspace sweep with a 250 g payload (target <= 20 ms; on ocm's thread pool, and on
one thread for comparison), one FK and one IK query (targets <= 50 us), the IK speed-up against
scipy.optimize.least_squares on the same FK (target >= 100x), and the IK of all 4096 rows of that
workspace as workspace.csv writes them (target <= 50 ms; every row reachable, FK of the IK within
1e-6 m), and the IK on the literal two-segment robot: its 4096 workspace rows and the tool points
of 200 random six-channel pressures (every one reachable, FK of the IK within 1e-6 m). The last
line is one JSON object with every figure. Every figure but the two-segment ones is the best of several
repeats (the development machine is a loaded 2-core box: the median is up to 2x slower). The
compiled kernels (ocm.robot.fast) are built or loaded from numba's cache before timing.
The one-thread sweep is also timed in CPU seconds, and the load average is printed: on a shared
machine the wall times follow the load.
Run: .venv/bin/python benchmarks/robot.py
"""

import json
import os
import time
import timeit

import numpy as np
from scipy.optimize import least_squares

from ocm import threads as ocm_threads
from ocm.lut import default_lut
from ocm.robot.model import Robot
from ocm.robot.workspace import pressure_grid

REPEAT = 7


def best(fn, repeat=REPEAT, number=None, clock=time.perf_counter):
    timer = timeit.Timer(fn, timer=clock)
    if number is None:
        number, _ = timer.autorange()
    return min(timer.repeat(repeat=repeat, number=number)) / number


def main():
    t0 = time.perf_counter()
    robot = Robot("paper", lut=default_lut)
    print(f"robot + LUT ready in {time.perf_counter() - t0:.2f} s")
    payload = 0.25
    grid = pressure_grid()
    t0 = time.perf_counter()
    fk = robot.fk(grid, payload_kg=payload, saturate=True)
    robot.ik(fk.position[0], payload_kg=payload, strict=False)
    print(f"kernels compiled or loaded in {time.perf_counter() - t0:.2f} s (first use)")
    threads = ocm_threads.count(len(grid), 1)
    t_ws = best(lambda: robot.fk(grid, payload_kg=payload, saturate=True), number=1)
    print(f"{t_ws * 1e3:10.1f} ms  workspace 16^3 = {len(grid)} FK, payload {payload} kg, {threads} threads "
          f"({fk.iterations} Newton iterations at most, tol 1e-9 m; target <= 20 ms)")
    ocm_threads.set_limit(1)
    t_ws1 = best(lambda: robot.fk(grid, payload_kg=payload, saturate=True), number=1)
    c_ws1 = best(lambda: robot.fk(grid, payload_kg=payload, saturate=True), number=1, clock=time.process_time)
    ocm_threads.set_limit(ocm_threads.MAX_THREADS)
    print(f"{t_ws1 * 1e3:10.1f} ms  the same on one thread ({c_ws1 * 1e3:.1f} ms CPU, best of {REPEAT}: the code's "
          f"cost whatever the load)")
    P = np.array([1500.0, 400.0, 900.0])
    t_fk = best(lambda: robot.fk(P, payload_kg=payload))
    print(f"{t_fk * 1e6:10.1f} us  one FK (target <= 50 us)")
    target = robot.fk(P, payload_kg=payload).position
    t_ik = best(lambda: robot.ik(target, payload_kg=payload))
    print(f"{t_ik * 1e6:10.1f} us  one IK (target <= 50 us)")

    def generic():
        sol = least_squares(lambda p: robot.fk(p, payload_kg=payload, saturate=True).position - target,
                            np.full(3, 2000.0), bounds=(0.0, 40e3), x_scale=1e3, xtol=1e-12, ftol=1e-12)
        return sol

    sol = generic()
    t_gen = best(generic, number=1)
    print(f"{t_gen * 1e6:10.1f} us  IK by scipy least_squares on the same FK ({sol.nfev + 3 * sol.njev} FK calls; "
          f"|dP| vs ours {np.abs(sol.x - robot.ik(target, payload_kg=payload).pressures).max():.2g} Pa)")
    print(f"{t_gen / t_ik:10.0f} x   speed-up of the explicit IK (target >= 100x)")
    rows = np.array([[float(f"{v:.9g}") for v in x] for x in fk.position])  # the points of workspace.csv
    ik = robot.ik(rows, payload_kg=payload, strict=False)
    back = robot.fk(ik.pressures, payload_kg=payload, saturate=True).position
    err = float(np.linalg.norm(back - rows, axis=-1).max())
    t_batch = best(lambda: robot.ik(rows, payload_kg=payload, strict=False), number=1)
    print(f"{t_batch * 1e3:10.1f} ms  IK of the 4096 workspace rows, payload {payload} kg: "
          f"{int(ik.reachable.sum())}/4096 reachable, FK(IK) within {err:.2g} m, "
          f"{100 * fk.saturated.mean():.1f} % at a strain stop (target <= 50 ms)")
    two = two_segments()
    load = os.getloadavg()[0]
    print(f"load average {load:.2f} (1 min) at the end")
    print(json.dumps({"workspace_ms": t_ws * 1e3, "workspace_one_thread_ms": t_ws1 * 1e3,
                      "workspace_one_thread_cpu_ms": c_ws1 * 1e3, "load_average": load, "fk_us": t_fk * 1e6,
                      "ik_us": t_ik * 1e6, "scipy_ik_us": t_gen * 1e6, "ik_speedup": t_gen / t_ik,
                      "ik_4096_ms": t_batch * 1e3, "ik_4096_reachable": int(ik.reachable.sum()),
                      "ik_4096_fk_error_m": err, "threads": threads, **two}))


def two_segments() -> dict:
    """IK on the literal two-segment robot (``two_segment_gripper``, Table 1 OCMs: almost every column
    at a strain stop): the 4096 rows of its workspace sweep (base segment swept, the upper one at
    pressure_min) and the tool points of 200 random pressures on all six channels. One run each
    (the redundant IK is numpy around the compiled FK: no best-of)."""
    robot = Robot("two_segment_gripper", lut=default_lut)
    out = {}
    P = np.random.default_rng(0).uniform(robot.p_min, robot.p_max, (200, 6))
    for name, pressures in (("workspace_4096", pressure_grid(2)), ("random_200", P)):
        fk = robot.fk(pressures, saturate=True)
        x = np.array([[float(f"{v:.9g}") for v in p] for p in fk.position])
        t, c = time.perf_counter(), time.process_time()
        ik = robot.ik(x, strict=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        back = robot.fk(ik.pressures, saturate=True).position
        err = float(np.linalg.norm(back - x, axis=-1)[ik.reachable].max(initial=0.0))
        print(f"{wall * 1e3:10.1f} ms  two_segment_gripper IK of {len(x)} {name} points ({cpu * 1e3:.0f} ms CPU; "
              f"{100 * fk.saturated.mean():.1f} % at a strain stop): {int(ik.reachable.sum())}/{len(x)} reachable, "
              f"FK(IK) within {err:.2g} m")
        out.update({f"two_segment_{name}_ms": wall * 1e3, f"two_segment_{name}_cpu_ms": cpu * 1e3,
                    f"two_segment_{name}_reachable": int(ik.reachable.sum()), f"two_segment_{name}_fk_error_m": err})
    return out


if __name__ == "__main__":
    main()
