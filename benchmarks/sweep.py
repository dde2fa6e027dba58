"""Benchmark of `ocm sweep` on dask.distributed: the speed-up from 1 to 2 workers on a 64-point
spec (target >= 1.7x on this 2-core machine) and the scheduling overhead per task.

The 64 points are the paper robot at 64 column radii d_m, each computing its workspace on a
1 kPa grid (31^3 = 29791 FK solves), its payload capacity and the actuator figures (about 0.5 s
of one core each: large against dask's few ms per task). The workers are the sweep's own
LocalCluster (``runner.connect``): processes (no shared GIL) of one thread each, ocm's kernels
on one thread in them. Before the clock starts, every worker runs one point itself
(``client.run``: the numba kernels loaded from the cache, the paper LUT read), so the timed runs
measure no compilation or loading. The figure is the best of REPEAT runs.

A loaded machine is told apart by the CPU time: per worker, the CPU seconds (user + system)
its process used during the run, and CPU / wall, the share of a core it got. If the two
workers together get about one core, the machine had no second core to give and the speed-up
says nothing about the code. The client's own CPU time (scheduling, the file rewrites) is
printed too. Overhead per task: 64 points of the actuator figures only (a few ms each) on one
worker: wall time / 64 minus the mean time inside a point.
Run: .venv/bin/python benchmarks/sweep.py [POINTS]   (64 points: about 2 minutes on a quiet 2-core machine)
"""

import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ocm.sweep import runner, sweep_from_dict
from ocm.sweep.menu import run_point

REPEAT = 2


def specs(points: int) -> tuple[dict, dict]:
    """The heavy spec (the speed-up) and the light one (the overhead per task), of ``points`` points."""
    d_m = np.linspace(0.04, 0.08, points).tolist()
    return ({"name": "bench", "compute": ["workspace", "payload", "actuator"], "axes": {"d_m": d_m},
             "workspace": {"step_Pa": 1000.0}}, {"name": "overhead", "compute": ["actuator"], "axes": {"d_m": d_m}})


