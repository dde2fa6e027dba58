"""Choosing a point of a results file: a row filter (``--where``) and the best row by one column.

``--where`` takes comparisons of columns and numbers joined by ``and``, ``or``, ``not`` and
parentheses, e.g. ``saturated_fraction <= 0.05 and l_max_m > 0.2`` (Python syntax; nothing but
column names, numbers, comparisons, + - * / and those three words is allowed). Rows with an error,
or without a value in a column the expression names, never qualify.
"""

from __future__ import annotations

import ast
import operator

import numpy as np

from ocm.errors import DataError

_COMPARE = {ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge,
            ast.Eq: operator.eq, ast.NotEq: operator.ne}
_ARITH = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}


def _column(table, name: str, flag: str = "--where") -> np.ndarray:
    """The values of column ``name`` (NaN where empty); a DataError naming ``flag`` if there is none."""
    if name not in table.column_names:
        raise DataError(f"{flag}: no column {name!r} (columns: {', '.join(table.column_names)})")
    return np.array([np.nan if v is None else v for v in table.column(name).to_pylist()], dtype=float)


def where(table, expr: str | None) -> np.ndarray:
    """Boolean mask of the rows of ``table`` that satisfy ``expr`` and have no error."""
    ok = np.array([e is None for e in table.column("error").to_pylist()], dtype=bool)
    if not expr:
        return ok
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise DataError(f"--where {expr!r}: not an expression ({exc.msg})") from None

    named = []

    def ev(node):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.BoolOp):
            parts = [np.asarray(ev(v), dtype=bool) for v in node.values]
            return np.logical_and.reduce(parts) if isinstance(node.op, ast.And) else np.logical_or.reduce(parts)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return ~np.asarray(ev(node.operand), dtype=bool)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -ev(node.operand)
        if isinstance(node, ast.Compare):
            left, out = ev(node.left), np.ones(table.num_rows, dtype=bool)
            for op, right in zip(node.ops, node.comparators):
                if type(op) not in _COMPARE:
                    break
                r = ev(right)
                out &= _COMPARE[type(op)](left, r)
                left = r
            else:
                return out
        if isinstance(node, ast.BinOp) and type(node.op) in _ARITH:
            return _ARITH[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.Name):
            named.append(_column(table, node.id))
            return named[-1]
        if isinstance(node, ast.Constant) and isinstance(node.value, int | float) and not isinstance(node.value, bool):
            return float(node.value)
        raise DataError(f"--where {expr!r}: {ast.unparse(node)!r} is not allowed (columns, numbers, comparisons, "
                        f"+ - * /, and, or, not)")

    with np.errstate(invalid="ignore"):
        mask = np.broadcast_to(np.asarray(ev(tree), dtype=bool), ok.shape)
    for values in named:
        ok &= np.isfinite(values)
    return ok & mask


def best(table, expr: str | None, column: str, maximize: bool = True) -> int:
    """Row index of the largest (``maximize``) or smallest value of ``column`` among the rows
    :func:`where` keeps (DataError if none does)."""
    mask = where(table, expr)
    values = _column(table, column, "--maximize" if maximize else "--minimize")
    mask &= np.isfinite(values)
    if not mask.any():
        raise DataError(f"no row without an error satisfies --where {expr!r} and has a value of {column!r}")
    candidates = np.flatnonzero(mask)
    pick = np.argmax(values[candidates]) if maximize else np.argmin(values[candidates])
    return int(candidates[pick])
