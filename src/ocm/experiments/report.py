"""The Markdown report of the experiments: a Table-2-style table (the paper's figures beside
ours), each experiment's settings and figures. Built from the metrics JSON files the
experiments write, so it can be regenerated without rerunning anything."""

from __future__ import annotations

import math
import os
from pathlib import Path

from ocm.experiments.report_systems import read_json, systems_section

FILES = {"ocm": "ocm_metrics.json", "rom": "rom_metrics.json", "triangle": "triangle_metrics.json",
         "circle": "circle_metrics.json", "points": "points_metrics.json", "load_ramp": "load_ramp_metrics.json"}
FIGURES = {"ocm": [], "rom": ["rom.png"], "triangle": ["triangle_xy.png", "triangle_z_pressures.png"],
           "circle": ["circle_xy.png", "circle_z_pressures.png"], "points": ["points.png"],
           "load_ramp": ["load_ramp.png"]}


def load_metrics(exp_dir) -> dict:
    """{experiment: metrics} of every metrics JSON present in ``exp_dir``."""
    return read_json(exp_dir, FILES)


def _mm(x, digits=2) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x * 1e3:.{digits}f} mm"


def _num(x, unit="", digits=3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}g}{unit}"


def controller_name(m: dict) -> str:
    """"PID" if the closed loop ran with integral action (any ki > 0), else "PD" (the paper's)."""
    for v in m.values():
        g = v.get("gains") if isinstance(v, dict) else None
        if g:
            ki = g.get("ki_per_s", 0.0)
            return "PID" if any(k > 0 for k in (ki if isinstance(ki, (list, tuple)) else [ki])) else "PD"
    return "PID"


def _row(metric, paper_ol, paper_cl, ours_ol, ours_cl) -> str:
    return f"| {metric} | {paper_ol} | {paper_cl} | {ours_ol} | {ours_cl} |"


