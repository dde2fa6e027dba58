"""Time of the forward model: F_A over 1000 strains x 16 pressures, M over 1000 bending
states (target: <= 10 us per strain value, vectorised). Prints the figures."""

import time

import numpy as np

from ocm.actuator import Actuator
from ocm.design import PAPER


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main():
    eps = np.linspace(-0.6, 0.6, 1000)[:, None]
    P = (np.arange(16) * 2000.0)[None, :]
    phi = np.linspace(0.0, 1.5, 1000)
    for inner in ("relaxed", "prescribed"):
        act = Actuator(PAPER, inner=inner)
        act.force(0.0, 0.0)  # warm caches
        t_f = best_of(lambda act=act: act.force(eps, P))
        s = PAPER.l0_m * 1.3
        t_m = best_of(lambda act=act, s=s: act.moment(phi, s, 0.0))
        t_b = best_of(lambda act=act, s=s: act.bend(phi, s, 0.0))
        print(f"[{inner}] F_A 1000 strains x 16 pressures: {t_f * 1e3:.1f} ms = "
              f"{t_f / 1000 * 1e6:.1f} us per strain value ({t_f / 16000 * 1e6:.2f} us per (eps, P) pair)")
        print(f"[{inner}] M over 1000 bending states (Actuator.moment): {t_m * 1e3:.1f} ms = "
              f"{t_m / 1000 * 1e6:.1f} us per state")
        print(f"[{inner}] full bending state with dM/dphi, volume, energy (Actuator.bend): "
              f"{t_b / 1000 * 1e6:.1f} us per state")


if __name__ == "__main__":
    main()
