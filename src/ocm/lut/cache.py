"""Cached lookup tables: built once per machine, memoised per process.

One disk cache (``$OCM_CACHE`` or ``~/.cache/ocm``) for every table the project builds on
its own (the default table of a design, the digital twin's table): the file name carries
the design digest, model version, file format, model, inner mode and a hash of the grid. A
build holds an exclusive ``fcntl.flock`` on ``<file>.lock``, so two processes asking for
the same table build it once (the second waits, then loads); the file is written atomically
(temporary file and ``os.replace``), so a reader never sees a partial file. A cached file
that fails validation is rebuilt, with a warning.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import tempfile
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import ocm
from ocm.errors import DataError
from ocm.lut.io import FORMAT
from ocm.lut.query import ActuatorLUT

if TYPE_CHECKING:  # (the query path loads no pydantic model: these are only annotations here)
    from ocm.design import Design
    from ocm.lut.grid import LUTGrid

_MEMO: dict[tuple, ActuatorLUT] = {}


def cache_dir() -> Path:
    """Directory of cached LUTs: $OCM_CACHE or ~/.cache/ocm."""
    env = os.environ.get("OCM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "ocm"


def cache_path(design: Design, grid: LUTGrid, inner: str = "relaxed", model: str = "layer") -> Path:
    """The cache file of a table (see the module doc for what its name carries)."""
    gkey = hashlib.sha256(json.dumps(grid.model_dump(), sort_keys=True).encode()).hexdigest()[:8]
    tag = FORMAT.rsplit("/", 1)[-1]
    return cache_dir() / f"lut-{design.digest[:16]}-m{ocm.MODEL_VERSION}-f{tag}-{model}-{inner}-g{gkey}.npz"


@contextlib.contextmanager
def _locked(path: Path):
    """An exclusive advisory lock on ``<path>.lock`` for the duration (blocks until free)."""
    with open(path.with_name(path.name + ".lock"), "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def _load_valid(path: Path, design: Design, inner: str, model: str) -> ActuatorLUT | None:
    if not path.exists():
        return None
    try:
        lut = ActuatorLUT.load(path, design)
    except DataError as exc:
        warnings.warn(f"cached LUT {path} rejected ({exc}); rebuilding", stacklevel=4)
        return None
    if lut.meta.get("inner") != inner or lut.meta.get("model") != model:
        return None
    return lut


def cached_lut(design: Design, grid: LUTGrid, inner: str = "relaxed", progress: bool = True,
               selfcheck: int = 64, quiet: bool = False, model: str = "layer") -> ActuatorLUT:
    """The LUT of ``design`` on ``grid`` from ``model`` ("layer" or "stack", as :func:`build_lut`):
    memoised, else read from the disk cache, else built (under the cache lock) and cached. ``quiet``
    suppresses the build's warnings (monotonicity cuts and the self-check, still recorded in
    ``meta['notes']``)."""
    path = cache_path(design, grid, inner, model)
    key = (path.name, design.digest)  # not the folder: memoised whatever $OCM_CACHE says
    if key in _MEMO:
        return _MEMO[key]
    lut = _load_valid(path, design, inner, model)
    if lut is None:
        with contextlib.ExitStack() as stack:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                stack.enter_context(_locked(path))
                locked = True
            except OSError as exc:
                warnings.warn(f"could not use the LUT cache {path.parent}: {exc}; building without it",
                              stacklevel=2)
                locked = False
            if locked:  # another process may have built it while this one waited for the lock
                lut = _load_valid(path, design, inner, model)
            if lut is None:
                from ocm.lut.build import build_lut  # (only to build: a cached table does not load it)

                with warnings.catch_warnings():
                    if quiet:
                        warnings.simplefilter("ignore")
                    lut = build_lut(design, grid, model=model, progress=progress, inner=inner, selfcheck=selfcheck)
                if locked:
                    try:
                        lut.save(path)
                    except OSError as exc:
                        warnings.warn(f"could not cache the LUT in {path}: {exc}", stacklevel=2)
    _MEMO[key] = lut
    return lut


def _pack_files(path, meta: dict):
    """The pack cache entries of a LUT file in :func:`cache_dir` (else None): blob and row."""
    path = Path(path)
    if path.resolve().parent != cache_dir().resolve():
        return None
    folder = path.with_name(path.name + ".pack")
    key = str(meta.get("arrays_sha256", ""))[:16]
    return folder, folder / f"{key}-blob.npy", folder / f"{key}-row.npy"


def cached_pack(path, meta: dict):
    """(blob, row) of the LUT file ``path`` for the compiled evaluators (:func:`ocm.lut_kernels.pack`),
    from the pack cache if the file lives in :func:`cache_dir` (the project's own tables, which
    every `ocm robot` command and the twin load): ``<file>.pack/<arrays checksum>-blob.npy``,
    memory-mapped, read-only. None if absent or unreadable (the caller packs and
    :func:`store_pack` writes it). Computing the blob (the cell coefficients, 28 MB for the default
    grid) takes most of a LUT's load time; other LUT files compute it on load."""
    files = _pack_files(path, meta)
    if files is None:
        return None
    _, blob_file, row_file = files
    try:
        blob = np.asarray(np.load(blob_file, mmap_mode="r", allow_pickle=False))
        row = np.load(row_file, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    from ocm import lut_kernels as lk

    if blob.dtype != np.float64 or blob.ndim != 1 or row.shape != (lk.L_SIZE,):
        return None
    return blob, row


def store_pack(path, meta: dict, blob: np.ndarray, row: np.ndarray) -> None:
    """Write the pack cache entries of a LUT file in :func:`cache_dir` (atomically; other checksums'
    entries are removed); nothing for other files."""
    files = _pack_files(path, meta)
    if files is None:
        return
    folder, blob_file, row_file = files
    try:
        folder.mkdir(exist_ok=True)
        for entry, data in ((row_file, row), (blob_file, blob)):
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, np.asarray(data))
            os.replace(tmp, entry)
        for old in folder.glob("*.npy"):
            if old not in (blob_file, row_file):
                old.unlink(missing_ok=True)
    except OSError as exc:
        warnings.warn(f"could not cache the packed LUT in {folder}: {exc}", stacklevel=3)


def default_lut(design: Design | None = None, inner: str = "relaxed", progress: bool = True) -> ActuatorLUT:
    """The default-grid LUT of ``design`` (default: the paper design), built once per machine
    and cached (:func:`cached_lut`)."""
    from ocm.lut.grid import LUTGrid

    if design is None:
        from ocm.design import PAPER

        design = PAPER
    return cached_lut(design, LUTGrid(), inner=inner, progress=progress)