def table2(m: dict) -> list[str]:
    """Rows of the Table-2-style comparison: the paper's open- and closed-loop figures and ours in
    separate cells; figures without a controller (OCM, ROM) in the open-loop cells."""
    ctrl = controller_name(m)
    rows = [f"| Metric (Table 2) | Paper, open loop / model | Paper, closed loop (PD) | This work, open loop / model | "
            f"This work, closed loop ({ctrl}) |", "|---|---|---|---|---|"]
    c = m.get("ocm")
    if c:
        p, tag = c["paper"], f"[{c['source']}]"
        rows.append(_row(f"OCM force error after the fit (eq. 39) {tag}", f"{p['force_error_pct']} % "
                         f"({p['force_error_N']} N)", "-", f"{_num(c['force_error_pct'], ' %')} "
                         f"({_num(c['force_error_N'], ' N')})", "-"))
        rows.append(_row(f"OCM hysteresis (eq. 37) {tag}", f"{p['hysteresis_pct']} %", "-",
                         f"{_num(c['hysteresis_axial_pct'], ' %')} (axial), {_num(c['hysteresis_bending_pct'], ' %')} "
                         "(bending)", "-"))
        rows.append(_row(f"OCM moment error after the fit (eq. 39) {tag}", f"{p['moment_error_pct']} % "
                         f"({p['moment_error_Nm']} N m)", "-", f"{_num(c['moment_error_pct'], ' %')} "
                         f"({_num(c['moment_error_Nm'], ' N m', 2)})", "-"))
    r = m.get("rom")
    if r:
        p = r["paper"]
        rows.append(_row("ROM size l_max (eq. 40; also the eq. 41 normaliser), theta_max",
                         f"{_mm(p['l_max_m'])} as printed (eq. 40 on Table 3's 160 x 160 x 80 mm: 240 mm), "
                         f"{p['theta_max_rad']} rad", "-",
                         f"{_mm(r['l_max_m'])} (model cloud {' x '.join(f'{v * 1e3:.1f}' for v in r['extent_m'])} "
                         f"mm; measured {_mm(r.get('l_max_measured_m'))}), {_num(r['theta_max_rad'], ' rad')} "
                         "(measured)", "-"))
        rows.append(_row("ROM RMSE(X, X_hat) (eq. 41)", f"{_mm(p['rmse_position_m'])} ({p['rmse_position_pct']} %)",
                         "-", f"{_mm(r['rmse_position_m'])} ({_num(r['rmse_position_pct'], ' %')}); reduced ROM "
                         f"{_mm(r['reduced_rom']['rmse_position_m'])}", "-"))
        rows.append(_row("ROM RMSE(q, q_hat) (eqs. 42-43)",
                         f"{p['rmse_quaternion_rad']} rad ({p['rmse_quaternion_pct']} %)", "-",
                         f"{_num(r['rmse_quaternion_rad'], ' rad')} ({_num(r['rmse_quaternion_pct'], ' %')})", "-"))
    for shape in ("triangle", "circle"):
        t = m.get(shape)
        if t:
            p = t["paper"]
            rows.append(_row(f"{shape.capitalize()} tracking RMSE", _mm(p["rmse_open_loop_m"]),
                             _mm(p["rmse_closed_loop_m"]), _mm(t.get("rmse_open_loop_m")),
                             _mm(t.get("rmse_closed_loop_m"))))
    pt = m.get("points")
    if pt:
        p = pt["paper"]
        rows.append(_row("10 random points, 250 g payload, RMSE", _mm(p["rmse_open_loop_m"]),
                         _mm(p["rmse_closed_loop_m"]), _mm(pt.get("rmse_open_loop_m")),
                         _mm(pt.get("rmse_closed_loop_m"))))
        rows.append(_row("Points: mean rise / settling time", "-", f"{p['rise_time_s']} s / {p['settling_time_s']} s",
                         f"{_num(pt.get('mean_rise_time_open_loop_s'), ' s')} / "
                         f"{_num(pt.get('mean_settling_time_open_loop_s'), ' s')}",
                         f"{_num(pt.get('mean_rise_time_closed_loop_s'), ' s')} / "
                         f"{_num(pt.get('mean_settling_time_closed_loop_s'), ' s')}"))
    lr = m.get("load_ramp")
    if lr:
        p = lr["paper"]
        rows.append(_row("Orientation under a 0.75 -> 1.80 N ramp, RMSE(q) (eqs. 42-43)", "-",
                         f"{p['orientation_rmse_closed_loop_rad']} rad ({p['orientation_rmse_closed_loop_pct']} %)",
                         f"{_num(lr.get('orientation_rmse_open_loop_rad'), ' rad')} "
                         f"({_num(lr.get('orientation_rmse_open_loop_pct'), ' %')})",
                         f"{_num(lr.get('orientation_rmse_closed_loop_rad'), ' rad')} "
                         f"({_num(lr.get('orientation_rmse_closed_loop_pct'), ' %')})"))
        rows.append(_row("Orientation task: rise / settling time", "-",
                         f"{p['rise_time_s']} s / {p['settling_time_s']} s",
                         f"{_num(lr.get('rise_time_open_loop_s'), ' s')} / "
                         f"{_num(lr.get('settling_time_open_loop_s'), ' s')}",
                         f"{_num(lr.get('rise_time_closed_loop_s'), ' s')} / "
                         f"{_num(lr.get('settling_time_closed_loop_s'), ' s')}"))
        rows.append(_row("External force estimate (eqs. 22-23), RMSE vs true", "not reported", "not reported",
                         _num(lr.get("force_rmse_open_loop_N"), " N"), _num(lr.get("force_rmse_closed_loop_N"), " N")))
    return rows


def _both(cell) -> tuple[str, str]:
    """``cell(controller)`` for the open and the closed loop."""
    return cell("open_loop"), cell("closed_loop")


def _timing_row(label: str, paper: dict, m: dict, prefix: str) -> tuple[str, str, str, str]:
    """(label, the paper's rise / settling time, open loop's, closed loop's) of one experiment's metrics
    ``{prefix}rise_time_{controller}_s`` and ``{prefix}settling_time_{controller}_s``."""
    return (label, f"- / {paper['rise_time_s']} s, {paper['settling_time_s']} s",
            *_both(lambda c: f"{_num(m.get(f'{prefix}rise_time_{c}_s'), ' s')}, "
                             f"{_num(m.get(f'{prefix}settling_time_{c}_s'), ' s')}"))


def _truth_cells(m: dict) -> list[tuple[str, str, str, str]]:
    """(metric, paper, open loop, closed loop) cells of one truth's metrics, for :func:`truths_section`."""
    rows = []
    for shape in ("triangle", "circle"):
        t = m.get(shape)
        if t:
            p = t["paper"]
            rows.append((f"{shape.capitalize()} RMSE", f"{_mm(p['rmse_open_loop_m'])} / {_mm(p['rmse_closed_loop_m'])}",
                         *_both(lambda c, t=t: _mm(t.get(f"rmse_{c}_m")))))
    pt = m.get("points")
    if pt:
        p = pt["paper"]
        rows.append(("10 points, 250 g, RMSE", f"{_mm(p['rmse_open_loop_m'])} / {_mm(p['rmse_closed_loop_m'])}",
                     *_both(lambda c: _mm(pt.get(f"rmse_{c}_m")))))
        rows.append(_timing_row("Points: mean rise / settling", p, pt, "mean_"))
    lr = m.get("load_ramp")
    if lr:
        p = lr["paper"]
        rows.append(("Load ramp RMSE(q)", f"- / {p['orientation_rmse_closed_loop_rad']} rad",
                     *_both(lambda c: _num(lr.get(f"orientation_rmse_{c}_rad"), " rad"))))
        rows.append(_timing_row("Load ramp: rise / settling", p, lr, ""))
    r = m.get("rom")
    if r:
        rows.append(("ROM RMSE(X, X_hat)", f"{_mm(r['paper']['rmse_position_m'])} / -", _mm(r["rmse_position_m"]), "-"))
    return rows


