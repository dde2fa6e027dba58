"""Gripper finger: the per-layer side-held model against the full N-layer model (ocm.stack).

Prints, per pressure, the free finger angle of both models and the fingertip distance, then ONE
JSON line. Run: .venv/bin/python benchmarks/gripper.py
"""

from __future__ import annotations

import json
import time

from ocm.gripper.check import stack_free_angle
from ocm.gripper.grasp import Gripper


def main() -> None:
    g = Gripper()
    rows = []
    for P in (10e3, 20e3, 30e3):
        t = time.perf_counter()
        r = stack_free_angle(g.finger, P)
        r["seconds"] = time.perf_counter() - t
        rows.append(r)
        print(f"{P / 1e3:4.0f} kPa: phi per-layer {r['phi_layer_rad']:.4f} rad, "
              f"full model {r['phi_stack_rad']:.4f} rad "
              f"({r['phi_stack_rad'] - r['phi_layer_rad']:+.4f}), fingertips {r['tip_distance_m'] * 1e3:.3f} mm apart "
              f"({r['seconds']:.1f} s)")
    print(json.dumps({"design": g.design.name, "rows": rows,
                      "max_dphi_rad": max(abs(r["phi_stack_rad"] - r["phi_layer_rad"]) for r in rows),
                      "max_tip_distance_m": max(r["tip_distance_m"] for r in rows)}))


if __name__ == "__main__":
    main()
