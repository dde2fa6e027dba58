"""The circle experiment through a serial path against the direct twin, within the noise.

The comparison rule of docs/hardware.md section 7, for any board behind pseudo-terminals
(the Python emulator: ``benchmarks/serial.py --circle``; the firmware in simavr:
``firmware/sim/circle.py``):

1. the circle experiment (:func:`ocm.experiments.trajectories.run_trajectory`) on the plants
   ``make_serial(robot, seed, load)`` returns -- a twin of ``robot`` and ``seed`` behind
   the serial path, with its ground truth on the rig clock and ``mean_delay_s()`` (the
   mean age of the twin state the controller acted on, s), e.g.
   :class:`ocm.hardware.testrig.EmulatedTwinRig`;
2. the same experiment on the direct twin of the same robot and seed at the fixed sensor
   delays (:class:`ocm.hardware.reference.SensorDelay`, the twin's 10 ms steps) just below
   and just above each run's mean delay;
3. the band: [min, max] of those two, widened by 4 sigma of the direct metric over
   ``noise_seeds`` other sensor-noise sequences (plus the unchanged one) and by the tool
   speed times 1 ms (command timing).

Every metric is on the twins' ground truth. Which truth: the serial and the direct runs
use the same twin (robot, mismatch draw, noise) as plant; the controllers use the
robot's nominal model, as in every experiment.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: The twin's sample period (s): the direct twin's sensor delays are multiples of it.
TWIN_PERIOD_S = 0.01
#: Allowance for the command timing of the serial path (s of tool motion).
TIMING_ALLOWANCE_S = 1e-3
#: The circle's tool speed (m/s): radius 40 mm, one lap per 10 s.
CIRCLE_SPEED_M_S = 2 * math.pi * 0.040 / 10.0
KEYS = {"open_loop": "rmse_open_loop_m", "closed_loop": "rmse_closed_loop_m"}


def circle_comparison(make_serial: Callable, *, robot: str = "paper", seed: int = 0, cycles: int = 1,
                      plane_z_m: float = -0.245, noise_seeds: int = 4, safety=None) -> dict:
    """The comparison of the module doc. ``plane_z_m``: the circle's plane (default the
    ``paper`` robot's); ``safety``: the loop's SafetyParams (default a test rig's limits,
    :func:`ocm.experiments.rig.emulated_loop_safety`). Returns {"open_loop" /
    "closed_loop": {"serial_m", "delay_s", "delays_s", "direct_m", "sigma_m", "band_m",
    "inside"}, "serial_plants": the serial plants, in run order (open, closed loop)}."""
    from ocm.experiments import common
    from ocm.experiments.rig import emulated_loop_safety
    from ocm.experiments.trajectories import run_trajectory
    from ocm.hardware.reference import SensorDelay
    from ocm.twin.plant import DigitalTwin, TwinConfig

    base = common.twin_setup(robot, seed, safety=safety or emulated_loop_safety(100.0, common.RATE_HZ))
    cfg = TwinConfig()
    plants: list = []

    def metrics(make_plant, folder):
        m = run_trajectory(dataclasses.replace(base, make_plant=make_plant), "circle", folder, cycles=cycles,
                           plane_z_m=plane_z_m, plot=False)
        return {name: m[key] for name, key in KEYS.items()}

    def serial_plant(load):
        plants.append(make_serial(robot, seed, load))
        return plants[-1]

    def noisy(load, k, delay):
        twin = DigitalTwin(robot, cfg, seed, load)
        twin.sensors.rng = np.random.default_rng(1000 + k)  # the same twin, other noise
        return SensorDelay(twin, delay)

    with tempfile.TemporaryDirectory(prefix="ocm-compare-") as tmp:
        serial = metrics(serial_plant, Path(tmp) / "serial")
        mu = {name: p.mean_delay_s() for name, p in zip(KEYS, plants)}  # run order: open, closed loop
        steps = {name: int(mu[name] // TWIN_PERIOD_S) for name in KEYS}
        needed = sorted({k + j for k in steps.values() for j in (0, 1)})
        direct = {k: metrics(lambda load, k=k: SensorDelay(DigitalTwin(robot, cfg, seed, load), TWIN_PERIOD_S * k),
                             Path(tmp) / f"d{k}") for k in needed}
        lowest = min(steps.values())
        by_noise = [metrics(lambda load, j=j: noisy(load, j, TWIN_PERIOD_S * lowest), Path(tmp) / f"n{j}")
                    for j in range(noise_seeds)]
    out: dict = {"serial_plants": plants}
    for name in KEYS:
        k = steps[name]
        pair = [direct[k][name], direct[k + 1][name]]
        sigma = float(np.std([m[name] for m in by_noise] + [direct[lowest][name]], ddof=1))
        tol = 4 * sigma + CIRCLE_SPEED_M_S * TIMING_ALLOWANCE_S
        lo, hi = min(pair) - tol, max(pair) + tol
        s = serial[name]
        out[name] = {"serial_m": s, "delay_s": mu[name], "delays_s": [TWIN_PERIOD_S * k, TWIN_PERIOD_S * (k + 1)],
                     "direct_m": pair, "sigma_m": sigma, "band_m": [lo, hi],
                     "inside": bool(math.isfinite(s) and lo <= s <= hi)}
    return out


def describe(result: dict, path: str = "over pseudo-terminals") -> list[str]:
    """One printable line per controller of a :func:`circle_comparison` result (mm, ms)."""
    lines = []
    for name, key in KEYS.items():
        r = result[name]
        d = r["delays_s"]
        lines.append(f"  {key:20s} {path} {r['serial_m'] * 1e3:7.3f} mm (mean sensor delay {r['delay_s'] * 1e3:.1f} "
                     f"ms); direct {r['direct_m'][0] * 1e3:.3f} / {r['direct_m'][1] * 1e3:.3f} mm at "
                     f"{d[0] * 1e3:.0f} / {d[1] * 1e3:.0f} ms, noise sigma {r['sigma_m'] * 1e3:.3f} mm; band "
                     f"{r['band_m'][0] * 1e3:.3f}..{r['band_m'][1] * 1e3:.3f} mm: "
                     f"{'inside' if r['inside'] else 'OUTSIDE'}")
    return lines


def _mm(v: float) -> float | None:
    return round(v * 1e3, 4) if math.isfinite(v) else None


def figures(result: dict) -> dict:
    """The JSON-ready figures (mm, ms; None for a run that did not complete) of a
    :func:`circle_comparison` result."""
    return {name: {"serial_mm": _mm(result[name]["serial_m"]),
                   "delay_ms": round(result[name]["delay_s"] * 1e3, 2),
                   "direct_mm": [_mm(v) for v in result[name]["direct_m"]],
                   "band_mm": [_mm(v) for v in result[name]["band_m"]],
                   "inside": result[name]["inside"]} for name in KEYS}
