"""Reading measured CSV tables with errors that name the file, the line and the column.

Column names carry their unit as a suffix after the last underscore, in SI:
``strain`` (dimensionless, no suffix), ``pressure_Pa``, ``force_N``, ``phi_rad``,
``moment_Nm``, ``voltage_V``, ``length_m``, ``time_s``, ``mass_kg``. A column with
the right name but another unit (``pressure_kPa``, ``force_mN``, ``phi_deg``...) is
refused with the factor to convert it; nothing is converted silently.

File format: comma-separated, one header line, then one row per sample. Lines
whose first non-blank character is ``#`` and completely blank lines are skipped.
Columns not asked for are ignored, except ``direction`` (see :func:`read_table`).
Line numbers in messages are 1-based physical line numbers of the file.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ocm.errors import DataError

__all__ = ["read_table", "DIRECTION_COLUMN", "LOADING_KEY", "UNIT_FACTORS"]

#: Name of the optional text column that separates loading and unloading rows.
DIRECTION_COLUMN = "direction"
#: Key of the boolean array returned for the direction column (True = loading).
LOADING_KEY = "loading"

_DIRECTION_VALUES = {"loading": True, "unloading": False}

#: Known unit suffixes: normalised suffix -> (SI suffix, factor to SI). The SI suffix
#: ``""`` is a plain dimensionless fraction (e.g. ``strain``).
UNIT_FACTORS: dict[str, tuple[str, float]] = {
    # pressure
    "Pa": ("Pa", 1.0),
    "hPa": ("Pa", 1e2),
    "kPa": ("Pa", 1e3),
    "MPa": ("Pa", 1e6),
    "mbar": ("Pa", 1e2),
    "bar": ("Pa", 1e5),
    "psi": ("Pa", 6894.757293168361),
    # force
    "N": ("N", 1.0),
    "mN": ("N", 1e-3),
    "kN": ("N", 1e3),
    "gf": ("N", 9.80665e-3),
    "kgf": ("N", 9.80665),
    # length
    "m": ("m", 1.0),
    "mm": ("m", 1e-3),
    "cm": ("m", 1e-2),
    "um": ("m", 1e-6),
    # moment
    "Nm": ("Nm", 1.0),
    "Nmm": ("Nm", 1e-3),
    "mNm": ("Nm", 1e-3),
    "Ncm": ("Nm", 1e-2),
    # angle
    "rad": ("rad", 1.0),
    "mrad": ("rad", 1e-3),
    "deg": ("rad", math.pi / 180.0),
    # voltage
    "V": ("V", 1.0),
    "mV": ("V", 1e-3),
    # time
    "s": ("s", 1.0),
    "ms": ("s", 1e-3),
    "min": ("s", 60.0),
    # mass
    "kg": ("kg", 1.0),
    "g": ("kg", 1e-3),
    # dimensionless
    "pct": ("", 1e-2),
    "percent": ("", 1e-2),
}

_MAX_SHOWN = 5

#: A number as the tables write it: ASCII digits, optional sign, point and exponent. Python's
#: float() also takes "1_000" and full-width or other Unicode digits ("１２"): refused here.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)
_INFINITY = re.compile(r"[+-]?inf(?:inity)?", re.IGNORECASE)


def norm_unit(u: str) -> str:
    """``'N_mm'``, ``'N.m'``, ``'N-m'``, ``'N·m'`` -> ``'Nmm'``, ``'Nm'``..."""
    return re.sub(r"[_.\-·* ]", "", u)


def _split(name: str) -> tuple[str, str]:
    """Split a column name into (base, unit suffix) at the last underscore."""
    if "_" in name:
        base, unit = name.rsplit("_", 1)
        return base, unit
    return name, ""


def _fmt_factor(f: float) -> str:
    return f"{f:.10g}"


def _conversion_hint(found: str, found_unit: str, wanted: str, wanted_unit: str, desc: str) -> str:
    """A sentence saying which unit ``wanted`` expects and how to convert ``found``."""
    what = f"'{wanted}' ({desc})" if desc else f"'{wanted}'"
    exp = f"in {wanted_unit}" if wanted_unit else "as a plain fraction (no unit suffix)"
    fu = UNIT_FACTORS.get(norm_unit(found_unit)) if found_unit else None
    wu = UNIT_FACTORS.get(norm_unit(wanted_unit)) if wanted_unit else ("", 1.0)
    head = (
        f"column '{found}' has unit '{found_unit}'" if found_unit else f"column '{found}' has no unit suffix"
    )
    if not found_unit:
        return (
            f"{head}, but {what} is expected {exp}: if its values are in {wanted_unit}, "
            f"rename the column to '{wanted}'"
        )
    if fu is None or wu is None:
        return f"{head}, but {what} is expected {exp}: convert the values and rename the column to '{wanted}'"
    if fu[0] != wu[0]:
        dim = wanted_unit or "a dimensionless fraction"
        return f"{head}, which is not a unit of {dim}; {what} is expected {exp}"
    factor = fu[1] / wu[1]
    unit_txt = wanted_unit if wanted_unit else "(fraction)"
    return (
        f"{head}, but {what} is expected {exp}: multiply the values by {_fmt_factor(factor)} "
        f"(1 {found_unit} = {_fmt_factor(factor)} {unit_txt}) and rename the column to '{wanted}'"
    )


def _ascii_float(cell: str) -> bool:
    """True if Python's float() reads ``cell`` (which the table format does not)."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _lines_text(lines: list[int]) -> str:
    shown = ", ".join(str(n) for n in lines[:_MAX_SHOWN])
    more = f" and {len(lines) - _MAX_SHOWN} more" if len(lines) > _MAX_SHOWN else ""
    return f"{shown}{more}"


