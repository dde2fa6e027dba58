"""Benchmark of the full N-layer stack solver (ocm.stack): the displacement path 40 mm ->
20 mm in 40 increments at 0 Pa and at 30 kPa for the built-in design (n = 4, N = 10),
and the same 0 Pa path for N = 20 (cost per layer should not grow). Best of 5 repeats,
after one warm-up run (numba compilation / cache load). The last line printed is one
JSON object.

Run: .venv/bin/python benchmarks/stack.py
"""

import json
import time

import numpy as np

from ocm.design import PAPER
from ocm.stack import Stack


def best_time(stack, lengths, pressure, repeat=5):
    stack.path(lengths, pressure)  # warm-up
    times, iters = [], 0
    for _ in range(repeat):
        t0 = time.perf_counter()
        states = stack.path(lengths, pressure)
        times.append(time.perf_counter() - t0)
        iters = sum(s.iterations for s in states)
    return min(times), iters


if __name__ == "__main__":
    lengths = np.linspace(0.040, 0.020, 41)  # 40 increments of 0.5 mm
    s10 = Stack(PAPER)
    t0, it0 = best_time(s10, lengths, 0.0)
    t30, it30 = best_time(s10, lengths, 30e3)
    d20 = PAPER.replace(N=20, l0_m=0.080)  # same layers, twice as many
    t20, _ = best_time(Stack(d20), 2 * lengths, 0.0)
    print(f"N = 10, 0 Pa:   {t0 * 1e3:8.1f} ms  ({it0} Newton iterations)")
    print(f"N = 10, 30 kPa: {t30 * 1e3:8.1f} ms  ({it30} Newton iterations, pressure ramp included)")
    print(f"N = 20, 0 Pa:   {t20 * 1e3:8.1f} ms  (ratio to N = 10: {t20 / t0:.2f})")
    print(json.dumps({
        "n10_compress_0Pa_s": round(t0, 5),
        "n10_compress_30kPa_s": round(t30, 5),
        "newton_iterations": it0,  # N = 10, 0 Pa path
        "n20_compress_0Pa_s": round(t20, 5),
    }))
