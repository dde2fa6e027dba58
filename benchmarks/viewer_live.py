"""Live streaming to the viewer during a 100 Hz closed-loop run on the twin, paced to real time.

Two runs of the same closed-loop circle (the twin of paper_fit, seed 0, one lap of 10 s after the
approach), each paced to wall-clock time (the twin is advanced, then the loop sleeps until the tick's
wall time): one without a viewer, one with `ocm view --live-port` running in its own process and an
SSE client reading its /stream. Printed: the frames per second the client received, and the loop's
deadline misses (the loop's own count: controller step longer than the period) and the ticks that
started more than one period late on the wall clock, with and without the viewer.

Truth: the digital twin (ocm.twin), not the controller's model. Last line: one JSON object.

Run: .venv/bin/python benchmarks/viewer_live.py [--laps 1]
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
import urllib.request
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from ocm.control.loop import run  # noqa: E402
from ocm.control.pd import PDController  # noqa: E402
from ocm.control.reference import positions_to_su  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, PERIOD_S, PLANE_Z_M, circle  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from ocm.viewer import live  # noqa: E402


class Paced:
    """The twin, its ticks held to wall-clock time; counts the ticks that began a period late."""

    def __init__(self, plant, dt):
        self._plant, self.dt, self.late = plant, dt, 0
        self._t0 = self._w0 = None

    def wait_until(self, t):
        self._plant.wait_until(t)
        if self._t0 is None:
            self._t0, self._w0 = t, time.perf_counter()
        lag = time.perf_counter() - (self._w0 + t - self._t0)
        if lag < 0:
            time.sleep(-lag)
        elif lag > self.dt:
            self.late += 1

    def __getattr__(self, name):
        return getattr(self._plant, name)


def frames_reader(url, counter, stop):
    with urllib.request.urlopen(url + "stream", timeout=30) as r:
        for line in r:
            if stop.is_set():
                return
            if line.startswith(b"data:"):
                counter.append(time.perf_counter())


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--laps", type=int, default=1)
    args = ap.parse_args()
    setup = common.twin_setup("paper_fit", 0)
    dt = setup.dt
    t_main = np.arange(int(round(args.laps * PERIOD_S / dt))) * dt
    su_main = positions_to_su(setup.model, t_main, circle(t_main, CIRCLE_RADIUS_M, PLANE_Z_M), "circle")
    t, su, _ = common.with_approach(t_main, su_main, common.rest_su(setup.model), dt=dt)
    ref = common.build_reference(setup, t, su, what="circle")
    table = common.inverse_table(setup, ref)
    out = {}
    for viewer in (False, True):
        plant = Paced(setup.make_plant(LoadSchedule.constant()), dt)
        frames, stop = [], threading.Event()
        if viewer:
            proc, stream, url = live.start_viewer("paper_fit", http_port=0)
            reader = threading.Thread(target=frames_reader, args=(url, frames, stop), daemon=True)
            reader.start()
            time.sleep(1.0)  # the client connected
            loop_plant = live.ViewedPlant(plant, stream)
        else:
            loop_plant = plant
        ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)
        w0 = time.perf_counter()
        res = run(loop_plant, ctrl, ref, setup.safety)
        w1 = time.perf_counter()
        plant.close()
        key = "with_viewer" if viewer else "without_viewer"
        out[f"deadline_misses_{key}"] = int(res.deadline_misses)
        out[f"late_ticks_{key}"] = int(plant.late)
        out[f"ticks_{key}"] = int(res.ticks)
        out[f"completed_{key}"] = bool(res.completed)
        if viewer:
            in_run = [f for f in frames if w0 <= f <= w1]
            out["stream_fps"] = len(in_run) / (w1 - w0)
            out["frames_sent"] = stream.sent
            stop.set()
            live.stop_viewer(proc, stream)
        print(f"{key}: {res.ticks} ticks at 100 Hz in {w1 - w0:.2f} s, deadline misses {res.deadline_misses}, "
              f"ticks a period late {plant.late}" + (f", stream {out['stream_fps']:.1f} frames/s" if viewer else ""))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