def read_table(
    path: str | Path,
    required: Mapping[str, str],
    optional: Mapping[str, str] | None = None,
    *,
    require_direction: bool = False,
    ranges: Mapping[str, tuple[float, float, str]] | None = None,
) -> dict[str, np.ndarray]:
    """Read a measured CSV table into float arrays, checking columns and units.

    Parameters
    ----------
    path
        The CSV file.
    required
        Column name (with unit suffix, e.g. ``"force_N"``) -> human description
        (``"axial force on the load cell"``), used in error messages.
    optional
        Same for columns that may be absent; they are returned only if present.
    require_direction
        Also require the ``direction`` column.
    ranges
        Column -> (lo, hi, why): the physically plausible values (SI); a value outside is
        refused with its line numbers (a column in another unit, e.g. mV in ``voltage_V``).

    Returns
    -------
    dict
        ``{column: float array}`` for every required column and every optional
        column present, all of the same length (one entry per data row). If the
        file has a ``direction`` column (case-insensitive header, values
        ``loading`` / ``unloading``, case-insensitive), the dict also holds
        ``"loading"``: a boolean array, True on loading rows.

    Raises
    ------
    DataError
        Naming the file, the line and the column: missing file, empty file or no
        data rows, missing required columns (with the columns found), a column
        with a wrong unit suffix (with the expected unit and the conversion
        factor), duplicate columns, rows with a wrong number of cells,
        non-numeric cells (also '_' separators and non-ASCII digits), empty/NaN/inf
        cells (line numbers, at most 5 shown), unknown direction values, values
        outside ``ranges``.
    """
    optional = dict(optional or {})
    required = dict(required)
    overlap = set(required) & set(optional)
    if overlap:
        raise DataError(f"columns both required and optional: {sorted(overlap)}")
    p = Path(path)
    where = str(p)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError as exc:
        raise DataError(f"{where}: file not found") from exc
    except UnicodeDecodeError as exc:
        raise DataError(f"{where}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from exc
    except OSError as exc:
        raise DataError(f"{where}: cannot read ({exc.strerror or exc})") from exc

    # ------------------------------------------------------------- records
    records: list[tuple[int, list[str]]] = []
    reader = csv.reader(text.splitlines(keepends=True))
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row) and len(row) <= 1:
                continue  # blank line
            if row[0].lstrip().startswith("#"):
                continue  # comment line
            records.append((line, [c.strip() for c in row]))
    except csv.Error as exc:
        raise DataError(f"{where}, line {reader.line_num}: malformed CSV ({exc})") from exc
    if not records:
        raise DataError(f"{where}: the file is empty (no header line, no data)")
    header_line, header = records[0]
    rows = records[1:]

    # ------------------------------------------------------------- header
    seen: dict[str, int] = {}
    for i, name in enumerate(header):
        if not name:
            raise DataError(f"{where}, line {header_line}: header cell {i + 1} is empty")
        if name in seen:
            raise DataError(
                f"{where}, line {header_line}: column '{name}' appears twice "
                f"(header cells {seen[name] + 1} and {i + 1})"
            )
        seen[name] = i
    found_txt = ", ".join(header)

    wanted = {**required, **optional}
    unit_problems: list[str] = []
    missing: list[str] = []
    for name, desc in wanted.items():
        if name in seen:
            continue
        base, unit = _split(name)
        for col in header:
            if col.lower() == name.lower():
                unit_problems.append(
                    f"column '{col}' differs from the expected '{name}' ({desc}) only in letter "
                    f"case; unit suffixes are case-sensitive (mN is not MN): rename it to '{name}'"
                )
            elif unit and col.lower() == base.lower():
                unit_problems.append(_conversion_hint(col, "", name, unit, desc))
            elif col.lower().startswith(base.lower() + "_"):
                col_unit = col[len(base) + 1 :]
                if norm_unit(col_unit) in UNIT_FACTORS:
                    unit_problems.append(_conversion_hint(col, col_unit, name, unit, desc))
        if name in required:
            missing.append(name)
    if unit_problems or missing:
        parts = []
        if missing:
            parts.append(
                "missing required column(s) "
                + ", ".join(f"'{m}' ({required[m]})" if required[m] else f"'{m}'" for m in missing)
            )
        parts.extend(unit_problems)
        msg = f"{where}, line {header_line} (header): " + "; ".join(parts) + f". Found columns: {found_txt}"
        if len(header) == 1 and (";" in header[0] or "\t" in header[0]):
            msg += " (the file seems to use ';' or tabs as separator; ocm expects commas)"
        raise DataError(msg)

    dir_idx = next((i for i, n in enumerate(header) if n.lower() == DIRECTION_COLUMN), None)
    if require_direction and dir_idx is None:
        raise DataError(
            f"{where}, line {header_line} (header): missing required column '{DIRECTION_COLUMN}' "
            f"(loading/unloading per row). Found columns: {found_txt}"
        )

    if not rows:
        raise DataError(f"{where}: the file has a header (line {header_line}) but no data rows")

    # ------------------------------------------------------------- cells
    cols = [n for n in wanted if n in seen]
    values = {n: np.empty(len(rows)) for n in cols}
    loading = np.empty(len(rows), dtype=bool) if dir_idx is not None else None
    empty_lines: list[int] = []
    empty_detail: list[str] = []
    nonnum: list[str] = []
    n_cols = len(header)
    for r, (line, cells) in enumerate(rows):
        if len(cells) != n_cols:
            raise DataError(
                f"{where}, line {line}: {len(cells)} cell(s) but the header (line {header_line}) "
                f"has {n_cols} columns ({found_txt})"
            )
        row_empty = False
        for name in cols:
            cell = cells[seen[name]]
            if cell == "" or cell.lower() in ("nan", "na", "n/a", "null", "none"):
                row_empty = True
                if len(empty_detail) < _MAX_SHOWN:
                    empty_detail.append(f"line {line} column '{name}'")
                values[name][r] = np.nan
                continue
            if _NUMBER.fullmatch(cell) or _INFINITY.fullmatch(cell):
                v = float(cell)
            else:
                hint = (" (decimal comma? use '.')" if re.fullmatch(r"[-+]?\d+,\d+", cell) else
                        " (only ASCII digits, sign, '.' and exponent; no '_' separators or full-width digits)"
                        if _ascii_float(cell) else "")
                nonnum.append(f"line {line}, column '{name}': '{cell}' is not a number{hint}")
                continue
            if not math.isfinite(v):
                row_empty = True
                if len(empty_detail) < _MAX_SHOWN:
                    empty_detail.append(f"line {line} column '{name}' ('{cell}')")
                v = np.nan
            values[name][r] = v
        if row_empty:
            empty_lines.append(line)
        if loading is not None and dir_idx is not None:  # (both or neither)
            d = cells[dir_idx].strip().lower()
            if d not in _DIRECTION_VALUES:
                raise DataError(
                    f"{where}, line {line}, column '{header[dir_idx]}': unknown direction "
                    f"'{cells[dir_idx]}' (expected 'loading' or 'unloading')"
                )
            loading[r] = _DIRECTION_VALUES[d]
    if nonnum:
        more = f" (and {len(nonnum) - _MAX_SHOWN} more)" if len(nonnum) > _MAX_SHOWN else ""
        raise DataError(f"{where}: non-numeric cell(s): " + "; ".join(nonnum[:_MAX_SHOWN]) + more)
    if empty_lines:
        raise DataError(
            f"{where}: {len(empty_lines)} row(s) with empty or NaN/inf values at line(s) "
            f"{_lines_text(empty_lines)} ({'; '.join(empty_detail)})"
        )

    for name, (lo, hi, why) in (ranges or {}).items():
        if name not in values:
            continue
        bad = [(line, v) for (line, _), v in zip(rows, values[name]) if not lo <= v <= hi]
        if bad:
            _, unit = _split(name)
            shown = "; ".join(f"line {line}: {v:g}" for line, v in bad[:_MAX_SHOWN])
            raise DataError(
                f"{where}: column '{name}' has {len(bad)} value(s) outside {lo:g}..{hi:g} {unit} ({why}) at "
                f"line(s) {_lines_text([line for line, _ in bad])} ({shown}): values in another unit "
                f"(e.g. m{unit} in a {unit} column)? convert them"
            )

    out: dict[str, np.ndarray] = {n: values[n] for n in cols}
    if loading is not None:
        out[LOADING_KEY] = loading
    return out
