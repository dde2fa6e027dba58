"""numba, loaded only when a kernel runs compiled; a notice when it compiles; and numba's cache
made safe for processes that compile at the same time (``python -m ocm.warm`` and ``ocm demo``
run several).

Every kernel module declares its kernels with this module's :func:`njit` and
:func:`register_jitable` in place of numba's. Importing them does not import numba (0.5-4 s on
this machine): the first call of any kernel imports numba, makes every declared kernel a numba
dispatcher (with the options it was declared with, on numba's disk cache) and puts the
dispatchers in place of the declarations in every ``ocm`` module, so
compiled code calls compiled code exactly as with numba's own decorators.

:func:`interpret` instead runs the kernels' Python source, the same source numba compiles,
without numba: a single query (``ocm lut query``, ``ocm robot fk``) takes milliseconds in
Python, less than loading numba and its cached machine code. Batches and loops stay compiled.

The notice: numba compiles each kernel on its first call and caches the machine code on disk;
``make`` (the install step, ``python -m ocm.warm``) fills that cache, so a compile at run time
means a new signature, a changed source file or a fresh ``NUMBA_CACHE_DIR``. The notice is
printed once per process, when stderr is a terminal or ``OCM_COMPILE_NOTICE=1`` (never with ``0``).

LLVM's loop vectorizer is off (numba's ``LOOP_VECTORIZE``; ``NUMBA_LOOP_VECTORIZE=1`` turns it back
on; its SLP vectorizer is off by numba's default). The kernels loop over 3-vectors, floors and
elements with branches in the loop bodies: on this machine the vectorizer took 12 % of the compile
time of every kernel (84 s against 96 s CPU for all of them, one process) and the kernels ran as
fast without it (benchmarks/robot.py, dynamics.py, actuator.py within their run-to-run spread),
with the same results to the last bit in the FK and IK.
"""

from __future__ import annotations

import fcntl
import os
import sys
import threading
import time

import numpy as np

ENV = "OCM_COMPILE_NOTICE"
VECTORIZE_ENV = "NUMBA_LOOP_VECTORIZE"
LOG_ENV = "OCM_COMPILE_LOG"

_LOCK = threading.RLock()
_KERNELS: list[Kernel] = []
_JITABLE: list = []
_numba = None  # the numba module once the kernels are compiled
_interpreted = False


class Kernel:
    """A kernel declared with :func:`njit`: numba compiles it (all kernels at once) on the first
    call, unless :func:`interpret` is on, when its Python source runs. Attributes of the numba
    dispatcher (``signatures``, ``compile``, ...) are forwarded to it."""

    def __init__(self, fn, options: dict):
        self.py_func = fn
        self.options = options
        self.dispatcher = None
        self.__name__, self.__qualname__ = fn.__name__, fn.__qualname__
        self.__module__, self.__doc__, self.__wrapped__ = fn.__module__, fn.__doc__, fn

    def __call__(self, *args):
        if _interpreted:
            return self.py_func(*args)
        return self.compiled()(*args)

    def compiled(self):
        """The numba dispatcher (numba imported and every kernel made a dispatcher if not yet)."""
        if self.dispatcher is None:
            compile_all()
        return self.dispatcher

    def __getattr__(self, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.compiled(), name)

    def __repr__(self):
        return f"<ocm kernel {self.__module__}.{self.__qualname__}>"


def njit(fn=None, **options):
    """``numba.njit`` deferred: ``@njit`` or ``@njit(cache=True, ...)`` (numba's options)."""
    def declare(f):
        with _LOCK:
            if _numba is not None:
                return _dispatcher(f, options)
            k = Kernel(f, options)
            _KERNELS.append(k)
            return k

    return declare if fn is None else declare(fn)


def register_jitable(fn):
    """``numba.extending.register_jitable`` deferred: ``fn`` stays a plain Python function,
    callable from Python and (once numba is loaded) from compiled kernels."""
    with _LOCK:
        if _numba is not None:
            from numba.extending import register_jitable as now

            return now(fn)
        _JITABLE.append(fn)
    return fn


def compile_all() -> None:
    """Import numba and make every declared kernel a numba dispatcher, in place in every ``ocm``
    module (idempotent, thread-safe). Called by a kernel's first compiled call."""
    global _numba
    with _LOCK:
        if _numba is not None:
            return
        import numba
        from numba.core import caching, event
        from numba.extending import register_jitable as jitable

        caching.IndexDataCacheFile.save = _locked_save(caching.IndexDataCacheFile.save)
        if VECTORIZE_ENV not in os.environ:
            numba.config.LOOP_VECTORIZE = 0  # type: ignore[attr-defined]  # (module doc)

        for fn in _JITABLE:
            jitable(fn)
        swap: dict[int, object] = {}
        for k in _KERNELS:
            k.dispatcher = _dispatcher(k.py_func, k.options, numba)
            swap[id(k)] = k.dispatcher
        for name, module in list(sys.modules.items()):
            if module is not None and (name == "ocm" or name.startswith("ocm.")):
                space = vars(module)
                for key, value in list(space.items()):
                    if isinstance(value, Kernel) and id(value) in swap:
                        space[key] = swap[id(value)]
        event.register("numba:compile", _listener(event))
        _numba = numba


