"""Closed-loop rate through the emulated rig over pseudo-terminals, with jitter.

The emulator runs as its own process (`ocm emulate`, first-order model, board SENS at
1 kHz, 921600 baud) so it does not share the host's interpreter lock, as a real board
would not. The host is a SerialRig with the full safety supervision. Two loops:

* fixed rate: ``wait_until`` a 250 Hz tick, read, PI step, ``send_pressures``;
* sample-synchronous: block for each new board sample, then read and command.

Printed: achieved rate, period p50/p99/max, late ticks (> 1/2 period), SET->ACK round
trip p50/p99, age of the sample the controller used (p50/p99).

With ``--circle``: the full circle experiment (``ocm.experiments.trajectories``, one
10 s lap) on the digital twin directly and behind an in-process emulator over
pseudo-terminals, same seed, evaluated on the twin's ground truth; prints both metrics
and the direct band they are compared with (docs/hardware.md, "Emulator comparison").

With ``--pi``: a 100 Hz PI loop tracking a 0.5 Hz pressure sine through an in-process
emulator (first-order model) against the same loop on the direct model
(``ModelPlant``) at the fixed sensor delays bracketing the serial run's measured sample
ages (10th / 90th percentile, in the model's 10 ms sample steps), widened by 4 sigma of
5 noise seeds; prints the serial RMSE, the band and the verdict.

The last line is one JSON object with the figures.

Run: .venv/bin/python benchmarks/serial.py [--seconds 5] [--rate-hz 250] [--circle] [--pi RUNS]
"""

from __future__ import annotations

import sys
from pathlib import Path

# This file is named like pyserial's package: keep its folder off the import path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402

import numpy as np  # noqa: E402

from ocm.hardware.rig import SerialRig, load_rig  # noqa: E402

V0, K = 2.5, -2e-5  # the first-order model's Hall map


def start_emulator(folder: Path, rate_hz: float) -> tuple[subprocess.Popen, Path]:
    rig = folder / "rig.toml"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from ocm.cli import main; main()", "emulate", "--model", "first-order",
         "--rate-hz", str(rate_hz), "--baud", "921600", "--imu-rate-hz", "200", "--write-rig", str(rig)],
        stdout=subprocess.PIPE, text=True,
    )
    for line in proc.stdout:
        if line.startswith("ready"):
            return proc, rig
    raise SystemExit(f"emulator did not start (exit code {proc.wait()})")


def controller():
    """A PI step on the Hall voltages (cheap: the benchmark measures the I/O path)."""
    integral = np.zeros(3)

    def step(m, t):
        nonlocal integral
        ref = 20e3 + 10e3 * np.sin(2 * np.pi * 0.5 * t + np.array([0.0, 2.1, 4.2]))
        e = ref - (m.hall_V - V0) / K
        integral = integral + e * 0.004
        return ref + 0.5 * e + 10.0 * integral

    return step


def pi_band(runs: int = 1) -> dict:
    """Serial vs direct PI tracking RMSE (Pa), the comparison rule above."""
    from ocm.hardware.devices import FirstOrderModel
    from ocm.hardware.emulator import Emulator
    from ocm.hardware.reference import ModelPlant, pi_pressure_loop
    from ocm.hardware.testrig import EMULATED_WATCHDOG_S, emulated_rig_config

    phases = np.array([0.0, 2.1, 4.2])
    ref = lambda t: 20e3 + 10e3 * np.sin(2 * np.pi * 0.5 * t + phases)  # noqa: E731
    inverse = FirstOrderModel()  # its Hall map's inverse: the pressure the voltages stand for
    hall = lambda m: inverse.hall_pressures_Pa(m.hall_V)  # noqa: E731

    def rmse(run):
        return float(np.sqrt(np.mean(np.square(run["error_Pa"][run["t"] > 0.5]))))

    results = []
    for k in range(runs):
        with Emulator(FirstOrderModel(seed=1), watchdog_s=EMULATED_WATCHDOG_S) as em:
            with SerialRig(load_rig(emulated_rig_config(em))) as rig:
                run = pi_pressure_loop(rig, ref, hall)
        ages = run["age_s"]
        k_lo = int(np.floor(np.percentile(ages, 10) / 0.01))
        k_hi = max(int(np.ceil(np.percentile(ages, 90) / 0.01)), k_lo + 1)
        direct = {d: [rmse(pi_pressure_loop(ModelPlant(FirstOrderModel(seed=s), sensor_delay_s=d), ref, hall))
                      for s in range(5)] for d in (0.01 * k_lo, 0.01 * k_hi)}
        sigma = max(float(np.std(v, ddof=1)) for v in direct.values())
        lo = min(min(v) for v in direct.values()) - 4 * sigma
        hi = max(max(v) for v in direct.values()) + 4 * sigma
        serial = rmse(run)
        inside = bool(lo <= serial <= hi)
        print(f"PI tracking run {k + 1}: serial RMSE {serial:.0f} Pa (sample age p10/p90 "
              f"{np.percentile(ages, 10) * 1e3:.1f}/{np.percentile(ages, 90) * 1e3:.1f} ms); direct at "
              f"{k_lo * 10}/{k_hi * 10} ms, band {lo:.0f}..{hi:.0f} Pa: {'inside' if inside else 'OUTSIDE'}")
        results.append({"serial_rmse_Pa": serial, "band_Pa": [lo, hi], "inside": inside})
    return {"pi_runs": results, "pi_inside": sum(r["inside"] for r in results)}


