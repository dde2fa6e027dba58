"""Soak: a long closed-loop run on the digital twin in bounded memory.

The PD controller tracks the circle experiment's reference, repeated for ``--ticks`` control
ticks at 100 Hz (default 10^6 ticks = 2.8 h of plant time), with the loop's log and the twin's
ground truth kept in windows of ``--window`` ticks and streamed to CSV files (in batches of
100 rows or 0.1 s, the defaults of :mod:`ocm.records`) in a temporary folder. Prints the
resident memory at the start and the end, the longest garbage-collector pause, and the 99th
percentile of the time per tick in each tenth of the run, in CPU time of the loop's thread
(judged: flat means nothing in the loop gets slower as the run goes on) and in wall time
(shown: on a shared machine it also holds the time other processes had the core). Targets:
RSS growth < 50 MB, no pause > 20 ms, p99 flat within 20 % (largest tenth / smallest tenth
- 1). Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import gc
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from ocm.control.loop import run
from ocm.control.pd import PDController
from ocm.control.reference import positions_to_su
from ocm.experiments import common
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, PERIOD_S, circle
from ocm.twin.plant import DigitalTwin

#: The circle's plane for the Table 1 (`paper`) robot, which hangs lower than `paper_fit`
#: (the experiments' default plane is `paper_fit`'s).
PAPER_PLANE_Z_M = -0.245


def rss_MB() -> float:
    """Resident set size of this process (MB) from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


class _Cycle:
    """``seq[k]`` for k < n_pre, then the ``period`` entries after it repeated forever."""

    def __init__(self, seq, n_pre: int, period: int):
        self.seq, self.n_pre, self.period = seq, n_pre, period

    def __getitem__(self, k: int):
        return self.seq[k] if k < self.n_pre else self.seq[self.n_pre + (k - self.n_pre) % self.period]


class _Ticks:
    def __init__(self, dt: float):
        self.dt = dt

    def __getitem__(self, k: int) -> float:
        return k * self.dt


class PeriodicReference:
    """A reference of ``n`` ticks from an approach and one circle period of ``ref`` (what the
    loop and the controllers read: ``t[k]``, ``rows[...][k]``, ``dt``, ``len``), in the memory
    of one period."""

    def __init__(self, ref, n_pre: int, period: int, n: int):
        self.dt, self.n = ref.dt, n
        self.t = _Ticks(ref.dt)
        self.rows = {k: _Cycle(v, n_pre, period) for k, v in ref.rows.items()}
        self.payload_kg, self.lead_s = ref.payload_kg, ref.lead_s

    def __len__(self) -> int:
        return self.n


