"""Dynamic twin speed: the cost of one 1 kHz step of the dynamic model (tube filling, chambers,
mechanics: the potential pinned to eq. 35's equilibria, the twin's default; target <= 20 us) and
how fast a 100 s closed-loop circle at 100 Hz simulates on the twin with the dynamic truth (target
>= 20x real time). Prints the figures in wall time and in this process's CPU time (on a shared,
loaded machine the wall figures include the time spent waiting for a core), the machine's load
average, then one JSON line."""

import json
import os
import time

import numpy as np

from ocm.control.loop import run
from ocm.control.pd import PDController
from ocm.control.reference import positions_to_su
from ocm.experiments import common
from ocm.experiments.trajectories import circle
from ocm.twin.mechanics import LoadSchedule
from ocm.twin.plant import DigitalTwin, TwinConfig


def step_cost(dyn, n: int = 2000, repeats: int = 15) -> tuple[float, float]:
    """Median cost (us, wall and CPU) of one step inside :meth:`DynamicModel.advance`, regulator
    pressures ramping."""
    l, v = dyn.rest_lengths.copy(), np.zeros(3)
    c = dyn.content(l, np.zeros(3))
    dyn.advance(l, v, c, [0.0, 0.0, 0.0], [1e3, 0.0, 0.0], 10)  # compiled
    wall, cpu = [], []
    rng = np.random.default_rng(0)
    for _ in range(repeats):
        p0, p1 = rng.uniform(0, 25e3, 3), rng.uniform(0, 25e3, 3)
        t0, c0 = time.perf_counter(), time.process_time()
        dyn.advance(l, v, c, p0, p1, n)
        wall.append((time.perf_counter() - t0) / n * 1e6)
        cpu.append((time.process_time() - c0) / n * 1e6)
    return float(np.median(wall)), float(np.median(cpu))


def main():
    cfg = TwinConfig(plant="dynamic")
    setup = common.twin_setup("paper_fit", seed=0, config=cfg)
    twin = DigitalTwin("paper_fit", cfg, 0)
    us, us_cpu = step_cost(twin.dynamic_model)
    print(f"one dynamic step (1 kHz: tubes, chambers, mechanics): median {us:.2f} us wall, {us_cpu:.2f} us CPU "
          f"(target <= 20 us)")
    dt = setup.dt
    t_main = np.arange(int(100.0 / dt)) * dt
    su = positions_to_su(setup.model, t_main, circle(t_main))
    t, su, _ = common.with_approach(t_main, su, common.rest_su(setup.model), dt=dt)
    ref = common.build_reference(setup, t[: t_main.size], su[: t_main.size])
    table = common.inverse_table(setup, ref)
    plant = setup.make_plant(LoadSchedule.constant())
    ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)
    w0, c0 = time.perf_counter(), time.process_time()
    res = run(plant, ctrl, ref, setup.safety)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim = float(res.log["t"][-1] + dt)
    load = os.getloadavg()[0]
    n_dyn = sim / twin.dynamic_model.params.dt_s  # 1 kHz steps inside the run (with the loop's own costs)
    print(f"per 1 kHz step of that run, everything included: {wall / n_dyn * 1e6:.1f} us wall, "
          f"{cpu / n_dyn * 1e6:.1f} us CPU")
    print(f"100 s closed-loop circle at 100 Hz on the dynamic twin (1 kHz inside): {wall:.2f} s wall for {sim:.1f} s "
          f"= {sim / wall:.1f}x real time ({cpu:.2f} s CPU: {sim / cpu:.1f}x; target >= 20x); status {res.status}; "
          f"load average {load:.1f}")
    print(json.dumps({"benchmark": "dynamics", "statics": twin.dynamic_model.params.statics,
                      "step_us": round(us, 3), "step_cpu_us": round(us_cpu, 3),
                      "loop_us_per_step": round(wall / n_dyn * 1e6, 2),
                      "loop_cpu_us_per_step": round(cpu / n_dyn * 1e6, 2),
                      "step_target_us": 20.0, "realtime_factor": round(sim / wall, 2),
                      "realtime_factor_cpu": round(sim / cpu, 2), "realtime_target": 20.0, "status": res.status,
                      "load_average": round(load, 2)}))


if __name__ == "__main__":
    main()
