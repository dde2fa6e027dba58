"""`make demo` on a fresh clone: the wall time a new user waits, install included.

A `git clone` of this repository's committed HEAD (or ``--ref``) into a temporary folder, then
`make demo` there: a new venv, the install (uv, or pip where uv cannot be had), the numba warm-up
(``python -m ocm.warm``, a cold numba cache: the clone has no ``__pycache__``) and the demo
itself. By default the LUT cache is a fresh empty ``OCM_CACHE`` too (a new machine: every table
is built); ``--shared-lut-cache`` keeps the user's (a second clone on the same machine). The
installer's download cache is the user's, as on any machine that has installed Python packages
before. Checks that the report and its PNGs exist, and counts the compile notices printed during
the demo itself (``OCM_COMPILE_NOTICE=1``:
a kernel the warm-up did not compile).

Prints the wall and CPU time of each phase (install, warm-up, demo: from the make output's time
stamps; CPU of make's whole process tree, read from /proc at each stamp), the wall and CPU time of
each warm-up lane, the CPU numba spent compiling in each phase and the kernels it compiled during
the demo (``OCM_COMPILE_LOG``), and the load average (the machine may be shared: the wall times are
under that load, the CPU times much less so). Target (issue "a first run that feels fast"): 90 s.
Run: .venv/bin/python benchmarks/demo.py [--ref HEAD] [--shared-lut-cache] [--keep]
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
from pathlib import Path

import fresh_clone  # this folder's

TARGET_S = 90.0
MARKS = {"warm": "ocm: compiling the numba kernels", "demo": "ocm demo:", "done": "report:"}


def compiles(log: Path) -> list[tuple[str, float]]:
    """(kernel, CPU s) of every outermost compile in an ``OCM_COMPILE_LOG`` file, in order."""
    if not log.is_file():
        return []
    return [(ln.split("\t")[1], float(ln.split("\t")[3])) for ln in log.read_text().splitlines() if ln.count("\t") >= 4]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="HEAD", help="commit to clone (default HEAD)")
    ap.add_argument("--shared-lut-cache", action="store_true", help="keep the user's LUT cache (default: a fresh one)")
    ap.add_argument("--keep", action="store_true", help="keep the clone (its path is printed)")
    args = ap.parse_args()
    tmp, clone, rev = fresh_clone.clone(args.ref, "ocm-demo-")
    log = tmp / "compile.log"
    # a kernel the warm-up missed shows as a compile notice during the demo
    env = fresh_clone.clean_env(tmp, args.shared_lut_cache, OCM_COMPILE_NOTICE="1", OCM_COMPILE_LOG=str(log))
    load0 = os.getloadavg()[0]
    log_at: dict[str, int] = {}
    run = fresh_clone.run_make("demo", clone, env, MARKS, at_mark=lambda key: log_at.update({key: len(compiles(log))}))
    wall, cpu, lines, stamps, cpu_at = run.wall_s, run.cpu_s, run.lines, run.stamps, run.cpu_at
    demo_compiles = sum(1 for ln in lines[next((i for i, ln in enumerate(lines) if ln.startswith(MARKS["demo"])),
                                               len(lines)):] if "compiling numba kernels for first use" in ln)
    if run.returncode != 0:
        raise SystemExit(f"make demo failed ({run.returncode}) in {clone}:\n{''.join(lines[-30:])}")
    out = clone / "out"
    pngs = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.png"))
    report = (out / "report.md").read_text()
    missing = [p for p in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report) if not (out / p).is_file()]
    if missing:
        raise SystemExit(f"report.md links missing figures: {missing}")
    metrics = json.loads((out / "demo_metrics.json").read_text())
    demo_t, each = metrics["timings_s"], metrics.get("experiments_s", {})
    lanes: dict[str, list[float]] = {}  # python -m ocm.warm's "  name: wall s (cpu s CPU)", each run of it
    for m in (re.match(r"  ([a-z ]+): ([0-9.]+) s \(([0-9.]+) s CPU\)", ln) for ln in lines):
        if m:
            name = m[1] if m[1] not in lanes else f"{m[1]} (again)"  # a lane that ran twice
            lanes[name] = [float(m[2]), float(m[3])]
    phases = {"install_s": stamps.get("warm", wall), "warm_s": stamps.get("demo", wall) - stamps.get("warm", 0.0),
              "demo_s": wall - stamps.get("demo", 0.0)}
    cpu_phases = {"install_cpu_s": cpu_at.get("warm", cpu),
                  "warm_cpu_s": cpu_at.get("demo", cpu) - cpu_at.get("warm", 0.0),
                  "demo_cpu_s": cpu - cpu_at.get("demo", 0.0)}
    done = compiles(log)
    cut = log_at.get("demo", len(done))
    compile_cpu = {"warm_compile_cpu_s": sum(c for _, c in done[:cut]),
                   "demo_compile_cpu_s": sum(c for _, c in done[cut:])}
    missed: dict[str, float] = {}
    for name, c in done[cut:]:
        missed[name] = missed.get(name, 0.0) + c
    print(f"clone {rev}: make demo {wall:.1f} s wall ({int(wall // 60)}:{wall % 60:04.1f}), {cpu:.0f} s CPU, "
          f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"LUT cache {'shared' if args.shared_lut_cache else 'fresh'}")
    print("phases (wall, CPU s): " + ", ".join(f"{k[:-2]} {v:.1f}, {cpu_phases[k[:-2] + '_cpu_s']:.1f}"
                                            for k, v in phases.items()))
    print(f"numba compiling (CPU s): warm-up {compile_cpu['warm_compile_cpu_s']:.1f}, demo "
          f"{compile_cpu['demo_compile_cpu_s']:.1f}" + (" (" + ", ".join(f"{k} {v:.1f}" for k, v in missed.items())
                                                         + ")" if missed else ""))
    print("demo steps: " + ", ".join(f"{k} {v:.1f} s" for k, v in demo_t.items()))
    print("experiments (wall s in their worker): " + ", ".join(f"{k} {v:.1f}" for k, v in each.items()))
    print("warm-up lanes (wall, CPU s): " + ", ".join(f"{k} {w:.1f}, {c:.1f}" for k, (w, c) in lanes.items()))
    print(f"compile notices during the demo (kernels the warm-up missed): {demo_compiles}")
    print(f"report: {len(pngs)} PNGs, every linked figure present; target < {TARGET_S:.0f} s: "
          f"{'met' if wall < TARGET_S else 'NOT met'}")
    if args.keep:
        print(f"clone kept: {clone}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps({"benchmark": "demo", "commit": rev, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
                      "target_s": TARGET_S, "met": wall < TARGET_S, "lut_cache": "shared" if args.shared_lut_cache
                      else "fresh", **{k: round(v, 1) for k, v in {**phases, **cpu_phases, **compile_cpu}.items()},
                      "demo_steps_s": {k: round(v, 1) for k, v in demo_t.items()}, "experiments_s": each,
                      "warm_lanes_wall_cpu_s": lanes,
                      "pngs": len(pngs),
                      "demo_compile_notices": demo_compiles, "demo_compiled_kernels": sorted(missed),
                      "load_avg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count()}))


if __name__ == "__main__":
    main()
