"""Processor time and memory of processes, read from Linux's /proc: the benchmarks' one reader
(a helper, not a benchmark: run on its own it does nothing).

Times are in seconds (``SC_CLK_TCK`` ticks converted), memory in MB (2^20 bytes).
"""

from __future__ import annotations

import os
from pathlib import Path

TICK = os.sysconf("SC_CLK_TCK")


def _stat(pid) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name (field 3, the state, first)."""
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()


def cpu_s(pid: int) -> float:
    """User + system processor seconds of process ``pid`` (0 once it is gone)."""
    try:
        fields = _stat(pid)
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK


def tree(root: int) -> list[int]:
    """``root`` and every process below it."""
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parents[int(d.name)] = int(_stat(d.name)[1])
            except (OSError, IndexError, ValueError):
                pass
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [c for c, pp in parents.items() if pp == p]
    return out


def tree_cpu_s(root: int) -> float:
    """User + system processor seconds of ``root`` and every process below it so far: the live
    ones' own time and that of their children already waited for (an ended process's time is in
    its parent's)."""
    total = 0.0
    for pid in tree(root):
        try:
            fields = _stat(pid)
        except OSError:
            continue  # ended meanwhile
        total += sum(int(v) for v in fields[11:15]) / TICK  # utime stime cutime cstime
    return total


def machine_busy_s() -> float:
    """Busy processor seconds of the whole machine (all cores) since boot (/proc/stat)."""
    v = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / TICK


def rss_MB(pid="self") -> float:
    """Resident set size of process ``pid`` (default this one), MB, from /proc/<pid>/status."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS in /proc/{pid}/status")
