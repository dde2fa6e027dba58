"""Live streaming to the viewer during a 100 Hz closed-loop run on the twin, paced to real time.

The same closed-loop circle (the twin of paper_fit, seed 0: 3 s approach, one 10 s lap) is run
``--pairs`` times without and with a viewer, alternating (without, with, without, with, ...), so a
change of the machine's load during the benchmark hits both. Each run is paced to wall-clock time
(the twin is advanced, then the loop sleeps until the tick's wall time). With a viewer: `ocm view
--live-port` in its own process (as `ocm experiment ... --view` starts it) and a client on its page.

The client is, by default, Debian's headless chromium on the viewer's page (driven by playwright):
the figures are the frames the page received (its ``liveFrames``: the streaming rate) and the frames
it drew (``liveDrawn``: the page draws the newest frame once per animation frame and skips the rest;
in software WebGL on a loaded machine this is the browser's speed, not the stream's), per second of
the run. Without chromium, ``--client sse`` counts the frames an HTTP client read from ``/stream``.

Printed per run: the loop's deadline misses (its own count: a controller step longer than the
period, or a skipped tick), the ticks that began more than a period late on the wall clock, the
controller step's median / 99th percentile / longest time, and the processor time of the loop's
process, the viewer's process, the client's processes (the client runs in a process of its own, so
it does not share the loop's interpreter) and the whole machine (all cores, busy seconds per wall
second) over the run, to tell the code from the load. Note: on a 2-core machine the browser's
software WebGL takes most of a core, which a real browser on a GPU would not.

Truth: the digital twin (ocm.twin), not the controller's model. Last line: one JSON object.

Run: .venv/bin/python benchmarks/viewer_live.py [--pairs 2] [--client browser|sse]   (about 1-2 min)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
import urllib.request
from pathlib import Path

from proc_tree import cpu_s, machine_busy_s, tree  # (this folder's, before it leaves sys.path)

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402

from ocm.control.loop import run  # noqa: E402
from ocm.control.pd import PDController  # noqa: E402
from ocm.control.reference import positions_to_su  # noqa: E402
from ocm.experiments import common  # noqa: E402
from ocm.experiments.trajectories import CIRCLE_RADIUS_M, PERIOD_S, PLANE_Z_M, circle  # noqa: E402
from ocm.twin.mechanics import LoadSchedule  # noqa: E402
from ocm.viewer import live, page  # noqa: E402


class Paced:
    """The twin, its ticks held to wall-clock time; counts the ticks that began a period late."""

    def __init__(self, plant, dt):
        self._plant, self.dt, self.late, self.worst_lag = plant, dt, 0, 0.0
        self._t0 = self._w0 = None

    def wait_until(self, t):
        self._plant.wait_until(t)
        if self._t0 is None:
            self._t0, self._w0 = t, time.perf_counter()
        lag = time.perf_counter() - (self._w0 + t - self._t0)
        if lag < 0:
            time.sleep(-lag)
        else:
            self.worst_lag = max(self.worst_lag, lag)
            if lag > self.dt:
                self.late += 1

    def __getattr__(self, name):
        return getattr(self._plant, name)


def _client_main(kind, url, exe, frames, drawn, ready, stop):
    """The client, in its own process (not competing with the loop for its interpreter): counts the
    frames into the shared ``frames`` / ``drawn``."""
    if kind == "sse":
        def read():
            with urllib.request.urlopen(url + "stream", timeout=30) as r:
                ready.set()
                for line in r:
                    if line.startswith(b"data:"):
                        frames.value += 1

        threading.Thread(target=read, daemon=True).start()
        stop.wait()
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, args=list(page.CHROMIUM_FLAGS))
        pg = browser.new_page(viewport={"width": 800, "height": 520})
        pg.goto(url)
        pg.wait_for_selector("body[data-ready='1']", timeout=60_000)
        ready.set()
        while not stop.is_set():
            frames.value, drawn.value = pg.evaluate("[ocmViewer.state.liveFrames, ocmViewer.state.liveDrawn]")
            stop.wait(0.2)
        browser.close()


class Client:
    """The viewer's client in a process of its own: ``sse`` reads /stream (no drawing); ``browser`` is
    headless chromium on the viewer's page (frames received and drawn, polled every 0.2 s)."""

    def __init__(self, kind, url, exe):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self.frames, self.drawn = ctx.Value("l", 0), ctx.Value("l", 0)
        self.stop, ready = ctx.Event(), ctx.Event()
        self.proc = ctx.Process(target=_client_main, args=(kind, url, exe, self.frames, self.drawn, ready, self.stop),
                                daemon=True)
        self.proc.start()
        if not ready.wait(120):
            self.close()
            raise RuntimeError(f"the {kind} client did not connect to the viewer")
        time.sleep(1.0)

    def count(self) -> tuple[int, int]:
        return self.frames.value, self.drawn.value

    def pids(self) -> list[int]:
        return tree(self.proc.pid)

    def close(self):
        self.stop.set()
        self.proc.join(timeout=30)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join()


