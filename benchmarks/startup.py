"""Cold start and CLI latency.

Prints:
* first-run compile: ``python -m ocm.warm`` with a fresh, empty ``NUMBA_CACHE_DIR`` (every
  kernel the CLI and the demo use compiled; the default LUT already cached, so this is the
  compile time, which ``make`` spends once at install);
* warm start-up of single CLI commands (wall time of the whole process, best and median of
  ``--repeat`` runs, and its CPU time, user + system): ``ocm lut query`` on the default LUT,
  ``ocm robot fk`` and ``ocm robot ik`` (target <= 0.5 s each; and ``ocm robot ik`` on the
  two-segment robot, which runs compiled), with three floors for scale:
  ``python -c "import ocm"``, the libraries every single query loads (numpy, click and pydantic
  with one model of one field defined: pydantic loads most of its own modules at the first model
  class, as at ``ocm.config``'s; with the CLI's settings: no pydantic plugins, one OpenBLAS
  thread), and a process that imports numba and calls
  one cached kernel (numba's own start-up, which a single query no longer pays: it runs the
  kernels' Python source, ``ocm.compiling.interpret``).

"Warm" means the caches a second run has: numba's, the LUT's coefficient cache and Python's
bytecode (the child processes run without ``PYTHONDONTWRITEBYTECODE``, so the uncounted first
run writes the .pyc files, as it would for a user).

The machine may be shared: the wall times are under whatever load there is; the CPU time is
what the command costs by itself (on an idle machine the wall time is close to it).
Run: .venv/bin/python benchmarks/startup.py [--repeat 5] [--no-cold]
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
#: the libraries a single query loads, with the settings the CLI makes before it loads them
LIBRARIES_FLOOR = """
import os
os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy, click, pydantic
class M(pydantic.BaseModel):
    x: float = 0.0
"""
NUMBA_FLOOR = """
from numba import njit
@njit(cache=True)
def f(x):
    return x + 1.0
f(1.0)
"""


def run(cmd, env=None) -> tuple[float, float]:
    """(wall time, CPU time user + system) of one process running ``cmd``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return dt, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def wall(cmd, env=None) -> float:
    return run(cmd, env)[0]


def timed(cases: dict, repeat: int, env=None) -> dict:
    """Best and median wall and CPU time of each command of ``cases``, run in turns (one run of
    each, ``repeat`` times): this machine's speed changes by up to 2x from minute to minute, and
    in turns every command sees the same minutes."""
    for cmd in cases.values():
        run(cmd, env)  # the first run may fill caches; not counted
    runs: dict = {name: [] for name in cases}
    for _ in range(repeat):
        for name, cmd in cases.items():
            runs[name].append(run(cmd, env))
    out = {}
    for name, r in runs.items():
        w, c = [x[0] for x in r], [x[1] for x in r]
        out[name] = {"best_s": round(min(w), 3), "median_s": round(statistics.median(w), 3),
                     "cpu_best_s": round(min(c), 3), "cpu_median_s": round(statistics.median(c), 3)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-cold", action="store_true", help="skip the first-run compile measurement")
    args = ap.parse_args()
    import ocm
    from ocm.lut.cache import cache_path
    from ocm.lut.grid import LUTGrid

    lut_file = cache_path(ocm.PAPER, LUTGrid())
    if not lut_file.exists():  # build it (and warm the kernels) first
        subprocess.run([sys.executable, "-m", "ocm.warm"], check=True)
    result: dict = {"load_avg_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (shared: figures are wall times "
          f"under that load)")
    if not args.no_cold:
        with tempfile.TemporaryDirectory() as tmp:
            env = {**os.environ, "NUMBA_CACHE_DIR": tmp}
            t = wall([sys.executable, "-m", "ocm.warm"], env)
            n = sum(1 for _ in Path(tmp).rglob("*.nbc"))
        result["first_run_compile_s"] = round(t, 1)
        result["compiled_specialisations"] = n
        print(f"first run (fresh NUMBA_CACHE_DIR, python -m ocm.warm): {t:.1f} s, {n} compiled specialisations")
    floor = Path(tempfile.mkdtemp()) / "numba_floor.py"  # a file: numba caches only functions in files
    floor.write_text(NUMBA_FLOOR)
    cases = {
        "import_ocm": [sys.executable, "-c", "import ocm"],
        "libraries_floor": [sys.executable, "-c", LIBRARIES_FLOOR],
        "numba_floor": [sys.executable, str(floor)],
        "lut_query": [str(BIN / "ocm"), "lut", "query", str(lut_file), "--force", "1", "--pressure", "10kPa"],
        "robot_fk": [str(BIN / "ocm"), "robot", "fk", "--pressures", "0,2000,4000"],
        "robot_ik": [str(BIN / "ocm"), "robot", "ik", "--target", "0.0346,-0.0299,-0.2417"],
        # several segments run compiled (numba's start-up, no target): a missed descent restarts from a grid
        "robot_ik_two_segment": [str(BIN / "ocm"), "robot", "ik", "--robot", "two_segment_gripper",
                                 "--target", "0.054029,-0.031251,-0.509401"],
    }
    warm = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    for name, r in timed(cases, args.repeat, warm).items():
        result[name] = r
        target = "  (target <= 0.5 s)" if name in ("lut_query", "robot_fk", "robot_ik") else ""
        print(f"{name:12s} wall best {r['best_s']:.3f} s, median {r['median_s']:.3f} s; CPU best "
              f"{r['cpu_best_s']:.3f} s, median {r['cpu_median_s']:.3f} s{target}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
