"""Benchmark and accuracy check of the lookup tables (ocm.lut) on the paper design.

Prints: build time; time of single scalar queries (target <= 5 us); time of 10^6
vectorised queries (target <= 0.1 s); the speed-up against solving each query with a
scipy root finder (brentq) on the forward model (~20 queries timed, extrapolated;
target >= 100x); round-trip errors on 10^4 random in-range points (targets: force
<= 1e-3 N, strain <= 1e-4 against a direct root solve; moment <= 1e-5 N m, angle
<= 1e-4 rad).

Run: .venv/bin/python benchmarks/lut.py [--points 10000]
"""

from __future__ import annotations

import argparse
import time
import timeit

import numpy as np
from scipy.optimize import brentq

from ocm.actuator import Actuator
from ocm.design import PAPER
from ocm.lut import LUTGrid, build_lut


def best(fn, number=None, repeat=7) -> float:
    t = timeit.Timer(fn)
    if number is None:
        number, _ = t.autorange()
    return min(t.repeat(repeat=repeat, number=number)) / number


def newton_strain(act, F, P, eps0, lo, hi, iters=8):
    """Direct root solve of F_A(eps, P) = F on the forward model (vectorised Newton, exact dF/dl)."""
    e = eps0.copy()
    for _ in range(iters):
        st = act.axial(np.clip(e, lo, hi), P)
        e = np.clip(e - (st.force - F) / (st.dforce_dl * act.design.l0_m), lo, hi)
    return e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=10_000, help="random points of the accuracy check")
    args = ap.parse_args()
    n = args.points
    act = Actuator(PAPER)
    act.axial(0.0, 0.0)  # compile / warm the model
    act.bend(0.1, PAPER.l0_m, 0.0)

    t0 = time.perf_counter()
    lut = build_lut(PAPER, LUTGrid(), progress=False)
    print(f"build (default grid, relaxed, paper design): {time.perf_counter() - t0:.2f} s")
    print(f"  {lut.summary().splitlines()[2].strip()}")
    print(f"  {lut.summary().splitlines()[4].strip()}")

    # ------------------------------------------------------------------ scalar queries
    print("\nsingle scalar query (best of 7 repeats; target <= 5 us):")
    scal = {
        "strain(F, P)          eq. 24": lambda: lut.strain(10.0, 15_000.0),
        "pressure(F, eps)      eq. 36": lambda: lut.pressure(10.0, 0.1),
        "force(eps, P)         forward": lambda: lut.force(0.1, 15_000.0),
        "dstrain(F, P)         Jacobian": lambda: lut.dstrain(10.0, 15_000.0),
        "phi(M, s)  P = 0      eq. 25": lambda: lut.phi(0.02, 0.04),
        "phi(M, s, P)          eq. 25": lambda: lut.phi(0.02, 0.04, 12_345.0),
        "moment(phi, s, P)     forward": lambda: lut.moment(0.5, 0.04, 12_345.0),
    }
    t_scalar = {}
    for name, fn in scal.items():
        t_scalar[name] = best(fn)
        print(f"  {t_scalar[name] * 1e6:8.2f} us  {name}")

    # ------------------------------------------------------------------ vectorised
    rng = np.random.default_rng(0)
    m = 1_000_000
    e = rng.uniform(*lut.strain_range, m)
    p = rng.uniform(*lut.pressure_range, m)
    F = lut.force(e, p).value
    s = PAPER.l0_m * (1 + rng.uniform(lut._be[0], lut._be[2], m))
    phi = rng.uniform(0, lut._bw[2], m) * s / PAPER.ring_radius
    M = lut.moment(phi, s, p).value
    print("\n10^6 vectorised queries (best of 3; target <= 0.1 s):")
    vec = {
        "strain(F, P)": lambda: lut.strain(F, p),
        "pressure(F, eps)": lambda: lut.pressure(F, e),
        "force(eps, P)": lambda: lut.force(e, p),
        "dstrain(F, P)": lambda: lut.dstrain(F, p),
        "phi(M, s, P)": lambda: lut.phi(M, s, p),
        "moment(phi, s, P)": lambda: lut.moment(phi, s, p),
    }
    for name, fn in vec.items():
        print(f"  {best(fn, number=1, repeat=3):8.3f} s   {name}")

    # ------------------------------------------------------------------ vs a root finder
    k = 20
    lo, hi = lut.strain_range
    Fq, Pq = F[:k], p[:k]

    def solve_all():
        return [brentq(lambda x, f=ff, p=pp: float(act.force(x, p)) - f, lo, hi, xtol=1e-12) for ff, pp in zip(Fq, Pq)]

    t_root = best(solve_all, number=1, repeat=3) / k
    t_lut = t_scalar["strain(F, P)          eq. 24"]
    t_vec = best(lambda: lut.strain(F, p), number=1, repeat=3) / m
    print(f"\nscipy brentq on the forward model: {t_root * 1e3:.2f} ms per query ({k} queries timed)")
    print(f"  speed-up of the scalar LUT query: {t_root / t_lut:,.0f}x  (target >= 100x)")
    print(f"  speed-up per query of the vectorised LUT: {t_root / t_vec:,.0f}x")
    roots = np.array(solve_all())
    print(f"  brentq vs LUT on those {k} queries: max |strain difference| = "
          f"{np.max(np.abs(roots - lut.strain(Fq, Pq).value)):.2e}")

    # ------------------------------------------------------------------ accuracy
    print(f"\nround trip on {n} random in-range points:")
    e = rng.uniform(*lut.strain_range, n)
    p = rng.uniform(*lut.pressure_range, n)
    F = act.force(e, p)
    eq = lut.strain(F, p).value
    ref = newton_strain(act, F, p, eq, lo, hi)
    rt = np.abs(act.force(eq, p) - F)
    print(f"  axial  |F_A(F_A*(F, P), P) - F|  max {rt.max():.2e} N   (target 1e-3 N)")
    print(f"         |eps_LUT - eps_root|      max {np.abs(eq - ref).max():.2e}     (target 1e-4)")
    print(f"         |force(eps, P) - F_A|     max {np.abs(lut.force(e, p).value - F).max():.2e} N")
    pq = lut.pressure(F, e).value
    print(f"  eq. 36 |F_A(eps, P_LUT) - F|     max {np.abs(act.force(e, pq) - F).max():.2e} N, "
          f"|P_LUT - P| max {np.abs(pq - p).max():.2e} Pa")
    e0 = rng.uniform(lut._be[0], lut._be[2], n)
    s = PAPER.l0_m * (1 + e0)
    phi = rng.uniform(0, lut._bw[2], n) * s / PAPER.ring_radius
    pb = rng.uniform(lut._bp[0], lut._bp[2], n)
    Mt = act.bend(phi, s, pb).moment
    ph = lut.phi(Mt, s, pb).value
    print(f"  bend   |F_B(F_B*(M, s), s) - M|  max {np.abs(act.bend(ph, s, pb).moment - Mt).max():.2e} N m "
          f"(target 1e-5 N m)")
    print(f"         |phi_LUT - phi|           max {np.abs(ph - phi).max():.2e} rad (target 1e-4 rad; "
          "phi is the root: M is increasing in phi)")
    print(f"         |moment(phi, s) - F_B|    max {np.abs(lut.moment(phi, s, pb).value - Mt).max():.2e} N m")


if __name__ == "__main__":
    main()
