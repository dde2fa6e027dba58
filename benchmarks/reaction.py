"""Real-time figures of the host safety path through pseudo-terminals (moved out of the tests).

The tests check the safety *logic* on injected clocks (tests/test_rig_clock.py: exact trip
times) and that every fault vents through real pseudo-terminals (tests/test_rig_safety.py,
tests/test_rig_kill.py). How *fast* the host reacts depends on the machine's load, so it
is measured here:

* pauses: the longest wake-up delay of a thread sleeping 5 ms (scheduler and interpreter
  lock) over ``--seconds``, with an emulator and a rig running in the same process, and the
  emulator's and the supervisor's longest loop gaps. These are what the limits of an
  emulated (test) rig allow for (``ocm.hardware.testrig.EMULATED_PAUSE_S``);
* silence: time from the board going silent to the SafetyError, minus the 0.25 s limit
  (real rig limits, examples/rig.toml);
* disappear: time from an IMU vanishing to the SafetyError;
* kill: `ocm emulate` killed under `ocm run ... hold` (separate processes): time to the
  host's exit (the 200 ms figure of docs/hardware.md).

Each figure is the worst of ``--repeat`` trials. Last line: one JSON object (s).

Run: .venv/bin/python benchmarks/reaction.py [--seconds 5] [--repeat 3]
"""

from __future__ import annotations

import sys
from pathlib import Path

# This folder holds serial.py, named like pyserial's package: keep it off the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from ocm.errors import SafetyError  # noqa: E402
from ocm.hardware.devices import FirstOrderModel  # noqa: E402
from ocm.hardware.emulator import Emulator  # noqa: E402
from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402
from ocm.hardware.testrig import emulated_rig_config  # noqa: E402

OCM = [sys.executable, "-c", "from ocm.cli import main; main()"]


def real_limits(em: Emulator) -> dict:
    """A rig config for ``em`` with the safety limits of a real rig (the defaults)."""
    cfg = emulated_rig_config(em)
    cfg.pop("safety", None)
    return load_rig(cfg)


def hold(rig: SerialRig, seconds: float, p: float = 20e3) -> None:
    t0 = rig.time()
    k = 0
    while rig.time() - t0 < seconds:
        k += 1
        rig.wait_until(t0 + 0.01 * k)
        rig.read()
        rig.send_pressures(np.full(rig.n_channels, p))


def until_fault(rig: SerialRig, timeout: float = 5.0) -> float:
    """Keep a 100 Hz loop going until a SafetyError; seconds waited."""
    t0 = time.monotonic()
    try:
        hold(rig, timeout)
    except SafetyError:
        return time.monotonic() - t0
    raise SystemExit("no fault within the timeout")


def pauses(seconds: float) -> dict:
    gaps: list[float] = []
    stop = threading.Event()

    def sleeper() -> None:
        last = time.monotonic()
        while not stop.wait(0.005):
            now = time.monotonic()
            gaps.append(now - last - 0.005)
            last = now

    with Emulator(FirstOrderModel(seed=1)) as em, SerialRig(load_rig(emulated_rig_config(em))) as rig:
        thread = threading.Thread(target=sleeper, daemon=True)
        thread.start()
        hold(rig, seconds)
        stop.set()
        thread.join()
        return {"thread_max_s": max(gaps), "thread_p99_s": float(np.percentile(gaps, 99)),
                "emulator_loop_max_s": em.max_loop_gap_s, "supervisor_tick_max_s": rig._supervisor.max_tick_gap_s}


def silence() -> float:
    with Emulator(FirstOrderModel(seed=4)) as em, SerialRig(real_limits(em)) as rig:
        hold(rig, 0.3)
        em.set_silent("board")
        return until_fault(rig) - rig.config.safety.sensor_timeout_s


def disappear() -> float:
    with Emulator(FirstOrderModel(seed=4)) as em, SerialRig(real_limits(em)) as rig:
        hold(rig, 0.3)
        em.disconnect("imu1")
        return until_fault(rig)


def kill() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rig = folder / "rig.toml"
        emulator = subprocess.Popen([*OCM, "emulate", "--model", "first-order", "--write-rig", str(rig)],
                                    stdout=subprocess.PIPE, text=True)
        for line in emulator.stdout:
            if line.startswith("ready"):
                break
        log = folder / "log.csv"
        host = subprocess.Popen([*OCM, "run", "--rig", str(rig), "hold", "--duration", "60", "--log", str(log),
                                 "--out", str(folder)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            while not (log.exists() and log.read_text().count("\n") > 60):
                if host.poll() is not None:
                    raise SystemExit(f"host ended early: {host.communicate()}")
                time.sleep(0.01)
            t_kill = time.monotonic()
            os.kill(emulator.pid, signal.SIGKILL)
            host.wait(10)
            return time.monotonic() - t_kill
        finally:
            for proc in (host, emulator):
                if proc.poll() is None:
                    proc.kill()
                proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="duration of the pause measurement (s)")
    ap.add_argument("--repeat", type=int, default=3, help="trials of each reaction (the worst is reported)")
    args = ap.parse_args()
    out = {"pauses": pauses(args.seconds)}
    print(f"pauses over {args.seconds:g} s: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in out["pauses"].items()))
    for name, trial, what in (("silence_after_limit_s", silence, "board silence, after the 0.25 s limit"),
                              ("imu_disappear_s", disappear, "IMU disappeared"),
                              ("kill_exit_s", kill, "emulator killed -> host exit")):
        worst = max(trial() for _ in range(args.repeat))
        out[name] = worst
        print(f"{what}: worst of {args.repeat} {worst * 1e3:.1f} ms")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
