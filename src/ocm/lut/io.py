"""The LUT file format: ``.npz`` (uncompressed) with the nodal Hermite data of every table and a
JSON metadata record, both under checksums (docs/model.md section 6, "File format").

``arrays_sha256`` covers the arrays; ``checksum_sha256`` covers the metadata (every key but
itself, canonical JSON, which includes ``arrays_sha256``), so neither the tables nor the
metadata can be edited without the file being refused on load.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

import ocm
from ocm.errors import DataError, DesignError
from ocm.lut.table import REBUILD, HermiteTable

if TYPE_CHECKING:
    from ocm.design import Design

#: File format tag stored in every LUT file (2: the checksum covers the metadata).
FORMAT = "ocm-lut/2"
#: Tables every LUT file holds.
REQUIRED = ("axial_force", "strain_inverse", "strain_edge_lo", "strain_edge_hi", "pressure_edge_lo")


def arrays_checksum(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over the names, dtypes, shapes and bytes of ``arrays`` (sorted by name)."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def meta_checksum(meta: dict) -> str:
    """SHA-256 of the canonical JSON of ``meta`` without its ``checksum_sha256`` key."""
    body = {k: v for k, v in meta.items() if k != "checksum_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and os.replace:
    a reader sees the old file or the whole new one, never a partial one."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_lut(lut, path) -> None:
    """Write ``lut`` (an :class:`ocm.lut.ActuatorLUT`) as .npz with its checksummed metadata;
    atomic replace. Updates ``lut.meta`` with the checksums and the list of arrays."""
    arrays = {}
    for name, tab in lut._t.items():
        arrays.update(tab.arrays(name))
    meta = {k: v for k, v in lut.meta.items() if k != "checksum_sha256"}
    meta["format"] = FORMAT
    meta["arrays"] = sorted(arrays)
    meta["arrays_sha256"] = arrays_checksum(arrays)
    meta["checksum_sha256"] = meta_checksum(meta)
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array(json.dumps(meta, sort_keys=True)), **arrays)
    write_atomic(Path(path), buf.getvalue())
    lut.meta = meta


def read_lut(path, design: Design | None = None) -> tuple[Design | None, dict, dict[str, HermiteTable]]:
    """(design, meta, tables) of a LUT file; refuse another design (if given), model version or
    format, edited metadata or arrays, or a corrupt file with a :class:`DataError` saying what
    is wrong and how to rebuild.

    Without ``design`` the design record is not validated here (that loads pydantic, a tenth of a
    second that a single query need not pay): the returned design is None and
    :func:`stored_design` makes it on first use; the metadata checksum already guards the record."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: LUT file not found; build one with `ocm lut build --out {path}`")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except ValueError as exc:  # numpy's words name its Python argument allow_pickle: told here instead
        if "pickled" in str(exc):  # neither a zip archive nor a .npy array: numpy would try pickle
            raise DataError(f"{path}: not a .npz file (not a LUT; a LUT is a .npz archive); {REBUILD}") from None
        if "Object arrays" in str(exc):
            raise DataError(f"{path}: holds arrays of Python objects, which an ocm LUT never does (not loaded: "
                            f"unpickling can run code); {REBUILD}") from None
        raise DataError(f"{path}: not a readable LUT file ({exc}); {REBUILD}") from None
    except (OSError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise DataError(
            f"{path}: not a readable LUT file ({type(exc).__name__}: {exc}): the file is truncated or corrupt "
            f"(or not a LUT); rebuild it with `ocm lut build --design DESIGN --out {path}`"
        ) from None
    if "__meta__" not in arrays:
        raise DataError(f"{path}: no LUT metadata in this .npz file (not an ocm LUT); {REBUILD}")
    try:
        meta = json.loads(str(arrays.pop("__meta__")))
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: LUT metadata is not valid JSON ({exc}); {REBUILD}") from None
    if not isinstance(meta, dict):
        raise DataError(f"{path}: LUT metadata is not a JSON object; {REBUILD}")
    if meta.get("format") != FORMAT:
        raise DataError(f"{path}: LUT format {meta.get('format')!r}, this ocm reads {FORMAT!r}; {REBUILD}")
    if meta.get("checksum_sha256") != meta_checksum(meta):
        raise DataError(
            f"{path}: LUT metadata checksum mismatch: the metadata (design, grid, notes, ...) was edited or "
            f"damaged after the build, and the tables may not match it; {REBUILD}"
        )
    if str(meta.get("model_version")) != ocm.MODEL_VERSION:
        raise DataError(
            f"{path}: LUT built with model version {meta.get('model_version')!r}, this ocm has model version "
            f"{ocm.MODEL_VERSION!r} (the model's numbers changed); {REBUILD}"
        )
    missing = sorted(set(meta.get("arrays", [])) - set(arrays))
    if missing:
        raise DataError(f"{path}: LUT arrays missing: {missing[:5]}; {REBUILD}")
    if arrays_checksum(arrays) != meta.get("arrays_sha256"):
        raise DataError(f"{path}: LUT checksum mismatch (the arrays were modified or damaged); {REBUILD}")
    if not isinstance(meta.get("design"), dict):
        raise DataError(f"{path}: LUT metadata has no design record; {REBUILD}")
    stored = None if design is None else stored_design(path, meta)
    if stored is not None and design is not None and design.digest != stored.digest:
        a, b = stored.model_dump(), design.model_dump()
        diff = ", ".join(f"{k}: LUT {a.get(k)!r} vs requested {b.get(k)!r}" for k in sorted(set(a) | set(b))
                         if a.get(k) != b.get(k))
        raise DataError(
            f"{path}: LUT was built for design {stored.name!r} (digest {stored.digest[:12]}), not for the "
            f"requested design {design.name!r} (digest {design.digest[:12]}); differences: {diff}. "
            f"Rebuild it with `ocm lut build --design YOUR_DESIGN.toml --out {path}`"
        )
    names = sorted({k.split("__")[0] for k in arrays})
    tables = {n: HermiteTable.from_arrays(n, arrays) for n in names}
    for need in REQUIRED:
        if need not in tables:
            raise DataError(f"{path}: LUT lacks table {need!r}; {REBUILD}")
    return stored, meta, tables


def stored_design(path, meta: dict) -> Design:
    """The validated design a LUT file was built for (its metadata's record), or a DataError."""
    from ocm.design import make_design

    try:
        stored = make_design(meta["design"])
    except (KeyError, TypeError, DesignError) as exc:
        raise DataError(f"{path}: LUT design parameters unreadable ({exc}); {REBUILD}") from None
    if stored.digest != meta.get("design_digest"):
        raise DataError(f"{path}: LUT design digest does not match its parameters; {REBUILD}")
    return stored
