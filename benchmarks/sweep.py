"""Benchmark of `ocm sweep` on dask.distributed: the speed-up from 1 to 2 workers on a 64-point
spec (target >= 1.7x on this 2-core machine) and the scheduling overhead per task.

The 64 points are the paper robot at 64 column radii d_m, each computing its workspace on a
1 kPa grid (31^3 = 29791 FK solves), its payload capacity and the actuator figures. Each worker
is a process of one thread, pinned to its own CPU (os.sched_setaffinity), so that ocm's own
kernel threads do not spread one worker over both cores. The clusters are started and warmed
(kernels and LUT loaded on every worker) before the clock starts; the figure is the best of
REPEAT runs. Overhead per task: a 64-point spec of the actuator figures only (a few ms each) on
one worker: wall time / 64 minus the mean time inside a point.
Run: .venv/bin/python benchmarks/sweep.py
"""

import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from ocm.sweep import runner, sweep_from_dict

REPEAT = 3
HEAVY = {"name": "bench", "compute": ["workspace", "payload", "actuator"],
         "axes": {"d_m": np.linspace(0.04, 0.08, 64).tolist()}, "workspace": {"step_Pa": 1000.0}}
LIGHT = {"name": "overhead", "compute": ["actuator"], "axes": {"d_m": np.linspace(0.04, 0.08, 64).tolist()}}


def timed(spec, client, tmp):
    best, rows = np.inf, None
    for i in range(REPEAT):
        out = Path(tmp) / f"{spec['name']}_{len(client.scheduler_info()['workers'])}_{i}.parquet"
        t0 = time.perf_counter()
        runner.run(sweep_from_dict(spec), out, client=client, progress=False)
        wall = time.perf_counter() - t0
        table, _ = runner.read_results(out)
        assert all(e is None for e in table.column("error").to_pylist()), table.column("error")
        if wall < best:
            best, rows = wall, table
    return best, rows


def main():
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            client, cluster = runner.connect(None, n, processes=True)
            try:
                workers = sorted(client.scheduler_info()["workers"])
                for i, w in enumerate(workers):
                    client.run(os.sched_setaffinity, 0, {sorted(os.sched_getaffinity(0))[i % os.cpu_count()]},
                               workers=[w])
                # warm every worker: kernels from numba's cache, the paper LUT
                runner.run(sweep_from_dict({**HEAVY, "axes": {"d_m": [0.05, 0.06, 0.07, 0.08]}}),
                           Path(tmp) / f"warm{n}.parquet", client=client, progress=False)
                results[n] = timed(HEAVY, client, tmp)
                if n == 1:
                    light_wall, light = timed(LIGHT, client, tmp)
            finally:
                client.close()
                cluster.close()
    (w1, r1), (w2, r2) = results[1], results[2]
    drop = lambda t: [{k: v for k, v in r.items() if k != "elapsed_s"} for r in t.to_pylist()]  # noqa: E731
    assert drop(r1) == drop(r2), "1 and 2 workers gave different rows"
    inside1 = float(np.sum(r1.column("elapsed_s").to_numpy()))
    light_inside = float(np.mean(light.column("elapsed_s").to_numpy()))
    overhead = light_wall / 64 - light_inside
    print(f"64-point spec (workspace on a 1 kPa grid, payload, actuator): 1 worker {w1:.2f} s "
          f"(sum inside the points {inside1:.2f} s), 2 workers {w2:.2f} s: speed-up {w1 / w2:.2f}x (target >= 1.7x)")
    print(f"overhead per task (64 actuator points, 1 worker): {overhead * 1e3:.1f} ms "
          f"(wall {light_wall:.2f} s, {light_inside * 1e3:.1f} ms inside a point; includes writing the file "
          f"and the scatter of the spec); load average {os.getloadavg()[0]:.1f}")
    print(json.dumps({"bench": "sweep", "points": 64, "wall_1_worker_s": round(w1, 3), "wall_2_workers_s": round(w2, 3),
                      "speedup_1_to_2": round(w1 / w2, 3), "target_speedup": 1.7,
                      "overhead_per_task_ms": round(overhead * 1e3, 2), "load_average": round(os.getloadavg()[0], 1),
                      "identical_rows_1_vs_2": True}))


if __name__ == "__main__":
    main()
