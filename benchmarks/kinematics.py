"""Micro-benchmark of ocm.robot.kinematics: prints microseconds per call (best of 5 repeats), then
one JSON line with every figure (us).

Run: .venv/bin/python benchmarks/kinematics.py
"""

import json
import timeit

import numpy as np

from ocm.robot import kinematics as k

D = 0.06  # column radius, m
L1 = np.array([0.10, 0.12, 0.14])  # one segment's column lengths, m
LB = np.random.default_rng(0).uniform(0.06, 0.24, (4096, 3))  # a batch of 4096
S, UX, UY = (float(v) for v in k.lengths_to_su(L1, D))
RB = k.segment_transform_from_lengths(LB, D)[..., :3, :3]

CASES = {
    "segment_transform, scalar (S, ux, uy)": lambda: k.segment_transform(S, UX, UY),
    "segment_transform_from_lengths, one segment": lambda: k.segment_transform_from_lengths(L1, D),
    "segment_transform_from_lengths, batch 4096": lambda: k.segment_transform_from_lengths(LB, D),
    "pose_jacobian, one segment": lambda: k.pose_jacobian(L1, D),
    "pose_jacobian, batch 4096": lambda: k.pose_jacobian(LB, D),
    "chain_transform, 2 segments, batch 4096": lambda: k.chain_transform([LB, LB[::-1]], D),
    "chain_jacobian, 2 segments, one pose": lambda: k.chain_jacobian([L1, L1[::-1]], D),
    "rotation_to_quaternion, batch 4096": lambda: k.rotation_to_quaternion(RB),
}

if __name__ == "__main__":
    figures = {}
    for name, fn in CASES.items():
        timer = timeit.Timer(fn)
        number, _ = timer.autorange()
        best = min(timer.repeat(repeat=5, number=number)) / number
        figures[name] = best * 1e6
        print(f"{best * 1e6:10.1f} us  {name}")
    print(json.dumps({"us": figures}))
