"""Soak: a long closed-loop run on the digital twin in bounded memory.

The PD controller tracks the circle experiment's reference, repeated for ``--ticks`` control
ticks at 100 Hz (default 10^6 ticks = 2.8 h of plant time), with the loop's log and the twin's
ground truth kept in windows of ``--window`` ticks and streamed to CSV files (in batches of
100 rows or 0.1 s, the defaults of :mod:`ocm.records`) in a temporary folder. Prints the
resident memory at the start and the end, the longest garbage-collector pause, and the 99th
percentile of the time per tick in each tenth of the run. Targets: RSS growth < 50 MB, no
pause > 20 ms, p99 flat within 20 % (largest tenth / smallest tenth - 1).

What "p99 flat" is judged on (docs/hardware.md section 8, "Long runs"): the target asks
whether the loop's own cost drifts with the run's age. On a shared machine the p99 of a
tick's CPU time also follows the other processes (cache and core contention, preemption),
which change over a long run as much as anything the loop could do. So beside the loop, in
its thread and interleaved with its ticks (every ``--probe-every`` ticks, outside the timed
ticks), a **young loop** runs the same work -- its own twin (a second instance of the same
seed-0 twin) with its own windowed, streamed records, its own PD controller on the same
table and reference -- one tick at a time; it reaches only 1/probe-every of the loop's
age. Judged: per tenth, the loop's p99 CPU time per tick divided by the young loop's p99
over the same tenth (same moments, same machine); its spread across tenths. Printed too,
unchanged: the raw p99 per tenth in the loop thread's CPU time and in wall time, and their
spreads.
Last line: one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ocm.control.loop import LOG_FIELDS, log_row, run
from ocm.control.pd import PDController
from ocm.control.reference import positions_to_su
from ocm.experiments import common
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, PERIOD_S, circle
from ocm.records import Records
from ocm.twin.plant import DigitalTwin
from proc_tree import rss_MB

#: The circle's plane for the Table 1 (`paper`) robot, which hangs lower than `paper_fit`
#: (the experiments' default plane is `paper_fit`'s).
PAPER_PLANE_Z_M = -0.245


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


class YoungLoop:
    """A second closed loop of the same parts (its own twin, controller and streamed records)
    that :class:`TimedPlant` steps one tick at a time between the soaked loop's ticks: the
    CPU time of a loop that stays young, at the same moments on the same machine."""

    def __init__(self, setup, table, ref, window: int, folder: Path | None):
        self.twin = DigitalTwin("paper", seed=0, truth_window=window,
                                truth_path=folder and folder / "young_truth.csv")
        self.ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, setup.dt)
        self.ctrl.reset()
        self.records = Records(LOG_FIELDS, window, folder and folder / "young_loop.csv")
        self.ref, self.k, self.t0 = ref, 0, self.twin.time()

    def tick(self) -> None:
        """One tick as the loop runs it: wait, read, controller step, command, log row."""
        k, tw = self.k, self.twin
        tw.wait_until(self.t0 + self.ref.t[k])
        m = tw.read()
        cmd = self.ctrl.step(k, m, self.ref)
        applied = tw.send_pressures(np.asarray(cmd.pressures))
        self.records.append(log_row(tw.time() - self.t0, m, cmd, applied, 0.0))
        self.k = k + 1

    def close(self) -> None:
        self.records.close()
        self.twin.close()


class TimedPlant:
    """The twin with the time of each tick (from the end of one ``wait_until`` call's
    bookkeeping to the start of the next) put into preallocated arrays -- wall time, and this
    thread's CPU time (which leaves out the time the OS gave the core to other processes) --
    the RSS sampled at every tenth, and, between ticks, every ``every`` ticks one tick of
    ``young`` with its CPU time (none of this bookkeeping inside the timed ticks)."""

    def __init__(self, plant, n: int, young: YoungLoop | None = None, every: int = 10):
        self._p, self.n = plant, n
        self.n_channels, self.limits = plant.n_channels, plant.limits
        self.steps = np.zeros(n)
        self.cpu = np.zeros(n)
        self.rss = []
        self.young, self.every = young, every
        n_young = n // every + 1 if young is not None else 0
        self.young_cpu, self.young_at = np.zeros(n_young), np.zeros(n_young, dtype=np.int64)
        self.n_young = 0
        self._k, self._last, self._last_cpu = 0, None, None

    def wait_until(self, t):
        now, cpu = time.perf_counter(), time.thread_time()
        k = self._k
        if self._last is not None and k <= self.n:
            self.steps[k - 1] = now - self._last
            self.cpu[k - 1] = cpu - self._last_cpu
        if k % max(1, self.n // 10) == 0:
            self.rss.append(rss_MB())
        if self.young is not None and k % self.every == 0 and self.n_young < self.young_cpu.size:
            c0 = time.thread_time()
            self.young.tick()
            self.young_cpu[self.n_young] = time.thread_time() - c0
            self.young_at[self.n_young] = k
            self.n_young += 1
        self._last, self._last_cpu, self._k = time.perf_counter(), time.thread_time(), k + 1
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
    ap.add_argument("--probe-every", type=int, default=10,
                    help="one tick of the young loop every this many ticks (0: none; then only the raw figures)")
    args = ap.parse_args()
    n = args.ticks
    # a kill (timeout, SIGTERM) unwinds like Ctrl-C, so the streamed files' folder is removed
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    if n < 1000 or args.window < 1 or args.probe_every < 0:
        ap.error(f"--ticks {n} must be >= 1000, --window {args.window} >= 1, --probe-every {args.probe_every} >= 0")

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
        young = YoungLoop(setup, table, ref, args.window, files) if args.probe_every else None
        plant = TimedPlant(twin, n, young, args.probe_every or 1)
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
        if young is not None:
            young.close()
        log_MB = sum(f.stat().st_size for f in Path(folder).iterdir()) / 1e6

    m = max(res.ticks - 1, 1)
    tenths = np.array_split(np.arange(m), 10)
    p99 = [float(np.percentile(plant.cpu[i], 99)) * 1e3 for i in tenths]
    p99_wall = [float(np.percentile(plant.steps[i], 99)) * 1e3 for i in tenths]
    spread = max(p99) / min(p99) - 1.0
    spread_wall = max(p99_wall) / min(p99_wall) - 1.0
    max_pause = max(pauses, default=0.0) * 1e3
    print(f"{res.ticks} ticks ({res.ticks * dt / 3600:.2f} h of plant time) in {wall:.0f} s wall; status {res.status}"
          f"{'' if res.completed else ': ' + res.message}; logs streamed: {log_MB:.0f} MB")
    print(f"RSS: {rss0:.1f} MB at start, {rss1:.1f} MB at end (growth {rss1 - rss0:+.1f} MB; target < 50 MB); "
          f"per tenth {', '.join(f'{r:.0f}' for r in plant.rss)} MB")
    print(f"GC: {len(pauses)} collections, longest pause {max_pause:.2f} ms (target <= 20 ms)")
    print(f"raw: step CPU time p99 per tenth (ms): {', '.join(f'{x:.3f}' for x in p99)}; spread {spread:.1%}")
    print(f"raw: step wall time p99 per tenth (ms): {', '.join(f'{x:.3f}' for x in p99_wall)}; spread "
          f"{spread_wall:.1%} (includes time the shared machine ran other processes)")
    out = {"ticks": int(res.ticks), "status": res.status, "wall_s": round(wall, 1),
           "rss_start_MB": round(rss0, 1), "rss_end_MB": round(rss1, 1), "rss_growth_MB": round(rss1 - rss0, 1),
           "gc_collections": len(pauses), "gc_max_pause_ms": round(max_pause, 3),
           "p99_step_cpu_ms_per_tenth": [round(x, 4) for x in p99], "p99_cpu_spread": round(spread, 4),
           "p99_step_wall_ms_per_tenth": [round(x, 4) for x in p99_wall], "p99_wall_spread": round(spread_wall, 4)}
    if young is not None:
        at, cpu_y = plant.young_at[:plant.n_young], plant.young_cpu[:plant.n_young]
        which = np.clip(np.searchsorted([i[0] for i in tenths], at, side="right") - 1, 0, 9)
        p99_y = [float(np.percentile(cpu_y[which == j], 99)) * 1e3 for j in range(10)]
        ratio = [a / b for a, b in zip(p99, p99_y)]
        spread_y = max(p99_y) / min(p99_y) - 1.0
        judged = max(ratio) / min(ratio) - 1.0
        print(f"young loop ({plant.n_young} ticks, {np.bincount(which, minlength=10).min()}+ per tenth, "
              f"at most {young.k} ticks old): CPU time p99 per tenth (ms): {', '.join(f'{x:.3f}' for x in p99_y)}; "
              f"spread {spread_y:.1%} (the machine alone)")
        print(f"judged: loop p99 / young loop p99 per tenth: {', '.join(f'{x:.3f}' for x in ratio)}; spread "
              f"{judged:.1%} (target <= 20 %); last tenth / first {ratio[-1] / ratio[0] - 1:+.1%}")
        out.update({"young_ticks": int(plant.n_young), "p99_young_cpu_ms_per_tenth": [round(x, 4) for x in p99_y],
                    "p99_young_cpu_spread": round(spread_y, 4), "p99_ratio_per_tenth": [round(x, 4) for x in ratio],
                    "p99_ratio_spread": round(judged, 4), "p99_ratio_last_vs_first": round(ratio[-1] / ratio[0] - 1, 4),
                    "judged_p99_spread": round(judged, 4)})
    else:
        out["judged_p99_spread"] = round(spread, 4)
        print(f"judged: the raw CPU-time spread {spread:.1%} (target <= 20 %; no young loop)")
    out["p99_flat_met"] = out["judged_p99_spread"] <= 0.2
    out["rss_met"], out["gc_met"] = rss1 - rss0 < 50.0, max_pause <= 20.0
    print(json.dumps(out))


if __name__ == "__main__":
    main()
