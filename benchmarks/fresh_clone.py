"""A make target on a fresh clone of this repository, timed as a new user waits for it: the
benchmarks' one such runner (a helper, not a benchmark: run on its own it does nothing).

:func:`clone` makes the clone (``git clone`` of the committed ``ref``, into a temporary folder);
:func:`run_make` runs ``make TARGET`` there with this process's environment cleaned of the venv,
numba's and ocm's settings (a new shell; :func:`clean_env`: a fresh empty ``OCM_CACHE`` unless
asked to keep the user's, a new machine where every table is built), its output streamed with
time stamps. Each output line that matches one of ``marks`` (a regular expression, from the
line's start) stamps that phase: its wall time and the CPU of make's whole process tree so far
(:func:`proc_tree.tree_cpu_s`). Times are in seconds.
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from proc_tree import tree_cpu_s

REPO = Path(__file__).resolve().parents[1]


@dataclass
class MakeRun:
    """One ``make`` run: wall and CPU (its process tree), the output lines, and at each mark the
    wall time since the start and the tree's CPU so far."""

    wall_s: float
    cpu_s: float
    returncode: int
    lines: list[str]
    stamps: dict[str, float] = field(default_factory=dict)
    cpu_at: dict[str, float] = field(default_factory=dict)


def clone(ref: str, prefix: str) -> tuple[Path, Path, str]:
    """(temporary folder, the clone in it, the short commit) of a fresh clone of ``ref``."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix))
    repo = tmp / "ocm"
    subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(REPO), str(repo)], check=True)
    subprocess.run(["git", "-C", str(repo), "checkout", "--quiet", ref], check=True)
    rev = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True, check=True).stdout.strip()
    return tmp, repo, rev


def clean_env(tmp: Path, shared_lut_cache: bool, **extra: str) -> dict[str, str]:
    """This process's environment without the venv (on PATH too), numba's and ocm's settings, with
    ``OCM_CACHE`` under ``tmp`` unless ``shared_lut_cache``, and ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "NUMBA_", "OCM_"))}
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if "/.venv/" not in p)
    if not shared_lut_cache:
        env["OCM_CACHE"] = str(tmp / "lut-cache")
    env.update(extra)
    return env


def run_make(target: str, repo: Path, env: dict[str, str], marks: dict[str, str],
             at_mark: Callable[[str], None] | None = None) -> MakeRun:
    """``make target`` in ``repo``, its output echoed with time stamps; ``marks``: phase name ->
    a regular expression matching the start of the line that begins it (the first such line
    counts); ``at_mark(name)`` is called there."""
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    run = MakeRun(0.0, 0.0, 0, [])
    with subprocess.Popen(["make", target], cwd=repo, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, bufsize=1) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            now = time.perf_counter() - t0
            run.lines.append(line)
            print(f"{now:7.1f} s | {line}", end="", flush=True)
            for key, mark in marks.items():
                if key not in run.stamps and re.match(mark, line):
                    run.stamps[key] = now
                    run.cpu_at[key] = tree_cpu_s(proc.pid)
                    if at_mark is not None:
                        at_mark(key)
    run.wall_s = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    run.cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    run.returncode = proc.returncode
    return run