class TimedPlant:
    """The twin with the time of each tick (between successive ``wait_until`` calls) put into
    preallocated arrays -- wall time, and this thread's CPU time (which leaves out the time
    the OS gave the core to other processes) -- and the RSS sampled at every tenth."""

    def __init__(self, plant, n: int):
        self._p, self.n = plant, n
        self.n_channels, self.limits = plant.n_channels, plant.limits
        self.steps = np.zeros(n)
        self.cpu = np.zeros(n)
        self.rss = []
        self._k, self._last, self._last_cpu = 0, None, None

    def wait_until(self, t):
        now, cpu = time.perf_counter(), time.thread_time()
        if self._last is not None and self._k <= self.n:
            self.steps[self._k - 1] = now - self._last
            self.cpu[self._k - 1] = cpu - self._last_cpu
        if self._k % max(1, self.n // 10) == 0:
            self.rss.append(rss_MB())
        self._last, self._last_cpu, self._k = now, cpu, self._k + 1
        self._p.wait_until(t)

    def time(self):
        return self._p.time()

    def read(self):
        return self._p.read()

    def send_pressures(self, p):
        return self._p.send_pressures(p)

    def vent(self):
        self._p.vent()

    def close(self):
        self._p.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1_000_000, help="control ticks (default 10^6)")
    ap.add_argument("--window", type=int, default=1000, help="ticks kept in memory (log and truth)")
    ap.add_argument("--no-files", action="store_true", help="do not stream the log and truth to CSV files")
    args = ap.parse_args()
    n = args.ticks

    setup = common.twin_setup("paper", seed=0)
    dt = setup.dt
    period = int(round(PERIOD_S / dt))
    t_main = np.arange(2 * period) * dt
    su = positions_to_su(setup.model, t_main, circle(t_main, CIRCLE_RADIUS_M, PAPER_PLANE_Z_M))
    t, su, n_pre = common.with_approach(t_main, su, common.rest_su(setup.model), dt=dt)
    base = common.build_reference(setup, t, su)
    table = common.inverse_table(setup, base)
    ref = PeriodicReference(base, n_pre, period, n)
    ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)

    with tempfile.TemporaryDirectory(prefix="ocm-soak-") as folder:
        files = None if args.no_files else Path(folder)
        twin = DigitalTwin("paper", seed=0, truth_window=args.window, truth_path=files and files / "truth.csv")
        plant = TimedPlant(twin, n)
        pauses, started = [], []

        def on_gc(phase, info):  # noqa: ARG001
            if phase == "start":
                started.append(time.perf_counter())
            elif started:
                pauses.append(time.perf_counter() - started.pop())

        gc.collect()
        rss0 = rss_MB()
        gc.callbacks.append(on_gc)
        w0 = time.perf_counter()
        res = run(plant, ctrl, ref, setup.safety, log_window=args.window, log_path=files and files / "loop.csv")
        wall = time.perf_counter() - w0
        gc.callbacks.remove(on_gc)
        rss1 = rss_MB()
        plant.close()
        log_MB = sum(f.stat().st_size for f in Path(folder).iterdir()) / 1e6

    m = max(res.ticks - 1, 1)
    p99 = [float(np.percentile(s, 99)) * 1e3 for s in np.array_split(plant.cpu[:m], 10) if s.size]
    p99_wall = [float(np.percentile(s, 99)) * 1e3 for s in np.array_split(plant.steps[:m], 10) if s.size]
    spread = max(p99) / min(p99) - 1.0
    spread_wall = max(p99_wall) / min(p99_wall) - 1.0
    max_pause = max(pauses, default=0.0) * 1e3
    print(f"{res.ticks} ticks ({res.ticks * dt / 3600:.2f} h of plant time) in {wall:.0f} s wall; status {res.status}"
          f"{'' if res.completed else ': ' + res.message}; logs streamed: {log_MB:.0f} MB")
    print(f"RSS: {rss0:.1f} MB at start, {rss1:.1f} MB at end (growth {rss1 - rss0:+.1f} MB; target < 50 MB); "
          f"per tenth {', '.join(f'{r:.0f}' for r in plant.rss)} MB")
    print(f"GC: {len(pauses)} collections, longest pause {max_pause:.2f} ms (target <= 20 ms)")
    print(f"step CPU time p99 per tenth (ms): {', '.join(f'{x:.3f}' for x in p99)}; spread {spread:.1%} "
          f"(target <= 20 %)")
    print(f"step wall time p99 per tenth (ms): {', '.join(f'{x:.3f}' for x in p99_wall)}; spread "
          f"{spread_wall:.1%} (includes time the shared machine ran other processes)")
    print(json.dumps({"ticks": int(res.ticks), "status": res.status, "wall_s": round(wall, 1),
                      "rss_start_MB": round(rss0, 1), "rss_end_MB": round(rss1, 1),
                      "rss_growth_MB": round(rss1 - rss0, 1), "gc_collections": len(pauses),
                      "gc_max_pause_ms": round(max_pause, 3), "p99_step_cpu_ms_per_tenth": [round(x, 4) for x in p99],
                      "p99_cpu_spread": round(spread, 4), "p99_step_wall_ms_per_tenth": [round(x, 4) for x in p99_wall],
                      "p99_wall_spread": round(spread_wall, 4)}))


if __name__ == "__main__":
    main()
