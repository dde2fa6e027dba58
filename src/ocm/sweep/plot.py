"""Figures of a results file: one column against another, coloured by a third, with the Pareto
front of the two when asked. Columns are SI (their unit in the name); the axes show mm, mm^2,
cm^3, kPa, g or deg where the suffix says m, m2, m3, Pa, kg or rad."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ocm.errors import DataError  # noqa: E402

#: column suffix -> (factor, unit shown)
DISPLAY = {"_m": (1e3, "mm"), "_m2": (1e6, "mm^2"), "_m3": (1e6, "cm^3"), "_Pa": (1e-3, "kPa"),
           "_kg": (1e3, "g"), "_rad": (180 / np.pi, "deg"), "_N": (1.0, "N"), "_N_per_m": (1.0, "N/m"),
           "_s": (1.0, "s"), "_Nm": (1.0, "N m")}
SENSES = ("max", "min")


def display(column: str) -> tuple[float, str]:
    """(factor, axis label) of a column: its values times factor are in the label's unit."""
    for suffix in sorted(DISPLAY, key=len, reverse=True):
        if column.endswith(suffix):
            factor, unit = DISPLAY[suffix]
            return factor, f"{column[: -len(suffix)]} ({unit})"
    return 1.0, column


def pareto_front(x, y, sense=("max", "max")) -> np.ndarray:
    """Indices of the points no other point beats in both x and y (``sense``: max or min per axis),
    ordered by x. A point is beaten when another is at least as good in both and better in one."""
    sx = 1.0 if sense[0] == "max" else -1.0
    sy = 1.0 if sense[1] == "max" else -1.0
    a, b = sx * np.asarray(x, float), sy * np.asarray(y, float)
    order = np.lexsort((-b, -a))  # best x first, ties: best y first
    front, best_b = [], -np.inf
    for i in order:
        if b[i] > best_b:
            front.append(i)
            best_b = b[i]
    front = np.array(front, dtype=int)
    return front[np.argsort(np.asarray(x, float)[front])]


def columns_of(table, names: dict[str, str | None]) -> dict[str, np.ndarray]:
    """The named numeric columns of a results table (DataError naming the option and the columns there are)."""
    out = {}
    for option, name in names.items():
        if name is None:
            continue
        if name not in table.column_names:
            raise DataError(f"{option} {name!r}: no such column (columns: {', '.join(table.column_names)})")
        col = table.column(name)
        import pyarrow as pa

        if not (pa.types.is_integer(col.type) or pa.types.is_floating(col.type) or pa.types.is_boolean(col.type)):
            raise DataError(f"{option} {name!r}: a {col.type} column, not numbers")
        out[option] = np.array(col.to_pylist(), dtype=float)
    return out


def scatter(table, x: str, y: str, path, color: str | None = None, pareto=None, title: str | None = None) -> dict:
    """Scatter of column ``y`` against ``x`` (rows without an error and with both values), colour
    ``color``, and the Pareto front for ``pareto`` = (sense of x, sense of y). Returns what was drawn."""
    cols = columns_of(table, {"--x": x, "--y": y, "--color": color})
    ok = np.array([e is None for e in table.column("error").to_pylist()]) if "error" in table.column_names \
        else np.ones(table.num_rows, bool)
    ok &= np.isfinite(cols["--x"]) & np.isfinite(cols["--y"])
    fx, lx = display(x)
    fy, ly = display(y)
    X, Y = cols["--x"][ok] * fx, cols["--y"][ok] * fy
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    if color is not None:
        fc, lc = display(color)
        sc = ax.scatter(X, Y, c=cols["--color"][ok] * fc, cmap="viridis", s=22, edgecolors="none")
        fig.colorbar(sc, ax=ax, label=lc)
    else:
        ax.scatter(X, Y, s=22, color="tab:blue", edgecolors="none", label="points")
    drawn = {"points": int(ok.sum()), "left_out": int((~ok).sum()), "front": []}
    if pareto is not None and ok.any():
        idx = pareto_front(X, Y, pareto)
        ax.plot(X[idx], Y[idx], "-o", color="tab:red", ms=5, mfc="none", lw=1.2,
                label=f"Pareto front ({pareto[0]} x, {pareto[1]} y)")
        points = np.array(table.column("point").to_pylist()) if "point" in table.column_names \
            else np.arange(table.num_rows)
        drawn["front"] = points[ok][idx].tolist()
        ax.legend(loc="best", fontsize=8)
    ax.set(xlabel=lx, ylabel=ly)
    note = f", {drawn['left_out']} rows with an error or no value left out" if drawn["left_out"] else ""
    ax.set_title((title or f"{ly} vs {lx}") + f"\n{drawn['points']} points{note}", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return drawn
