"""The report's section on the paper's other systems: the vacuum lifting test (Table 3, 10 N at
40 kPa; ``max_load.json``) and the two-segment pick-and-place (Fig. 8D-F; ``pick_place.json``),
the paper's figures beside ours, each figure with the truth that produced it. Built from the
files the experiments write (:func:`ocm.experiments.max_load.run_max_load`,
:func:`ocm.experiments.pick_place.run_experiment_pick_place`), so ``ocm report`` regenerates it."""

from __future__ import annotations

import json
from pathlib import Path

FILES = {"max_load": "max_load.json", "pick_place": "pick_place.json"}
FIGURES = {"max_load": "max_load.png", "pick_place": "pick_place.png"}


def read_json(exp_dir, files: dict) -> dict:
    """{name: contents} of the JSON files ``files`` ({name: file name}) present in ``exp_dir``."""
    out = {}
    for name, f in files.items():
        p = Path(exp_dir) / f
        if p.exists():
            out[name] = json.loads(p.read_text())
    return out


def load_systems(exp_dir) -> dict:
    """{name: metrics} of the systems' JSON files present in ``exp_dir``."""
    return read_json(exp_dir, FILES)


def _max_load(m: dict, fig: str | None) -> list[str]:
    levels = ", ".join(f"{n:.1f} N at {-p / 1e3:g} kPa" for p, n in zip(m["vacuum_Pa"], m["max_payload_N"]))
    ratio = m.get("ratio_to_paper")
    ours = f"{m['max_payload_at_deepest_N']:.1f} N" + ("" if ratio is None else f" ({ratio:.1f} x the paper's)")
    lines = ["### Vacuum lifting (Table 3)", "",
             f"Criterion: {m['criterion']} (robot `{m['robot']}`). Truth: {m['truth']}.", "",
             "| Figure | Paper (Table 3) | This work |", "|---|---|---|",
             f"| Largest load lifted at {-m['paper_table3_vacuum_Pa'] / 1e3:g} kPa vacuum | "
             f"{m['paper_table3_payload_N']:g} N | {ours} |",
             f"| Per vacuum level | not reported | {levels} |",
             f"| Monotone in vacuum | - | {'yes' if m['monotone_in_vacuum'] else 'NO'} |", ""]
    chk = m.get("stack_check")
    if chk:
        lines += ["The compression side at the deepest vacuum, per-layer model against the full N-layer model "
                  "(fold stiffening on): " + "; ".join(
                      f"eps = {c['strain']:g}: {c['per_layer_N']:.1f} N against {c['full_model_N']:.1f} N"
                      for c in chk) + " (docs/model.md section 13, \"Vacuum lifting\", explains the gap to 10 N).", ""]
    else:
        lines += ["The per-layer model against the full N-layer model on the compression side: "
                  "`ocm experiment max-load` (6-20 % less pull in the full model at 40 kPa; docs/model.md section "
                  "13, \"Vacuum lifting\", which also explains the gap to 10 N).", ""]
    return lines + ([f"![max-load]({fig})", ""] if fig else [])


def _pick_place(m: dict, fig: str | None) -> list[str]:
    o, c = m["open_loop"], m["closed_loop"]
    lines = ["### Two-segment pick-and-place (Fig. 8D-F)", "",
             f"Robot `{c['robot']}`, seed {c['seed']}; object: sphere {c['object_diameter_m'] * 1e3:g} mm, "
             f"{c['object_mass_kg'] * 1e3:g} g at ({', '.join(f'{v * 1e3:.1f}' for v in c['object_m'])}) mm. "
             f"Truth: {c['truth']}; plant: {c.get('plant', 'n/a')}. Errors are of the true tool point at each "
             "step's end (orientation: the true tip against the model's at the set point).", "",
             "| Step | Paper (Fig. 8D-F) | Open loop: position / orientation | Closed loop (PID): position / "
             "orientation |", "|---|---|---|---|"]
    for a, b in zip(o["steps"], c["steps"]):
        lines.append(f"| {a['step']} {a['name']} | reached (no error given) | {a['position_error_m'] * 1e3:.2f} mm / "
                     f"{a['orientation_error_rad']:.4f} rad | {b['position_error_m'] * 1e3:.2f} mm / "
                     f"{b['orientation_error_rad']:.4f} rad |")
    grasp = {k: ("held" if r["grasp_success"] else "failed") for k, r in (("o", o), ("c", c))}
    lines += [f"| Grasp | grasped | {grasp['o']} | {grasp['c']} |",
              f"| Task time | within 25 s | {o['duration_s']:.0f} s | {c['duration_s']:.0f} s |", "",
              f"Closed loop below open loop at every step: "
              f"{'yes' if m.get('closed_beats_open_every_step') else 'NO'}. Paper: {m.get('paper', 'n/a')}.", ""]
    for key, r in (("open loop", o), ("closed loop", c)):
        if r["status"] != "completed":
            lines += [f"**Not completed ({key}):** {r['status']}", ""]
    return lines + ([f"![pick-place]({fig})", ""] if fig else [])


def systems_section(exp_dir, rel: str) -> list[str]:
    """Report lines for whichever of the systems' files are in ``exp_dir`` (figures linked as
    ``rel/NAME.png``); no lines if neither is."""
    m = load_systems(exp_dir)
    if not m:
        return []
    lines = ["## The paper's other systems: vacuum lifting and pick-and-place", ""]
    for name, part in (("max_load", _max_load), ("pick_place", _pick_place)):
        if name in m:
            fig = FIGURES[name] if (Path(exp_dir) / FIGURES[name]).exists() else None
            lines += part(m[name], None if fig is None else f"{rel}/{fig}")
    return lines