def summarise(name: str, starts: list[float], ages: list[float], period: float | None, acks) -> dict:
    starts = np.asarray(starts)
    d = np.diff(starts)
    rate = (len(starts) - 1) / (starts[-1] - starts[0])
    late = int(np.sum(d > 1.5 * period)) if period else 0
    ack = np.asarray(acks)
    print(f"{name}")
    print(f"  achieved rate      {rate:8.1f} Hz over {starts[-1] - starts[0]:.1f} s ({len(starts)} steps)")
    print(f"  period p50 / p99   {np.percentile(d, 50) * 1e3:8.3f} / {np.percentile(d, 99) * 1e3:.3f} ms"
          f"   max {d.max() * 1e3:.3f} ms" + (f", {late} late (> 1.5 periods)" if period else ""))
    print(f"  sample age p50/p99 {np.percentile(ages, 50) * 1e3:8.3f} / {np.percentile(ages, 99) * 1e3:.3f} ms")
    if ack.size:
        print(f"  SET->ACK p50/p99   {np.percentile(ack, 50) * 1e3:8.3f} / {np.percentile(ack, 99) * 1e3:.3f} ms")
    return {"rate_Hz": float(rate), "period_p99_ms": float(np.percentile(d, 99) * 1e3), "late": late,
            "age_p99_ms": float(np.percentile(ages, 99) * 1e3),
            "ack_p99_ms": float(np.percentile(ack, 99) * 1e3) if ack.size else None}


def circle_comparison(seed: int = 0, cycles: int = 1) -> dict:
    """The circle through an in-process emulator over pseudo-terminals against the direct
    twin (:func:`ocm.experiments.serial_compare.circle_comparison`); prints and returns the figures."""
    from ocm.experiments import serial_compare
    from ocm.hardware.devices import twin_device_model
    from ocm.hardware.emulator import Emulator
    from ocm.hardware.testrig import EmulatedTwinRig, emulated_rig_config

    def emulated(robot, seed, load):
        model, cals = twin_device_model(seed, robot, load=load)
        em = Emulator(model).start()
        return EmulatedTwinRig(em, SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=cals))))

    result = serial_compare.circle_comparison(emulated, seed=seed, cycles=cycles)
    print(f"circle experiment, {cycles} lap(s) of 10 s, twin seed {seed}: over pseudo-terminals vs direct")
    print("\n".join(serial_compare.describe(result)))
    return serial_compare.figures(result)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate-hz", type=float, default=250.0, help="fixed control rate")
    ap.add_argument("--board-hz", type=float, default=1000.0, help="emulated board SENS rate")
    ap.add_argument("--circle", action="store_true", help="also compare the full circle experiment")
    ap.add_argument("--pi", type=int, default=0, metavar="RUNS", help="also RUNS PI tracking comparisons")
    args = ap.parse_args()
    figures: dict = {}
    if args.circle:
        figures["circle"] = circle_comparison()
    if args.pi:
        figures.update(pi_band(args.pi))
    with tempfile.TemporaryDirectory() as tmp:
        emulator, rig_file = start_emulator(Path(tmp), args.board_hz)
        try:
            cfg = load_rig(rig_file)
            with SerialRig(cfg) as rig:
                step = controller()
                # fixed-rate loop
                period = 1.0 / args.rate_hz
                starts, ages = [], []
                t0 = rig.time()
                rig.board.ack_latency_s.clear()
                for k in range(int(args.seconds * args.rate_hz)):
                    rig.wait_until(t0 + k * period)
                    now = rig.time()
                    starts.append(now)
                    m = rig.read()
                    ages.append(now - m.t)
                    rig.send_pressures(step(m, now - t0))
                name = f"fixed-rate loop, target {args.rate_hz:g} Hz (board SENS {args.board_hz:g} Hz)"
                figures["fixed_rate"] = summarise(name, starts, ages, period, list(rig.board.ack_latency_s))
                # sample-synchronous loop
                starts, ages = [], []
                rig.board.ack_latency_s.clear()
                t_end = rig.time() + args.seconds
                while rig.time() < t_end:
                    m = rig.wait_new_sample()
                    now = rig.time()
                    starts.append(now)
                    ages.append(now - m.t)
                    rig.send_pressures(step(m, now))
                name = "sample-synchronous loop (one SET per board sample)"
                figures["sample_synchronous"] = summarise(name, starts, ages, None, list(rig.board.ack_latency_s))
                s = rig.stats()
                b = s["board"]
                print(f"  board: {b['samples']} samples, {b['lost_samples']} lost, rejected {b['rejected']}, "
                      f"{b['acks']} ACKs, {b['acks_missed']} missed; fault: {s['fault']}")
        finally:
            emulator.send_signal(signal.SIGTERM)
            emulator.wait(5)
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