def one_run(setup, ref, table, dt, viewer):
    plant = Paced(setup.make_plant(LoadSchedule.constant()), dt)
    ctrl = PDController(setup.estimator(), table, setup.gains, setup.limits, dt)
    loop_plant = plant if viewer is None else live.ViewedPlant(plant, viewer["stream"])
    pids = [] if viewer is None else [viewer["proc"].pid]
    client_pids = [] if viewer is None else viewer["client"].pids()
    f0 = (0, 0) if viewer is None else viewer["client"].count()
    c_loop, c_view, c_client, c_all = time.process_time(), sum(map(cpu_s, pids)), \
        sum(map(cpu_s, client_pids)), machine_busy_s()
    w0 = time.perf_counter()
    res = run(loop_plant, ctrl, ref, setup.safety)
    wall = time.perf_counter() - w0
    f1 = None if viewer is None else viewer["client"].count()  # (the browser's count is at most 0.2 s old)
    out = {"ticks": int(res.ticks), "completed": bool(res.completed), "deadline_misses": int(res.deadline_misses),
           "late_ticks": int(plant.late), "worst_lag_ms": 1e3 * plant.worst_lag, "wall_s": wall,
           "loop_cpu_s": time.process_time() - c_loop, "viewer_cpu_s": sum(map(cpu_s, pids)) - c_view,
           "client_cpu_s": sum(map(cpu_s, client_pids)) - c_client,
           "machine_busy_cores": (machine_busy_s() - c_all) / wall}
    comp = np.asarray(res.log["compute_s"])
    comp = comp[comp > 0]
    out.update(step_median_ms=1e3 * float(np.median(comp)), step_p99_ms=1e3 * float(np.percentile(comp, 99)),
               step_max_ms=1e3 * float(res.compute_max_s))
    if viewer is not None:
        out["fps"] = (f1[0] - f0[0]) / wall  # frames the client received
        out["fps_drawn"] = (f1[1] - f0[1]) / wall  # frames the page drew (browser client; 0 for sse)
    plant.close()
    return out


def main():
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # the viewer and the browser are stopped (finally)
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=2, help="runs without and with the viewer, alternating")
    ap.add_argument("--client", choices=("browser", "sse"), default="browser")
    args = ap.parse_args()
    exe = page.find_chromium()
    if args.client == "browser" and exe is None:
        sys.exit("benchmarks/viewer_live.py: chromium is missing (`make browser`), or give --client sse")
    setup = common.twin_setup("paper_fit", 0)
    dt = setup.dt
    t_main = np.arange(int(round(PERIOD_S / dt))) * dt
    su_main = positions_to_su(setup.model, t_main, circle(t_main, CIRCLE_RADIUS_M, PLANE_Z_M), "circle")
    t, su, _ = common.with_approach(t_main, su_main, common.rest_su(setup.model), dt=dt)
    ref = common.build_reference(setup, t, su, what="circle")
    table = common.inverse_table(setup, ref)
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start; "
          f"{len(t)} ticks per run at {1 / dt:.0f} Hz; client: {args.client}")
    proc, stream, url = live.start_viewer("paper_fit", http_port=0)
    runs, client = {"without_viewer": [], "with_viewer": []}, None
    try:
        client = Client(args.client, url, exe)
        viewer = {"proc": proc, "stream": stream, "client": client}
        for _ in range(args.pairs):
            for key, v in (("without_viewer", None), ("with_viewer", viewer)):
                r = one_run(setup, ref, table, dt, v)
                runs[key].append(r)
                print(f"{key}: {r['ticks']} ticks in {r['wall_s']:.2f} s, deadline misses {r['deadline_misses']}, "
                      f"ticks a period late {r['late_ticks']} (worst lag {r['worst_lag_ms']:.1f} ms), step "
                      f"median/p99/max {r['step_median_ms']:.2f}/{r['step_p99_ms']:.2f}/{r['step_max_ms']:.2f} ms; "
                      f"CPU s: loop {r['loop_cpu_s']:.2f}, viewer {r['viewer_cpu_s']:.2f}, client "
                      f"{r['client_cpu_s']:.2f}, machine {r['machine_busy_cores']:.2f} cores busy"
                      + (f"; {r['fps']:.1f} frames/s received, {r['fps_drawn']:.1f} drawn" if v else ""))
    finally:
        if client is not None:
            client.close()
        live.stop_viewer(proc, stream)
    w = runs["with_viewer"]
    out = {"client": args.client, "pairs": args.pairs, "stream_fps_min": min(r["fps"] for r in w),
           "stream_fps_mean": float(np.mean([r["fps"] for r in w])),
           "drawn_fps_min": min(r["fps_drawn"] for r in w), "frames_sent": stream.sent,
           "frames_dropped": stream.dropped, "sender_fps": live.FPS}
    for key, rs in runs.items():
        out[f"deadline_misses_{key}"] = sum(r["deadline_misses"] for r in rs)
        out[f"late_ticks_{key}"] = sum(r["late_ticks"] for r in rs)
        out[f"completed_{key}"] = all(r["completed"] for r in rs)
        out[f"step_p99_ms_{key}"] = max(r["step_p99_ms"] for r in rs)
        out[f"loop_cpu_s_{key}"] = sum(r["loop_cpu_s"] for r in rs)
        out[f"machine_busy_cores_{key}"] = float(np.mean([r["machine_busy_cores"] for r in rs]))
    out["viewer_cpu_s"] = sum(r["viewer_cpu_s"] for r in w)
    out["client_cpu_s"] = sum(r["client_cpu_s"] for r in w)
    out["wall_s_with_viewer"] = sum(r["wall_s"] for r in w)
    out["load_average_end"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
