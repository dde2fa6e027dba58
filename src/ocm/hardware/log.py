"""A CSV sample log that is flushed to the operating system after every row.

A rig run writes one row per board sample from the driver's reader thread. Each row is
handed to the OS before the next sample is processed, so a fault, a crash of the host
process or a kill loses nothing that was recorded before it (a power cut can still lose
what the OS had not written to disk; we do not ``fsync`` per row, that would cost
milliseconds). The format is the one :func:`ocm.datafiles.read_table` reads: one header
line with unit-suffixed column names, ``#`` lines are comments (the log ends with a
``# end:`` or ``# fault:`` comment).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from pathlib import Path

from ocm.errors import DesignError


def _cell(value: object) -> str:
    """One CSV cell: floats with 9 significant digits, empty for None/NaN."""
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.9g}"
    return str(value)


class SampleLog:
    """Thread-safe, row-flushed CSV writer with a fixed header.

    ``write(row)`` takes one value per column (numbers or None) and returns after the
    row is in the OS. ``comment(text)`` adds a ``# text`` line. Closing is idempotent;
    writes after ``close`` are ignored (a late sample from a reader thread must not
    crash the shutdown).
    """

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        if any("," in c or not c for c in self.columns):
            raise DesignError(f"log columns {self.columns!r}: names must be non-empty, without ','")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = self.path.open("w", buffering=1, encoding="ascii", newline="\n")
        except OSError as exc:
            raise DesignError(f"log file {self.path}: cannot be written ({exc.strerror})") from None
        self._lock = threading.Lock()
        self.n_rows = 0
        self._fh.write(",".join(self.columns) + "\n")
        self._fh.flush()

    def write(self, row: Sequence[object]) -> None:
        """Append one row (exactly one value per column) and flush it."""
        if len(row) != len(self.columns):
            raise DesignError(f"log row has {len(row)} values, the header {len(self.columns)}")
        line = ",".join(_cell(v) for v in row) + "\n"
        with self._lock:
            if self._fh.closed:
                return
            self._fh.write(line)
            self._fh.flush()
            self.n_rows += 1

    def comment(self, text: str) -> None:
        """Append ``# text`` (one line; newlines are replaced by spaces) and flush it."""
        with self._lock:
            if self._fh.closed:
                return
            self._fh.write("# " + " ".join(str(text).split()) + "\n")
            self._fh.flush()

    def close(self) -> None:
        """Flush and close; later writes are dropped."""
        with self._lock:
            if not self._fh.closed:
                self._fh.close()

    def __enter__(self) -> SampleLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
