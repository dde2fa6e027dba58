"""One thread pool for compiled kernels that release the GIL (numba ``nogil=True``).

A large batch is cut into contiguous parts, one per thread (at most MAX_THREADS, at most
the CPUs this process may use, at most :func:`set_limit`); each part runs the kernel on its own
slice. Parts never nest: a part that asks for parts runs serially.
"""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from concurrent.futures import ThreadPoolExecutor

MAX_THREADS = 4
_POOL: ThreadPoolExecutor | None = None
_LOCK = threading.Lock()
_IN_PART = threading.local()
_LIMIT = MAX_THREADS


def set_limit(n: int) -> None:
    """At most ``n`` threads per batch in this process (1: every batch serial; the experiments'
    worker processes, whose parallelism is the processes)."""
    global _LIMIT
    _LIMIT = max(1, int(n))


@contextmanager
def serial():
    """Inside the block, every batch this thread starts runs serially (as inside a part): for the
    tasks of a scheduler whose workers are the parallelism (a dask worker's thread)."""
    before = getattr(_IN_PART, "active", False)
    _IN_PART.active = True
    try:
        yield
    finally:
        _IN_PART.active = before


def count(n: int, min_size: int) -> int:
    """Threads a batch of n points gets: 1 below ``min_size`` or inside a part."""
    if n < min_size or getattr(_IN_PART, "active", False):
        return 1
    return max(1, min(len(os.sched_getaffinity(0)), MAX_THREADS, _LIMIT))


def _run(fn, a, b):
    _IN_PART.active = True
    try:
        return fn(a, b)
    finally:
        _IN_PART.active = False


def map_parts(fn, n: int, min_size: int, parts: int | None = None) -> list:
    """[fn(start, stop) for each part] of a batch of n points, the parts run on the pool
    (``parts``: that many parts whatever the CPUs, for tests; still serial inside a part)."""
    global _POOL
    k = count(n, min_size) if parts is None or getattr(_IN_PART, "active", False) else max(1, min(parts, n))
    if k == 1:
        return [fn(0, n)]
    with _LOCK:
        if _POOL is None:  # (imported here: a single query never loads concurrent.futures and logging)
            from concurrent.futures import ThreadPoolExecutor

            _POOL = ThreadPoolExecutor(max_workers=MAX_THREADS, thread_name_prefix="ocm")
    cuts = np.linspace(0, n, k + 1).astype(int)
    futures = [_POOL.submit(_run, fn, a, b) for a, b in zip(cuts[:-1], cuts[1:])]
    return [f.result() for f in futures]
