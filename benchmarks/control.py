"""Control-loop speed against its targets: the median time of one closed-loop step (estimate +
PD + inverse model + limits; target <= 50 us) and how fast a 100 s closed-loop experiment at
100 Hz simulates on the digital twin (target >= 20x real time). Prints the figures."""

import time

import numpy as np

from ocm.control.loop import run
from ocm.control.pd import PDController
from ocm.control.reference import positions_to_su
from ocm.experiments import common
from ocm.experiments.trajectories import circle
from ocm.twin.mechanics import LoadSchedule


def main():
    setup = common.twin_setup("paper_fit", seed=0)
    dt = setup.dt
    t_main = np.arange(int(100.0 / dt)) * dt  # 100 s: ten circles
    su = positions_to_su(setup.model, t_main, circle(t_main))
    t, su, _ = common.with_approach(t_main, su, common.rest_su(setup.model), dt=dt)
    ref = common.build_reference(setup, t[: t_main.size], su[: t_main.size])  # exactly 100 s
    table = common.inverse_table(setup, ref)

    # one closed-loop step on recorded measurements (no plant in the timing)
    plant = setup.make_plant(LoadSchedule.constant())
    meas = []
    for k in range(2000):
        plant.wait_until(ref.t[k])
        meas.append(plant.read())
    ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)
    times = []
    for k, m in enumerate(meas):
        t0 = time.perf_counter_ns()
        ctrl.step(k, m, ref)
        times.append(time.perf_counter_ns() - t0)
    times = np.asarray(times[100:]) * 1e-3
    print(f"closed-loop step (estimate + PD + inverse table + limits): median {np.median(times):.1f} us, "
          f"p99 {np.percentile(times, 99):.1f} us over {times.size} steps (target <= 50 us)")

    # a 100 s closed-loop experiment at 100 Hz on the twin
    plant = setup.make_plant(LoadSchedule.constant())
    ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)
    w0 = time.perf_counter()
    res = run(plant, ctrl, ref, setup.safety)
    wall = time.perf_counter() - w0
    sim = float(res.log["t"][-1] + dt)
    print(f"100 s closed-loop circle experiment at 100 Hz on the twin: {wall:.2f} s wall for {sim:.1f} s simulated "
          f"= {sim / wall:.1f}x real time (target >= 20x); status {res.status}, deadline misses "
          f"{res.deadline_misses}")


if __name__ == "__main__":
    main()
