"""`make test` on a fresh clone: the wall time a new contributor waits, install included.

A `git clone` of this repository's committed HEAD (or ``--ref``) into a temporary folder, then
`make test` there (:mod:`fresh_clone`): a new venv, the install, the numba warm-up of every kernel
(a cold numba cache), the test extras, ruff, then the suite on every core beside mypy. The LUT
cache is a fresh empty ``OCM_CACHE`` unless ``--shared-lut-cache``. Debian's chromium must be
installed already (`make browser`, as root): its download is not counted.

Prints the wall and CPU time of each phase (install; warm-up; the test extras and ruff; the suite
beside mypy), read from the make output's time stamps (CPU of make's whole process tree, from
/proc), the suite's own summary line and the load average (the machine may be shared, and its
speed changes from hour to hour: compare only runs made close together). Target (issue "a first
run that feels fast"): 4 min.
Run: .venv/bin/python benchmarks/make_test.py [--ref HEAD] [--shared-lut-cache]
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil

import fresh_clone  # this folder's

TARGET_S = 240.0
MARKS = {"warm": "ocm: compiling the numba kernels", "extras": "ocm: warm in",
         "suite": r"\S*/mypy > ", "end": "mypy:"}
PHASES = (("install", None, "warm"), ("warm_up", "warm", "extras"), ("extras_and_ruff", "extras", "suite"),
          ("suite_and_mypy", "suite", "end"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ref", default="HEAD", help="commit to clone (default HEAD)")
    ap.add_argument("--shared-lut-cache", action="store_true", help="keep the user's LUT cache (default: a fresh one)")
    args = ap.parse_args()
    if shutil.which("chromium") is None:
        raise SystemExit("make_test.py: chromium is missing; run `make browser` (as root) first, so that its "
                         "download is not timed")
    tmp, clone, rev = fresh_clone.clone(args.ref, "ocm-test-")
    load0 = os.getloadavg()[0]
    run = fresh_clone.run_make("test", clone, fresh_clone.clean_env(tmp, args.shared_lut_cache), MARKS)
    shutil.rmtree(tmp, ignore_errors=True)
    if run.returncode != 0:
        raise SystemExit(f"make test failed ({run.returncode}) on {rev}:\n{''.join(run.lines[-30:])}")
    missing = [k for k in MARKS if k not in run.stamps]
    if missing:
        raise SystemExit(f"make test's output had no line for the phase marks {missing}: update MARKS")
    at = {**run.stamps, "start": 0.0}
    cpu_at = {**run.cpu_at, "start": 0.0}
    phases = {name: [round(at[e] - at[b or "start"], 1), round(cpu_at[e] - cpu_at[b or "start"], 1)]
              for name, b, e in PHASES}
    phases["end"] = [round(run.wall_s - at["end"], 1), round(run.cpu_s - cpu_at["end"], 1)]
    summary = next((ln.strip() for ln in run.lines if re.match(r"\d+ passed", ln)), "")
    wall = run.wall_s
    print(f"clone {rev}: make test {wall:.1f} s wall ({int(wall // 60)}:{wall % 60:04.1f}), {run.cpu_s:.0f} s CPU, "
          f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; "
          f"LUT cache {'shared' if args.shared_lut_cache else 'fresh'}")
    print("phases (wall, CPU s): " + ", ".join(f"{k} {w:.1f}, {c:.1f}" for k, (w, c) in phases.items()))
    print(f"suite: {summary}")
    print(f"target < {TARGET_S:.0f} s: {'met' if wall < TARGET_S else 'NOT met'}")
    print(json.dumps({"benchmark": "make_test", "commit": rev, "wall_s": round(wall, 1), "cpu_s": round(run.cpu_s, 1),
                      "target_s": TARGET_S, "met": wall < TARGET_S,
                      "lut_cache": "shared" if args.shared_lut_cache else "fresh",
                      "phases_wall_cpu_s": phases, "suite": summary,
                      "load_avg_1min": [round(load0, 2), round(os.getloadavg()[0], 2)], "cpus": os.cpu_count()}))


if __name__ == "__main__":
    main()