def _cpu_s() -> float:
    """CPU seconds (user + system) of this process, all its threads."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _warm(spec: dict) -> float:
    """On a worker: one point of ``spec`` (kernels loaded, LUT read); its wall time (s)."""
    sweep = sweep_from_dict(spec)
    row = run_point(sweep, sweep.points[0])
    assert row["error"] is None, row["error"]
    return row["elapsed_s"]


def _threads_in_a_task() -> dict:
    """In a task (a worker's task thread): the threads ocm's kernels would use there, and the BLAS
    setting. ocm's kernel pool (:mod:`ocm.threads`) would split a batch of a million points over
    ``ocm_pool_big_batch`` threads, and does not inside a point (``threads.serial``, as run_point)."""
    from ocm import threads

    with threads.serial():
        in_point = threads.count(10**6, 1)
    return {"ocm_pool_in_a_point": in_point, "ocm_pool_big_batch": threads.count(10**6, 1),
            "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS"),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}


def _pool_started() -> bool:
    """On a worker: did any point split a batch over ocm's kernel threads?"""
    from ocm import threads

    return threads._POOL is not None


def timed(spec: dict, client, tmp: str) -> dict:
    """Best of REPEAT runs of ``spec``: wall (s), the rows, per-worker CPU (s), the client's CPU (s)."""
    best = None
    n = len(client.scheduler_info()["workers"])
    for i in range(REPEAT):
        out = Path(tmp) / f"{spec['name']}_{n}_{i}.parquet"
        cpu0, own0 = client.run(_cpu_s), time.process_time()
        t0 = time.perf_counter()
        runner.run(sweep_from_dict(spec), out, client=client, progress=False)
        wall = time.perf_counter() - t0
        own, cpu1 = time.process_time() - own0, client.run(_cpu_s)
        table, _ = runner.read_results(out)
        assert all(e is None for e in table.column("error").to_pylist()), table.column("error")
        run = {"wall": wall, "rows": table, "cpu": [cpu1[w] - cpu0[w] for w in sorted(cpu0)], "client_cpu": own}
        if best is None or wall < best["wall"]:
            best = run
    return best


def describe(name: str, r: dict) -> str:
    """The run's wall time, each worker's CPU time and share of a core, and the workers' busy fraction:
    the time inside points over workers x wall (near 1: the workers always had a point; their CPU share
    below it: they had a point but not a core)."""
    per = ", ".join(f"{c:.1f} s ({c / r['wall']:.2f} of a core)" for c in r["cpu"])
    busy = float(np.sum(r["rows"].column("elapsed_s").to_numpy())) / (len(r["cpu"]) * r["wall"])
    return (f"{name}: wall {r['wall']:.2f} s; worker CPU {per}; together {sum(r['cpu']) / r['wall']:.2f} cores; "
            f"workers inside a point {busy:.2f} of the time; client CPU {r['client_cpu']:.2f} s")


def main(points: int = 64):
    heavy, light_spec = specs(points)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            client, cluster = runner.connect(None, n, processes=True)
            try:
                warm = client.run(_warm, heavy)
                print(f"{n} worker(s) warm: first point {', '.join(f'{v:.2f} s' for v in warm.values())}")
                if n == 2:
                    print(f"threads in a task: {client.submit(_threads_in_a_task, pure=False).result()}")
                results[n] = timed(heavy, client, tmp)
                pools = client.run(_pool_started)
                print(f"{n} worker(s): a point split a batch over ocm's kernel threads: {any(pools.values())}")
                if n == 1:
                    light = timed(light_spec, client, tmp)
            finally:
                client.close()
                cluster.close()
    r1, r2 = results[1], results[2]
    drop = lambda t: [{k: v for k, v in r.items() if k != "elapsed_s"} for r in t.to_pylist()]  # noqa: E731
    assert drop(r1["rows"]) == drop(r2["rows"]), "1 and 2 workers gave different rows"
    inside = float(np.sum(r1["rows"].column("elapsed_s").to_numpy()))
    light_inside = float(np.mean(light["rows"].column("elapsed_s").to_numpy()))
    overhead = light["wall"] / points - light_inside
    speedup = r1["wall"] / r2["wall"]
    cores1, cores2 = sum(r1["cpu"]) / r1["wall"], sum(r2["cpu"]) / r2["wall"]
    # the CPU time of 2 workers against 1 worker's for the same points (1.0: no parallel overhead)
    cpu_ratio = sum(r2["cpu"]) / sum(r1["cpu"])
    # what the CPU time allows if each worker had a core of its own: an estimate, not a measurement
    cpu_bound = sum(r1["cpu"]) / max(r2["cpu"])
    print(f"{points}-point spec (workspace on a 1 kPa grid, payload, actuator); sum of the times inside the points "
          f"with 1 worker {inside:.2f} s")
    print(describe("1 worker ", r1))
    print(describe("2 workers", r2))
    print(f"speed-up 1 -> 2 workers: {speedup:.2f}x (target >= 1.7x); the 2 workers got {cores2:.2f} cores "
          f"(1 worker: {cores1:.2f}) and used {cpu_ratio:.2f}x the CPU time of 1 worker for the same points"
          + ("" if cores2 > 1.7 else ": the machine did not give the 2 workers two cores, so this speed-up "
                                       "measures the load, not the code"))
    print(f"speed-up the CPU time allows with a core per worker (1 worker's CPU time / the busier of the 2 "
          f"workers'): {cpu_bound:.2f}x (an estimate for a loaded machine, not the measured figure)")
    print(f"overhead per task ({points} actuator points, 1 worker): {overhead * 1e3:.1f} ms "
          f"(wall {light['wall']:.2f} s, {light_inside * 1e3:.1f} ms inside a point; includes the scatter of the "
          f"spec and writing the file); load average {os.getloadavg()[0]:.1f}")
    print(json.dumps({"bench": "sweep", "points": points, "wall_1_worker_s": round(r1["wall"], 3),
                      "wall_2_workers_s": round(r2["wall"], 3), "speedup_1_to_2": round(speedup, 3),
                      "target_speedup": 1.7, "cores_used_1_worker": round(cores1, 2),
                      "cores_used_2_workers": round(cores2, 2),
                      "worker_cpu_s_1": [round(c, 2) for c in r1["cpu"]],
                      "worker_cpu_s_2": [round(c, 2) for c in r2["cpu"]],
                      "cpu_time_ratio_2_vs_1": round(cpu_ratio, 3), "cpu_bound_speedup_estimate": round(cpu_bound, 3),
                      "overhead_per_task_ms": round(overhead * 1e3, 2), "load_average": round(os.getloadavg()[0], 1),
                      "identical_rows_1_vs_2": True}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 64)