def truths_section(by_source: dict) -> list[str]:
    """A table of the open- and closed-loop figures of several runs side by side, one pair of columns
    per run (``by_source``: {plant label: {experiment: metrics}}, e.g. the three truths of the twin),
    the paper's (open / closed loop) beside them. A run that tripped shows its figure as n/a and is
    named below the table."""
    rows = {src: _truth_cells(m) for src, m in by_source.items()}
    cells = {src: {row[0]: row[2:] for row in r} for src, r in rows.items()}
    metrics, paper = [], {}
    for r in rows.values():
        for name, pap, *_ in r:
            if name not in paper:
                metrics.append(name)
                paper[name] = pap
    head = "| Metric | Paper (open / closed loop) | " + " | ".join(f"{s}: open loop | {s}: closed loop"
                                                             for s in by_source) + " |"
    lines = ["## The truths side by side", "",
             "The same experiments on each plant (columns: the plant's label, as its metrics name it). Lengths "
             "in mm; rise (10-90 %) and settling (5 % band) times in s.", "", head,
             "|---|---|" + "---|---|" * len(by_source)]
    for name in metrics:
        row = [name, paper[name]]
        for src in by_source:
            row += list(cells[src].get(name, ("-", "-")))
        lines.append("| " + " | ".join(row) + " |")
    bad = [f"{src}, {k}: {_status(mm)}" for src, m in by_source.items() for k, mm in m.items() if _status(mm)]
    return lines + [""] + ([f"- {b}" for b in bad] + [""] if bad else [])


def designs_section() -> list[str]:
    """The two built-in designs and why both exist (two sentences)."""
    import tomllib

    from ocm.design import PAPER, PAPER_FIT, PAPER_FIT_FILE
    from ocm.robot.config import load_robot

    fit = tomllib.loads(PAPER_FIT_FILE.read_text())["fit"]
    s = fit["parameters"].get("stiffness_scale", 1.0)
    seg = load_robot("paper_fit").segments[0]
    spacer = seg.spacer_m
    theta = next(r for r in fit["residuals"] if r["name"].startswith("theta_max"))
    dz = next(r for r in fit["residuals"] if r["name"] == "extent dz (m)")
    return ["## Designs", "",
            f"`paper` is Table 1 read as printed (k_b = {PAPER.k_b_N_per_m:g} N/m, k_h = {PAPER.k_h_N:g} N) and gives "
            f"the actuator-level results, but with it a hanging OCM reaches its +0.6 strain stop at 4-5 kPa, so "
            f"99 % of the paper's 0-30 kPa workspace sweep sits at the stops. `paper_fit` multiplies both "
            f"stiffnesses by {s:.3g} (k_b = {PAPER_FIT.k_b_N_per_m:.4g} N/m, k_h = {PAPER_FIT.k_h_N:.4g} N) and sets "
            f"the caps' rigid length to {spacer * 1e3:.1f} mm per floor, fitted by `ocm fit robot paper` to Table 3's "
            "workspace and Table 2's theta_max over 0-30 kPa, and runs every robot-level step and experiment here "
            f"(docs/model.md section 7, \"Calibrated design\"). Its workspace depth ({dz['model'] * 1e3:.0f} mm) "
            f"misses Table 3's {dz['target'] * 1e3:.0f} mm: "
            "in a three-column constant-curvature segment the depth is the stroke that also sets the largest bend, "
            f"and Table 2's theta_max of {theta['target']:.3f} rad allows only 3 d theta / 2 = "
            f"{1.5 * seg.d_m * theta['target'] * 1e3:.0f} mm, so the fit is a compromise between the two (section 7, "
            "\"Which figures conflict\").", ""]


def _status(mm: dict) -> str:
    st = mm.get("status")
    if not st:
        return ""
    bad = {k: v for k, v in st.items() if v != "completed"}
    return "" if not bad else "**Not completed:** " + "; ".join(f"{k}: {v}" for k, v in bad.items())


