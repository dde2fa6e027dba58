"""The Markdown report of the experiments: a Table-2-style table (the paper's figures beside
ours), each experiment's settings and figures. Built from the metrics JSON files the
experiments write, so it can be regenerated without rerunning anything."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

FILES = {"rom": "rom_metrics.json", "triangle": "triangle_metrics.json", "circle": "circle_metrics.json",
         "points": "points_metrics.json", "load_ramp": "load_ramp_metrics.json"}
FIGURES = {"rom": ["rom.png"], "triangle": ["triangle_xy.png", "triangle_z_pressures.png"],
           "circle": ["circle_xy.png", "circle_z_pressures.png"], "points": ["points.png"],
           "load_ramp": ["load_ramp.png"]}


def load_metrics(exp_dir) -> dict:
    """{experiment: metrics} of every metrics JSON present in ``exp_dir``."""
    out = {}
    for name, f in FILES.items():
        p = Path(exp_dir) / f
        if p.exists():
            out[name] = json.loads(p.read_text())
    return out


def _mm(x, digits=2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x * 1e3:.{digits}f} mm"


def _num(x, unit="", digits=3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}{unit}"


def table2(m: dict) -> list[str]:
    """Rows of the Table-2-style comparison."""
    rows = ["| Metric (Table 2) | Paper (prototype) | This work (open loop) | This work (closed loop) |",
            "|---|---|---|---|"]
    r = m.get("rom")
    if r:
        p = r["paper"]
        rows.append(f"| ROM size l_max, theta_max (eq. 40) | {_mm(p['l_max_m'])}, {p['theta_max_rad']} rad | "
                    f"{_mm(r['l_max_m'])}, {_num(r['theta_max_rad'], ' rad')} | - |")
        rows.append(f"| ROM RMSE(X, X_hat) (eq. 41) | {_mm(p['rmse_position_m'])} ({p['rmse_position_pct']} %) | "
                    f"{_mm(r['rmse_position_m'])} ({_num(r['rmse_position_pct'], ' %')}); reduced ROM "
                    f"{_mm(r['reduced_rom']['rmse_position_m'])} | - |")
        rows.append(f"| ROM RMSE(q, q_hat) (eqs. 42-43) | {p['rmse_quaternion_rad']} rad ({p['rmse_quaternion_pct']} %) | "
                    f"{_num(r['rmse_quaternion_rad'], ' rad')} ({_num(r['rmse_quaternion_pct'], ' %')}) | - |")
    for shape in ("triangle", "circle"):
        t = m.get(shape)
        if t:
            p = t["paper"]
            rows.append(f"| {shape.capitalize()} tracking RMSE | OL {_mm(p['rmse_open_loop_m'])}, CL "
                        f"{_mm(p['rmse_closed_loop_m'])} | {_mm(t.get('rmse_open_loop_m'))} | "
                        f"{_mm(t.get('rmse_closed_loop_m'))} |")
    pt = m.get("points")
    if pt:
        p = pt["paper"]
        rows.append(f"| 10 random points, 250 g payload, RMSE | OL {_mm(p['rmse_open_loop_m'])}, CL "
                    f"{_mm(p['rmse_closed_loop_m'])} | {_mm(pt.get('rmse_open_loop_m'))} | "
                    f"{_mm(pt.get('rmse_closed_loop_m'))} |")
        rows.append(f"| Points: mean rise / settling time | {p['rise_time_s']} s / {p['settling_time_s']} s | "
                    f"{_num(pt.get('mean_rise_time_open_loop_s'), ' s')} / "
                    f"{_num(pt.get('mean_settling_time_open_loop_s'), ' s')} | "
                    f"{_num(pt.get('mean_rise_time_closed_loop_s'), ' s')} / "
                    f"{_num(pt.get('mean_settling_time_closed_loop_s'), ' s')} |")
    lr = m.get("load_ramp")
    if lr:
        p = lr["paper"]
        rows.append(f"| Orientation under a 0.75 -> 1.80 N ramp, RMSE(q) (eqs. 42-43) | "
                    f"{p['orientation_rmse_closed_loop_rad']} rad ({p['orientation_rmse_closed_loop_pct']} %) | "
                    f"{_num(lr.get('orientation_rmse_open_loop_rad'), ' rad')} "
                    f"({_num(lr.get('orientation_rmse_open_loop_pct'), ' %')}) | "
                    f"{_num(lr.get('orientation_rmse_closed_loop_rad'), ' rad')} "
                    f"({_num(lr.get('orientation_rmse_closed_loop_pct'), ' %')}) |")
        rows.append(f"| Orientation task: rise / settling time | {p['rise_time_s']} s / {p['settling_time_s']} s | "
                    f"{_num(lr.get('rise_time_open_loop_s'), ' s')} / {_num(lr.get('settling_time_open_loop_s'), ' s')} | "
                    f"{_num(lr.get('rise_time_closed_loop_s'), ' s')} / {_num(lr.get('settling_time_closed_loop_s'), ' s')} |")
        rows.append(f"| External force estimate (eqs. 22-23), RMSE vs true | not reported | "
                    f"{_num(lr.get('force_rmse_open_loop_N'), ' N')} | {_num(lr.get('force_rmse_closed_loop_N'), ' N')} |")
    return rows


def _status(mm: dict) -> str:
    st = mm.get("status")
    if not st:
        return ""
    bad = {k: v for k, v in st.items() if v != "completed"}
    return "" if not bad else "**Not completed:** " + "; ".join(f"{k}: {v}" for k, v in bad.items())


def write_report(out_dir, exp_dir, results: dict | None = None) -> Path:
    """Write ``out_dir/report.md`` from the metrics in ``exp_dir`` (or ``results``)."""
    out, exp_dir = Path(out_dir), Path(exp_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = {k: v for k, v in (results or load_metrics(exp_dir)).items() if isinstance(v, dict)}
    src = next((v.get("source") for v in m.values() if v.get("source")), "plant")
    lines = ["# OCM manipulator: the paper's experiments on our plant", "",
             f"Plant: **{src}**. Positions evaluated on: "
             f"{next((v.get('position_source') for v in m.values() if v.get('position_source')), 'n/a')}. "
             "The paper's figures come from its prototype; ours from the digital twin with its default model "
             "mismatch and sensor noise (docs/model.md section 8). Lengths in mm, angles in rad.", ""]
    if results and "runtime_s" in results:
        lines += [f"Total runtime of the experiments: {results['runtime_s']:.1f} s.", ""]
    lines += ["## Table 2, side by side", ""] + table2(m) + [""]
    rel = os.path.relpath(exp_dir, out)
    for name, mm in m.items():
        lines += [f"## {name.replace('_', ' ')}", ""]
        s = _status(mm)
        if s:
            lines += [s, ""]
        keys = [k for k in sorted(mm) if k.startswith(("rmse", "orientation", "force", "mean_", "max_", "l_max",
                                                        "theta_max", "deadline"))]
        for k in keys:
            v = mm[k]
            if isinstance(v, (int, float)) and v is not None:
                lines.append(f"- `{k}` = {v:.6g}")
        if "gains" in mm:
            g = mm["gains"]
            lines.append(f"- settings: kp = {g['kp']}, ki = {g['ki']} 1/s, kd = {g['kd']} s, "
                         f"max correction = {g['max_correction']} (m, rad, rad); lead = {mm.get('lead_s', 'n/a')} s")
        lines.append("")
        for f in FIGURES[name]:
            if (exp_dir / f).exists():
                lines += [f"![{name}]({rel}/{f})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
