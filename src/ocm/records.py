"""Fixed-width float records kept in numpy blocks, optionally only the latest ``window`` of
them, optionally streamed to a CSV file as they come (flushed in batches, see below).

The control loop's tick log and the twin's ground truth are one row of floats per tick.
Kept as Python lists of tuples they cost ~3 kB per tick and, worse, millions of objects the
cyclic garbage collector walks on every full collection (pauses grew past 100 ms in a long
run). Here a row costs its floats (8 bytes each) in preallocated blocks that the collector
does not look into; with ``window`` the memory is fixed whatever the run length, and the
full record is the CSV file (``path``). See docs/hardware.md section 8, "Long runs".

The CSV stream is written in batches: rows collect in memory and go to the OS together
every ``flush_rows`` rows or once ``flush_s`` of wall time has passed since the last batch
(whichever comes first, checked at each row), and at :meth:`Records.comment` and
:meth:`Records.close`. One ``write`` per batch instead of one per row takes the per-row
system call (and the wait on a busy disk's writeback it sometimes brings) out of a control
tick. What a crash loses is bounded: a process killed without closing the record (SIGKILL,
``os._exit``) loses the rows since the last batch: at most ``flush_rows - 1`` rows, all
appended within ``flush_s`` of wall time after that batch; an exception that unwinds
through :func:`ocm.control.loop.run` closes the record and loses nothing. A comment (the
loop's ``# fault`` line) is written at once with the rows before it.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ocm.errors import DesignError

#: Rows per block of an unbounded record (one allocation per this many rows).
BLOCK_ROWS = 4096
#: Default CSV batch: at most this many rows ...
FLUSH_ROWS = 100
#: ... or this much wall time (s) between writes to the OS.
FLUSH_S = 0.1


class Records:
    """Rows of named float fields; ``fields`` maps a name to its width (0: a scalar).

    ``append(row)`` takes the flat values of one row in field order (``width`` values per
    field, 1 for a scalar). ``window``: keep only the latest that many rows in memory
    (None: all). ``path``: also write every row to this CSV file (header: the field names,
    ``name_1..name_w`` for vector fields), in batches of ``flush_rows`` rows or ``flush_s``
    seconds (module doc; ``flush_rows=1``: every row at once); :meth:`comment` adds a ``#``
    line and flushes; :meth:`close` flushes and closes. :meth:`arrays` gives the rows in
    memory, oldest first; :attr:`total` counts every row.
    """

    def __init__(self, fields: Mapping[str, int], window: int | None = None, path: str | Path | None = None,
                 *, flush_rows: int = FLUSH_ROWS, flush_s: float = FLUSH_S, clock=time.monotonic):
        self.fields = dict(fields)
        self.width = sum(max(w, 1) for w in self.fields.values())
        if window is not None and not (isinstance(window, int) and window >= 1):
            raise DesignError(f"records: window = {window!r} must be an integer >= 1 (or None: keep all)")
        if not (isinstance(flush_rows, int) and flush_rows >= 1 and flush_s > 0):
            raise DesignError(f"records: flush_rows = {flush_rows!r} must be an integer >= 1 and "
                              f"flush_s = {flush_s!r} a number > 0")
        self.window = window
        self.flush_rows, self.flush_s, self._clock = flush_rows, flush_s, clock
        self._pending: list[str] = []
        self._flushed_at = 0.0
        self.total = 0
        rows = window if window is not None else BLOCK_ROWS
        self._blocks = [np.empty((rows, self.width))]
        self._fh = None
        self.path = Path(path) if path is not None else None
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._fh = self.path.open("w", encoding="ascii", newline="\n")
            except OSError as exc:
                raise DesignError(f"record file {self.path}: cannot be written ({exc.strerror})") from None
            names = [n if w == 0 else f"{n}_{i + 1}" for n, w in self.fields.items() for i in range(max(w, 1))]
            self._fh.write(",".join(names) + "\n")
            self._fh.flush()
            self._flushed_at = clock()

    def append(self, row: Sequence[float]) -> None:
        """One row (``width`` floats, in field order)."""
        n = self.total
        if self.window is not None:
            self._blocks[0][n % self.window] = row
        else:
            k, i = divmod(n, BLOCK_ROWS)
            if k == len(self._blocks):
                self._blocks.append(np.empty((BLOCK_ROWS, self.width)))
            self._blocks[k][i] = row
        self.total = n + 1
        if self._fh is not None:
            self._pending.append(",".join([f"{v:.9g}" for v in row]) + "\n")
            if len(self._pending) >= self.flush_rows or self._clock() - self._flushed_at >= self.flush_s:
                self.flush()

    def flush(self) -> None:
        """Hand the rows not yet written to the OS (one write)."""
        if self._fh is not None and not self._fh.closed:
            if self._pending:
                self._fh.write("".join(self._pending))
                self._pending.clear()
            self._fh.flush()
            self._flushed_at = self._clock()

    def comment(self, text: str) -> None:
        """A ``# text`` line after the rows so far, flushed with them at once (no-op without
        a file)."""
        if self._fh is not None and not self._fh.closed:
            self._pending.append("# " + " ".join(str(text).split()) + "\n")
            self.flush()

    def __len__(self) -> int:
        return self.total if self.window is None else min(self.total, self.window)

    def matrix(self) -> np.ndarray:
        """The rows in memory, oldest first, as one (n, width) array (a copy)."""
        n = self.total
        if self.window is None:
            full = np.concatenate(self._blocks) if len(self._blocks) > 1 else self._blocks[0]
            return full[:n].copy()
        ring = self._blocks[0]
        if n <= self.window:
            return ring[:n].copy()
        start = n % self.window
        return np.concatenate([ring[start:], ring[:start]])

    def arrays(self) -> dict[str, np.ndarray]:
        """{field: (n,) or (n, width) array} over the rows in memory, oldest first."""
        m = self.matrix()
        out, c = {}, 0
        for name, w in self.fields.items():
            out[name] = m[:, c] if w == 0 else m[:, c:c + w]
            c += max(w, 1)
        return out

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._fh is not None and not self._fh.closed:
            try:
                self.flush()
            finally:
                self._fh.close()
