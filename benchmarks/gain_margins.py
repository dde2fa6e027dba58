"""Stability margins of the closed loop on the quasi-static twin, for the default gains and the former ones.

The loop per configuration axis, linearised (docs/model.md section 11, "Default gains"): the PID of
:mod:`ocm.control.pd` (``kp + ki/s + kd s / (1 + tau_d s)``) in series with the twin's command delay
(its latency, half a control period for the hold, half a simulation step) and regulator lag
(:class:`ocm.twin.regulator.RegulatorParams`, first order) and its mechanics
(:class:`ocm.twin.mechanics.MechanicsParams`, second order toward the equilibrium; the model's static
gain taken as exact). Prints the gain margin, phase margin, peak sensitivity and the sensitivity at
0.1 Hz (the trajectories' rate) for each set, then ONE JSON line. Runs in about a second:

    .venv/bin/python benchmarks/gain_margins.py
"""

from __future__ import annotations

import json
import math

import numpy as np

from ocm.control.pd import Gains
from ocm.experiments.common import RATE_HZ
from ocm.twin.mechanics import MechanicsParams
from ocm.twin.plant import TwinConfig
from ocm.twin.regulator import RegulatorParams


def loop(w, gains: Gains, delay_s: float, reg: RegulatorParams, mech: MechanicsParams):
    """Open-loop frequency response L(jw) of one axis (w in rad/s)."""
    s = 1j * w
    kp, ki, kd = gains.kp[0], gains.ki[0], gains.kd[0]
    c = kp + ki / s + kd * s / (1.0 + gains.derivative_tau_s * s)
    wn = 2.0 * math.pi * mech.f_n_Hz
    plant = np.exp(-delay_s * s) / (1.0 + reg.tau_s * s) * wn ** 2 / (s ** 2 + 2.0 * mech.zeta * wn * s + wn ** 2)
    return c * plant


def margins(gains: Gains) -> dict:
    cfg = TwinConfig()
    sim_dt = 1.0 / (cfg.imu.rate_Hz * cfg.substeps)
    delay = cfg.latency_s + 0.5 / RATE_HZ + 0.5 * sim_dt
    w = np.logspace(-2, 3, 40000)
    L = loop(w, gains, delay, cfg.regulator, cfg.mechanics)
    phase = np.unwrap(np.angle(L))
    k180 = int(np.argmin(np.abs(phase + math.pi)))
    k1 = int(np.argmin(np.abs(np.abs(L) - 1.0)))
    S = np.abs(1.0 / (1.0 + L))
    return {"kp": gains.kp[0], "ki_per_s": gains.ki[0], "kd_s": gains.kd[0], "delay_s": delay,
            "gain_margin": float(1.0 / abs(L[k180])), "phase_crossover_Hz": float(w[k180] / (2 * math.pi)),
            "phase_margin_deg": float(180.0 + math.degrees(phase[k1])),
            "peak_sensitivity": float(S.max()), "peak_at_Hz": float(w[int(np.argmax(S))] / (2 * math.pi)),
            "sensitivity_at_0.1Hz": float(S[int(np.argmin(np.abs(w - 2 * math.pi * 0.1)))])}


def main() -> None:
    sets = {"default": Gains(), "former (0.8, 6, 0.1)": Gains(kp=(0.8,) * 3, ki=(6.0,) * 3, kd=(0.1,) * 3)}
    out = {}
    for name, g in sets.items():
        m = margins(g)
        out[name] = m
        print(f"{name:22s} kp {m['kp']:.2f} ki {m['ki_per_s']:.1f} 1/s kd {m['kd_s']:.2f} s: gain margin "
              f"{m['gain_margin']:.2f} at {m['phase_crossover_Hz']:.2f} Hz, phase margin "
              f"{m['phase_margin_deg']:.0f} deg, "
              f"peak sensitivity {m['peak_sensitivity']:.2f} at {m['peak_at_Hz']:.2f} Hz, |S(0.1 Hz)| "
              f"{m['sensitivity_at_0.1Hz']:.3f}")
    print(json.dumps({"benchmark": "gain_margins", **{k.split()[0]: v for k, v in out.items()}}))


if __name__ == "__main__":
    main()
