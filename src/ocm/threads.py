"""One thread pool for compiled kernels that release the GIL (numba ``nogil=True``).

A large batch is cut into contiguous parts, one per thread or several (at most MAX_THREADS
threads, at most the CPUs this process may use, at most :func:`set_limit`), each thread taking the
next part left; each part runs the kernel on its own slice. Parts never nest: a part that asks for
parts runs serially. :func:`map_parts` is the one place that splits a batch.
"""

from __future__ import annotations

import itertools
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


def _run(fn):
    _IN_PART.active = True
    try:
        return fn()
    finally:
        _IN_PART.active = False


def map_parts(fn, n: int, min_size: int, parts: int | None = None, chunks: int = 1) -> list:
    """[fn(start, stop) for each contiguous part, in order] of a batch of n points, the parts run on
    the pool by :func:`count`'s threads (``parts``: that many threads whatever the CPUs, for tests;
    still serial inside a part). ``chunks``: parts per thread, each thread taking the next part not
    yet taken (for batches whose points cost unequal times); one part (n itself) on one thread."""
    global _POOL
    k = count(n, min_size) if parts is None or getattr(_IN_PART, "active", False) else max(1, min(parts, n))
    if k == 1:
        return [fn(0, n)]
    with _LOCK:
        if _POOL is None:  # (imported here: a single query never loads concurrent.futures and logging)
            from concurrent.futures import ThreadPoolExecutor

            _POOL = ThreadPoolExecutor(max_workers=MAX_THREADS, thread_name_prefix="ocm")
    cuts = np.linspace(0, n, min(chunks * k, n) + 1).astype(int)
    out: list = [None] * (len(cuts) - 1)
    order = itertools.count()  # (next() on it is atomic under the GIL)

    def take():
        while (c := next(order)) < len(out):
            out[c] = fn(cuts[c], cuts[c + 1])

    for f in [_POOL.submit(_run, take) for _ in range(k)]:
        f.result()
    return out
