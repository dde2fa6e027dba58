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

    Lines go to an unbuffered binary file, so the log knows how many bytes reached the
    OS. A failed write (a full disk: ENOSPC after part of a line) never raises from
    :meth:`write` or :meth:`comment`: the partial line is cut off again (``truncate`` to
    the last complete line, which needs no space), a short ``# fault: log write failed``
    line is attempted (cut off too if it does not fit), later rows are dropped and
    counted, and :attr:`error` says what happened; the file stays a parseable table of
    complete rows. ``file``: an open binary file to use instead of opening ``path``.
    """

    def __init__(self, path: str | Path, columns: Sequence[str], file=None) -> None:
        self.path = Path(path)
        self.columns = tuple(columns)
        if any("," in c or not c for c in self.columns):
            raise DesignError(f"log columns {self.columns!r}: names must be non-empty, without ','")
        try:
            if file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                file = self.path.open("wb", buffering=0)
            self._fh = file
        except OSError as exc:
            raise DesignError(f"log file {self.path}: cannot be written ({exc.strerror})") from None
        self._lock = threading.Lock()
        self.n_rows = 0
        self.dropped = 0
        self.error: str | None = None
        self._good = 0  # bytes of complete lines in the file
        if not self._put(",".join(self.columns) + "\n"):
            raise DesignError(f"log file {self.path}: cannot be written ({self.error})")

    def _put(self, line: str) -> bool:
        """Write one whole line (lock held); on failure cut it off and return False."""
        data = line.encode("ascii", "replace")
        try:
            view = memoryview(data)
            while view:
                n = self._fh.write(view)
                if n is None:  # a non-blocking file that took nothing: count it as a failure
                    raise OSError(0, "the file accepted no bytes")
                view = view[n:]
        except OSError as exc:
            cause = exc.strerror or str(exc)
            try:
                self._fh.truncate(self._good)
                self._fh.seek(self._good)
            except OSError:
                cause += "; the partial line could not be cut off"
            if self.error is None:
                self.error = f"write failed after {self.n_rows} rows ({cause})"
            return False
        self._good += len(data)
        return True

    @property
    def failed(self) -> bool:
        return self.error is not None

    def write(self, row: Sequence[object]) -> bool:
        """Append one row (exactly one value per column) and flush it. False if the row was
        not written (the log failed now or earlier, see :attr:`error`, or is closed)."""
        if len(row) != len(self.columns):
            raise DesignError(f"log row has {len(row)} values, the header {len(self.columns)}")
        line = ",".join(_cell(v) for v in row) + "\n"
        with self._lock:
            if self._fh.closed:
                return False
            if self.error is not None:
                self.dropped += 1
                return False
            if not self._put(line):
                self.dropped += 1
                self._put(f"# fault: log {self.error}; later rows not logged\n")
                return False
            self.n_rows += 1
            return True

    def comment(self, text: str) -> bool:
        """Append ``# text`` (one line; newlines are replaced by spaces). False if it could not
        be written (it is then not in the file at all)."""
        with self._lock:
            if self._fh.closed:
                return False
            return self._put("# " + " ".join(str(text).split()) + "\n")

    def close(self) -> None:
        """Close; later writes are dropped."""
        with self._lock:
            if not self._fh.closed:
                try:
                    self._fh.close()
                except OSError as exc:
                    self.error = self.error or f"closing failed ({exc.strerror or exc})"

    def __enter__(self) -> SampleLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