def write_report(out_dir, exp_dir, results: dict | None = None, compare=()) -> Path:
    """Write ``out_dir/report.md`` from the metrics in ``exp_dir`` (or ``results``); ``compare``: more
    folders of metrics (runs on other truths), tabled beside this one (:func:`truths_section`)."""
    out, exp_dir = Path(out_dir), Path(exp_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = {k: v for k, v in (results or load_metrics(exp_dir)).items() if isinstance(v, dict) and k in FILES}
    src = next((v.get("source") for k, v in m.items() if k != "ocm" and v.get("source")), "plant")
    lines = ["# OCM manipulator: the paper's experiments on our plant", "",
             f"Plant: **{src}**. Positions evaluated on: "
             f"{next((v.get('position_source') for v in m.values() if v.get('position_source')), 'n/a')}. "
             "The paper's figures come from its prototype; ours from the digital twin with its default model "
             "mismatch and sensor noise (docs/model.md section 8). Lengths in mm, angles in rad.", ""]
    if results and "runtime_s" in results:
        lines += [f"Total runtime of the experiments: {results['runtime_s']:.1f} s.", ""]
    lines += designs_section()
    lines += ["## Table 2, side by side", ""] + table2(m) + [""]
    if compare:
        runs = {src: m}
        for d in compare:
            other = load_metrics(d)
            label = next((v.get("source") for k, v in other.items() if k != "ocm" and v.get("source")), str(d))
            runs[label if label not in runs else f"{label} ({d})"] = other
        lines += truths_section(runs)
    rel = os.path.relpath(exp_dir, out)
    for name, mm in m.items():
        lines += [f"## {name.replace('_', ' ')}", ""]
        s = _status(mm)
        if s:
            lines += [s, ""]
        if name == "load_ramp" and "orientation_sensor_error_closed_loop_rad" in mm:
            lines += ["The closed loop holds its estimate of the orientation, so it can do no better than its "
                      "sensors: `orientation_sensor_error_*_rad` is the RMS angle between the estimate and the "
                      "true orientation (docs/model.md section 8).", ""]
        keys = [k for k in sorted(mm) if k.startswith(("rmse", "orientation", "force", "mean_", "max_", "l_max",
                                                        "theta_max", "deadline", "hysteresis",
                                                        "moment"))]
        for k in keys:
            v = mm[k]
            if isinstance(v, (int, float)) and v is not None:
                lines.append(f"- `{k}` = {v:.6g}")
        if "gains" in mm:
            g = mm["gains"]
            mc = g["max_correction"]
            lines.append(f"- settings: kp = {g['kp']}, ki = {g['ki_per_s']} 1/s, kd = {g['kd_s']} s, max correction "
                         f"= ({mc['S_m']}, {mc['ux_rad']}, {mc['uy_rad']}) (m, rad, rad); "
                         f"lead = {mm.get('lead_s', 'n/a')} s")
        lines.append("")
        for f in FIGURES[name]:
            if (exp_dir / f).exists():
                lines += [f"![{name}]({rel}/{f})", ""]
    lines += systems_section(exp_dir, rel)  # Table 3's vacuum lifting, Fig. 8's pick-and-place
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def views_section(views: dict, report_dir) -> list[str]:
    """Report lines linking the exported 3-D views (:func:`ocm.viewer.views.add_to_report`'s result:
    self-contained HTML files) with the still image of each kind, or the reason there is none."""
    def rel(p) -> str:
        return Path(os.path.relpath(p, report_dir)).as_posix()

    lines = ["## 3-D views", "",
             "Self-contained pages (`ocm view --export`): open one in a browser, no server and no network needed.", ""]
    if views.get("replay_note"):
        lines += [f"No replays: {views['replay_note']}.", ""]
    if views.get("stills_note"):
        lines += [f"**No still images:** {views['stills_note']}.", ""]
    for v in views["views"]:
        lines.append(f"- [{v['title']}]({rel(v['html'])})")
    lines.append("")
    for v in views["views"]:
        if v.get("png"):
            lines += [f"[![still of the {v['kind']} view]({rel(v['png'])})]({rel(v['html'])})", ""]
    s = views["seconds"]
    lines += [f"(Pages written in {s['export']:.1f} s, stills taken in {s['stills']:.1f} s; {s['cpu']:.1f} s of "
              "processor time, chromium included.)", ""]
    return lines


def add_views(report_path, views: dict) -> Path:
    """Append :func:`views_section` to the report at ``report_path``."""
    path = Path(report_path)
    path.write_text(path.read_text().rstrip("\n") + "\n\n" + "\n".join(views_section(views, path.parent)) + "\n")
    return path
