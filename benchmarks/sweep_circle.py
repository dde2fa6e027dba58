"""The circle experiment over twin seeds through `ocm sweep` (the experiment item): the closed-loop
error distribution against the open-loop one, and a check that a sweep row equals
ocm.experiments.run_experiment run directly with the same seed.

Two modes:
- ``benchmarks/sweep_circle.py [SEEDS]``: runs the first SEEDS seeds (default 8) of
  examples/sweep_circle_seeds.toml on 2 workers and checks that the row of seed 0 equals the
  experiment run directly, on the default twin and on a twin without hysteresis (a mismatch axis);
- ``benchmarks/sweep_circle.py --results RESULTS.parquet``: the figures of a run of the spec made
  with `ocm sweep` (the 200 seeds: ``ocm sweep examples/sweep_circle_seeds.toml --out
  out/sweep_circle.parquet --workers 2``, about 200 x 7 s of CPU), complete or interrupted.
The truth is each seed's digital twin (its own model with drawn mismatch and sensor noise), not the
controller's model. Both modes end with one JSON line.
Run: .venv/bin/python benchmarks/sweep_circle.py [SEEDS | --results RESULTS.parquet]
"""

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ocm.experiments import run_experiment, twin_setup
from ocm.sweep import load_spec, runner, sweep_from_dict
from ocm.twin import MismatchParams, TwinConfig

SPEC = Path(__file__).resolve().parents[1] / "examples" / "sweep_circle_seeds.toml"


def summary(rows: list[dict], total: int) -> dict:
    """Open- and closed-loop tracking RMSE (mm) over the rows without an error: mean, median, p95, worst."""
    ok = [r for r in rows if r["error"] is None]
    op = np.array([r["rmse_open_loop_m"] for r in ok]) * 1e3
    cl = np.array([r["rmse_closed_loop_m"] for r in ok]) * 1e3
    status = [json.loads(r["experiment_metrics_json"])["status"] for r in ok]
    tripped = [r["seed"] for r, s in zip(ok, status) if set(s.values()) != {"completed"}]

    def stats(x):
        return {"mean": float(x.mean()), "median": float(np.median(x)), "p95": float(np.percentile(x, 95)),
                "worst": float(x.max()), "best": float(x.min())}

    worst = ok[int(np.argmax(cl))]["seed"]
    return {"seeds": len(ok), "points_total": total, "failed": len(rows) - len(ok), "open_loop_mm": stats(op),
            "closed_loop_mm": stats(cl), "closed_better": int((cl < op).sum()), "tripped_seeds": tripped,
            "closed_worst_seed": worst, "ratio_mean": float(cl.mean() / op.mean())}


def show(s: dict) -> None:
    for name in ("open_loop_mm", "closed_loop_mm"):
        v = s[name]
        print(f"{name[:-3].replace('_', ' ')} RMSE over {s['seeds']} seeds: mean {v['mean']:.2f} mm, median "
              f"{v['median']:.2f}, p95 {v['p95']:.2f}, worst {v['worst']:.2f} (best {v['best']:.2f})")
    print(f"closed loop better on {s['closed_better']} of {s['seeds']} seeds; closed-loop worst case: seed "
          f"{s['closed_worst_seed']}; loops that tripped: {s['tripped_seeds'] or 'none'}; rows with an error: "
          f"{s['failed']}; {s['seeds'] + s['failed']} of {s['points_total']} points done")


def rounded(s: dict) -> dict:
    return {k: ({kk: round(vv, 3) for kk, vv in v.items()} if isinstance(v, dict) else
                round(v, 4) if isinstance(v, float) else v) for k, v in s.items()}


def from_results(path: str) -> None:
    table, meta = runner.read_results(path)
    s = summary(table.to_pylist(), meta["points_total"])
    print(f"{path}: spec {meta['spec']['name']!r} ({meta['status']}), ocm {meta['versions']['ocm']}, "
          f"{meta['workers']} workers, host {meta['host']}, written {meta['written_utc']}")
    show(s)
    print(json.dumps({"bench": "sweep_circle_results", **rounded(s)}))


def main(seeds: int = 8):
    spec = load_spec(SPEC).spec.model_dump()
    spec["axes"] = {"seed": list(range(seeds))}
    # one more point: seed 0 on a twin without hysteresis (a mismatch axis)
    plain = spec | {"name": "circle without hysteresis", "axes": {"seed": [0], "hysteresis": [0.0]}}
    with tempfile.TemporaryDirectory() as tmp:
        s = runner.run(sweep_from_dict(spec, "circle seeds"), Path(tmp) / "c.parquet", workers=2, progress=False)
        runner.run(sweep_from_dict(plain), Path(tmp) / "h.parquet", workers=1, progress=False)
        table, _ = runner.read_results(Path(tmp) / "c.parquet")
        row_h = runner.read_results(Path(tmp) / "h.parquet")[0].to_pylist()[0]
        direct = run_experiment("circle", twin_setup("paper_fit", 0), tmp, seed=0, quick=True)
        cfg = TwinConfig(mismatch=MismatchParams(hysteresis=0.0))
        direct_h = run_experiment("circle", twin_setup("paper_fit", 0, config=cfg), tmp, seed=0, quick=True)
    rows = table.to_pylist()
    assert s.failed == 0 and row_h["error"] is None, [r["error"] for r in rows + [row_h]]

    def rmse(m):
        return m["rmse_open_loop_m"], m["rmse_closed_loop_m"]

    same = rmse(rows[0]) == rmse(direct) and rmse(row_h) == rmse(direct_h)
    (ho, hc), (do, dc) = (np.array(rmse(r)) * 1e3 for r in (row_h, rows[0]))
    print(f"seed 0 without hysteresis: open loop {ho:.2f} mm, closed loop {hc:.2f} mm "
          f"(with the default band: {do:.2f}, {dc:.2f} mm)")
    figures = summary(rows, seeds)
    show(figures)
    print(f"seed 0 rows (default twin, no hysteresis) == run_experiment directly: {same}; {s.wall_s:.0f} s")
    print(json.dumps({"bench": "sweep_circle", **rounded(figures), "row_equals_direct_run": same,
                      "wall_s": round(s.wall_s, 1)}))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--results"]:
        from_results(sys.argv[2])
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
