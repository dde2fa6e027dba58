"""The circle experiment over twin seeds through `ocm sweep` (the experiment item): the closed-loop
error distribution against the open-loop one, and a check that a sweep row equals
ocm.experiments.run_experiment run directly with the same seed.

Runs the first SEEDS seeds of examples/sweep_circle_seeds.toml (the full 200-seed spec takes
about 200 x 20 s / workers on a quiet machine: run it with `ocm sweep`). The truth is each seed's
digital twin (its own model with drawn mismatch and sensor noise), not the controller's model.
Run: .venv/bin/python benchmarks/sweep_circle.py [SEEDS]
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ocm.experiments import run_experiment, twin_setup
from ocm.sweep import load_spec, runner, sweep_from_dict

SPEC = Path(__file__).resolve().parents[1] / "examples" / "sweep_circle_seeds.toml"


def main(seeds: int = 8):
    spec = load_spec(SPEC).spec.model_dump()
    spec["axes"] = {"seed": list(range(seeds))}
    with tempfile.TemporaryDirectory() as tmp:
        s = runner.run(sweep_from_dict(spec, "circle seeds"), Path(tmp) / "c.parquet", workers=2, progress=False)
        table, _ = runner.read_results(Path(tmp) / "c.parquet")
        direct = run_experiment("circle", twin_setup("paper_fit", 0), tmp, seed=0, quick=True)
    rows = table.to_pylist()
    assert s.failed == 0, [r["error"] for r in rows]
    same = (rows[0]["rmse_open_loop_m"], rows[0]["rmse_closed_loop_m"]) == \
           (direct["rmse_open_loop_m"], direct["rmse_closed_loop_m"])
    op = np.array([r["rmse_open_loop_m"] for r in rows]) * 1e3
    cl = np.array([r["rmse_closed_loop_m"] for r in rows]) * 1e3
    statuses = {json.dumps(json.loads(r["experiment_metrics_json"])["status"], sort_keys=True) for r in rows}
    print(f"circle on the twin of paper_fit, {seeds} seeds, one cycle: open loop RMSE {op.mean():.2f} mm "
          f"(min {op.min():.2f}, max {op.max():.2f}), closed loop {cl.mean():.2f} mm (min {cl.min():.2f}, "
          f"max {cl.max():.2f}); closed loop better on {int((cl < op).sum())} of {seeds} seeds")
    print(f"seed 0 row == run_experiment directly: {same}; loop statuses: {sorted(statuses)}; {s.wall_s:.0f} s")
    print(json.dumps({"bench": "sweep_circle", "seeds": seeds, "open_loop_rmse_mm_mean": round(float(op.mean()), 3),
                      "open_loop_rmse_mm_max": round(float(op.max()), 3),
                      "closed_loop_rmse_mm_mean": round(float(cl.mean()), 3),
                      "closed_loop_rmse_mm_max": round(float(cl.max()), 3),
                      "closed_better": int((cl < op).sum()), "row_equals_direct_run": same,
                      "wall_s": round(s.wall_s, 1)}))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
