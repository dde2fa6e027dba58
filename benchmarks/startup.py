"""Cold start and CLI latency.

Prints:
* first-run compile: ``python -m ocm.warm`` with a fresh, empty ``NUMBA_CACHE_DIR`` (every
  kernel the CLI and the demo use compiled; the default LUT already cached, so this is the
  compile time, which ``make`` spends once at install);
* warm start-up of single CLI commands (wall time of the whole process, best and median of
  ``--repeat`` runs): ``ocm lut query`` on the default LUT and ``ocm robot fk`` (target
  <= 0.5 s each), with two floors for scale: ``python -c "import ocm"`` and a process that
  imports numba and calls one cached kernel (numba's own start-up, paid by any command that
  runs a compiled kernel).

The machine may be shared: the figures are wall times under whatever load there is.
Run: .venv/bin/python benchmarks/startup.py [--repeat 5] [--no-cold]
Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BIN = Path(sys.executable).parent
NUMBA_FLOOR = """
from numba import njit
@njit(cache=True)
def f(x):
    return x + 1.0
f(1.0)
"""


def wall(cmd, env=None) -> float:
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return dt


def timed(cmd, repeat: int, env=None) -> dict:
    wall(cmd, env)  # the first run may fill caches; not counted
    runs = [wall(cmd, env) for _ in range(repeat)]
    return {"best_s": round(min(runs), 3), "median_s": round(statistics.median(runs), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-cold", action="store_true", help="skip the first-run compile measurement")
    args = ap.parse_args()
    import ocm
    from ocm.lut.cache import cache_path
    from ocm.lut.table import LUTGrid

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
        "numba_floor": [sys.executable, str(floor)],
        "lut_query": [str(BIN / "ocm"), "lut", "query", str(lut_file), "--force", "1", "--pressure", "10kPa"],
        "robot_fk": [str(BIN / "ocm"), "robot", "fk", "--pressures", "0,2000,4000"],
    }
    for name, cmd in cases.items():
        r = timed(cmd, args.repeat)
        result[name] = r
        target = "  (target <= 0.5 s)" if name in ("lut_query", "robot_fk") else ""
        print(f"{name:12s} best {r['best_s']:.3f} s, median {r['median_s']:.3f} s{target}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
