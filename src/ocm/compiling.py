"""A notice on stderr when numba compiles a kernel (a cache miss), so that a first run that
compiles for a minute says so instead of looking hung; and numba's cache made safe for
processes that compile at the same time (``python -m ocm.warm`` and ``ocm demo`` run several).

numba compiles each kernel on its first call and caches the machine code on disk; ``make``
(the install step, ``python -m ocm.warm``) fills that cache, so a compile at run time means
a new signature, a changed source file or a fresh ``NUMBA_CACHE_DIR``. The notice is printed
once per process, when stderr is a terminal or ``OCM_COMPILE_NOTICE=1`` (never with ``0``).
"""

from __future__ import annotations

import fcntl
import os
import sys

from numba.core import caching, event

ENV = "OCM_COMPILE_NOTICE"


class _Notice(event.Listener):
    """Prints one line at the first outermost compile of the process."""

    def __init__(self):
        self.depth = 0
        self.shown = False

    def on_start(self, ev):
        if self.depth == 0 and not self.shown and wanted():
            self.shown = True
            fn = getattr(ev.data.get("dispatcher"), "py_func", None)
            name = f"{fn.__module__}.{fn.__qualname__}" if fn is not None else "a kernel"
            print(f"ocm: compiling numba kernels for first use (starting with {name}); this takes up to a "
                  f"minute or two once, later runs load them from the cache", file=sys.stderr, flush=True)
        self.depth += 1

    def on_end(self, ev):
        self.depth -= 1


def wanted() -> bool:
    """Whether the notice is shown: ``OCM_COMPILE_NOTICE`` 1/0, else when stderr is a terminal."""
    flag = os.environ.get(ENV, "").strip()
    if flag in ("0", "1"):
        return flag == "1"
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


_NOTICE = _Notice()
_installed = False


#: numba's own cache-entry writer, which the locked one below calls
_ORIGINAL_SAVE = caching.IndexDataCacheFile.save


def _locked_save(self, key, data):
    """numba's ``IndexDataCacheFile.save`` under an exclusive ``flock`` on ``<index>.lock``.

    Unlocked, two processes that compile different signatures of one kernel at the same time
    both read the index, both pick the data file ``.1.nbc`` and both write: one entry is lost and
    the survivor's index may point at the other's machine code. Under the lock each save
    re-reads the index and takes a free file name. If the lock file cannot be opened (a read-only
    cache), numba's save runs as it is."""
    try:
        f = open(self._index_path + ".lock", "a")
    except OSError:
        return _ORIGINAL_SAVE(self, key, data)
    with f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            return _ORIGINAL_SAVE(self, key, data)
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def install() -> None:
    """Register the notice with numba and lock its cache writes (once; every module with kernels
    calls this)."""
    global _installed
    if not _installed:
        event.register("numba:compile", _NOTICE)
        caching.IndexDataCacheFile.save = _locked_save
        _installed = True