def _dispatcher(fn, options: dict, numba=None):
    """``numba.njit(**options)(fn)``, whose calls from other kernels compile for the arguments'
    plain types: a constant argument (``scratch(3)``, ``_arcs(z, SG, W, True)``) is typed as its
    value's type (int64, bool), not as a literal of that value, so every call site shares one
    machine code per argument types instead of one per constant (numba's default). A kernel that
    cannot be typed without the literal (a tuple index, say) still gets it."""
    numba = numba or _numba
    from numba.core import errors, types

    d = numba.njit(**options)(fn)
    literal = d.get_call_template

    def get_call_template(args, kws):
        plain = tuple(types.unliteral(a) for a in args)
        if plain != tuple(args):
            try:
                return literal(plain, {k: types.unliteral(v) for k, v in kws.items()})
            except errors.TypingError:
                pass
        return literal(args, kws)

    d.get_call_template = get_call_template
    return d


def loaded() -> bool:
    """Whether numba has been imported and the kernels made dispatchers."""
    return _numba is not None


class interpret:
    """Context manager (or call ``interpret().__enter__()``): kernels not yet compiled run their
    Python source while it is active. For one-off small calls; a batch or a loop should stay
    compiled. Has no effect once numba is loaded (the declarations are then dispatchers)."""

    def __enter__(self):
        global _interpreted
        self.before, _interpreted = _interpreted, True
        return self

    def __exit__(self, *exc):
        global _interpreted
        _interpreted = self.before


class _Notice:
    """Prints one line at the first outermost compile of the process (the state of the numba
    event listener that :func:`_listener` builds when numba loads). With ``OCM_COMPILE_LOG=FILE``
    it also appends one line per outermost compile to FILE: process id, kernel, wall and CPU
    seconds (nested compiles included), argument types (``benchmarks/demo.py`` sums them)."""

    def __init__(self):
        self.depth = 0
        self.shown = False
        self.clock = (0.0, 0.0)

    def start(self, ev):
        if self.depth == 0 and not self.shown and wanted():
            self.shown = True
            print(f"ocm: compiling numba kernels for first use (starting with {_kernel_name(ev, 'a kernel')}); "
                  f"this takes up to a minute or two once, later runs load them from the cache", file=sys.stderr,
                  flush=True)
        if self.depth == 0:
            self.clock = (time.perf_counter(), time.process_time())
        self.depth += 1

    def end(self, ev):
        self.depth -= 1
        log = os.environ.get(LOG_ENV)
        if self.depth == 0 and log:
            name = _kernel_name(ev, "?")
            wall, cpu = time.perf_counter() - self.clock[0], time.process_time() - self.clock[1]
            with open(log, "a") as f:  # one short write per line: lines of processes do not interleave
                f.write(f"{os.getpid()}\t{name}\t{wall:.3f}\t{cpu:.3f}\t{ev.data.get('args')}\n")


def _kernel_name(ev, unknown: str) -> str:
    """``module.function`` of the kernel a numba compile event is about (``unknown`` if none)."""
    fn = getattr(ev.data.get("dispatcher"), "py_func", None)
    return f"{fn.__module__}.{fn.__qualname__}" if fn is not None else unknown


def _listener(event):
    """A ``numba.core.event.Listener`` calling the notice."""
    class Listener(event.Listener):
        def on_start(self, ev):
            _NOTICE.start(ev)

        def on_end(self, ev):
            _NOTICE.end(ev)

    return Listener()


def wanted() -> bool:
    """Whether the notice is shown: ``OCM_COMPILE_NOTICE`` 1/0, else when stderr is a terminal."""
    flag = os.environ.get(ENV, "").strip()
    if flag in ("0", "1"):
        return flag == "1"
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


_NOTICE = _Notice()


def _locked_save(original):
    """numba's ``IndexDataCacheFile.save`` (``original``) under an exclusive ``flock`` on
    ``<index>.lock``.

    Unlocked, two processes that compile different signatures of one kernel at the same time
    both read the index, both pick the data file ``.1.nbc`` and both write: one entry is lost and
    the survivor's index may point at the other's machine code. Under the lock each save
    re-reads the index and takes a free file name. If the lock file cannot be opened (a read-only
    cache), numba's save runs as it is."""

    def save(self, key, data):
        try:
            f = open(self._index_path + ".lock", "a")
        except OSError:
            return original(self, key, data)
        with f:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX)
            try:
                return original(self, key, data)
            finally:
                fcntl.flock(f.fileno(), fcntl.LOCK_UN)

    save.original = original
    return save


def kernel_array(a, shape=None, dtype=float) -> np.ndarray:
    """``a`` (broadcast to ``shape``) as the kernels take it: C-contiguous and writable, a copy only
    where it is not. numba compiles (and caches) one specialisation per argument layout and
    read-only flag: a read-only view such as ``np.broadcast_to``'s would cost a compile of its own."""
    if shape is None and type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable:
        return a  # the common case, at the cost of a few attribute reads (single queries count microseconds)
    a = np.asarray(a, dtype=dtype)
    if shape is not None:
        a = np.broadcast_to(a, shape)
    return np.require(a, requirements=("C", "W"))


@register_jitable
def copy_into(dst, src) -> None:
    """``dst[...] = src`` for two C-contiguous arrays of one size, element by element, inside a kernel.
    numba's slice assignment from an array compiles a formatted shape-mismatch error (its string
    machinery: 2-5 s of compile per pair of ranks, in every process that compiles one)."""
    if not (dst.flags.c_contiguous and src.flags.c_contiguous and dst.size == src.size):
        raise ValueError("copy_into takes two C-contiguous arrays of one size")  # (a reshape would copy)
    d, s = dst.reshape(dst.size), src.reshape(src.size)
    for i in range(d.size):
        d[i] = s[i]
