"""Lookup-table building blocks: the C1 piecewise-cubic tensor-product table on a uniform grid
(:class:`HermiteTable`) with its Hermite data (docs/model.md section 6). No pydantic here: loading and
querying a table does not need it (the grid schema is :mod:`ocm.lut.grid`)."""

from __future__ import annotations

import functools
import math
from itertools import product

import numpy as np

from ocm.errors import DataError

REBUILD = "rebuild it with `ocm lut build --design DESIGN --out FILE`"


def fmt(x: float, unit: str = "") -> str:
    """A number in 6 significant digits, with an optional unit (for messages)."""
    return f"{x:.6g}{' ' + unit if unit else ''}"


def pressure_nodes(lo: float, hi: float, step: float) -> np.ndarray:
    """Uniform pressure nodes from lo to hi with a step of at most ``step``."""
    n = max(2, int(math.ceil((hi - lo) / step - 1e-9)) + 1)
    return np.linspace(lo, hi, max(n, 4))


# =====================================================================================
# piecewise-cubic tensor-product tables on uniform grids
# =====================================================================================
#: [f(0), f'(0), f(1), f'(1)] (unit cell) -> monomial coefficients a_0..a_3
_HM = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [-3, -2, 3, -1], [2, 1, -2, 1]])
_CHUNK = 1 << 15


def index_key(m: tuple[int, ...]) -> str:
    return "".join(str(int(k)) for k in m)


def _dspline(values: np.ndarray, axis: int, step: float) -> np.ndarray:
    """Derivative along ``axis`` of the not-a-knot cubic spline through uniform samples."""
    from scipy.interpolate import make_interp_spline

    n = values.shape[axis]
    x = np.arange(n) * step
    spl = make_interp_spline(x, values, k=min(3, n - 1), axis=axis)
    return spl.derivative()(x)


def hermite_data(values: np.ndarray, steps, exact: dict[int, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Hermite data {multi-index: array}: exact first derivatives where given, spline
    derivatives otherwise; mixed derivatives as the mean of the spline derivatives of
    the lower-order data along each of their axes."""
    d = values.ndim
    data = {index_key((0,) * d): values}
    exact = exact or {}
    for k in range(d):
        m = tuple(int(i == k) for i in range(d))
        data[index_key(m)] = exact[k] if k in exact else _dspline(values, k, steps[k])
    for order in range(2, d + 1):
        for m in product((0, 1), repeat=d):
            if sum(m) != order:
                continue
            ests = []
            for k in range(d):
                if m[k]:
                    lower = tuple(m[i] - (i == k) for i in range(d))
                    ests.append(_dspline(data[index_key(lower)], k, steps[k]))
            data[index_key(m)] = np.mean(ests, axis=0)
    return data


class HermiteTable:
    """A C1 piecewise-cubic tensor-product interpolant on a uniform grid (1-3 axes).

    ``data`` maps a multi-index string ("00", "10", "01", "11" in 2-D) to the nodal
    derivative of that order (physical units). Coefficients per cell are monomials in
    the local coordinates t_k in [0, 1]; flat layout a*16 + b*4 + c (3-D).
    """

    def __init__(self, lo, step, n, data: dict[str, np.ndarray]):
        self.lo = tuple(float(v) for v in lo)
        self.step = tuple(float(v) for v in step)
        self.n = tuple(int(v) for v in n)
        self.d = len(self.n)
        self.data = {k: np.ascontiguousarray(v, dtype=float) for k, v in data.items()}
        for k, v in self.data.items():
            if v.shape != self.n:
                raise DataError(f"LUT table data {k!r} has shape {v.shape}, expected {self.n}")
        self.hi = tuple(lo_ + (n_ - 1) * s for lo_, s, n_ in zip(self.lo, self.step, self.n))
        self.inv = tuple(1.0 / s for s in self.step)
        self.cells = tuple(k - 1 for k in self.n)

    @functools.cached_property
    def coef(self) -> np.ndarray:
        """Monomial coefficients per cell (cells, 4**d), computed from the nodal data on first use
        (a LUT loaded with its pack cache never needs them: :func:`ocm.lut.cache.cached_pack`)."""
        return self._coefficients()

    def _coefficients(self) -> np.ndarray:
        d, cells = self.d, self.cells
        G = np.empty(cells + (4,) * d)
        for m in product((0, 1), repeat=d):
            scale = math.prod(self.step[k] for k in range(d) if m[k])
            A = self.data[index_key(m)] * scale
            for o in product((0, 1), repeat=d):
                sl = tuple(slice(o[k], o[k] + cells[k]) for k in range(d))
                p = tuple(2 * o[k] + m[k] for k in range(d))
                G[(Ellipsis,) + p] = A[sl]
        # C[..., a, b, c] = sum_pqr HM[a, p] HM[b, q] HM[c, r] G[..., p, q, r], one axis at a time with
        # the rows of _HM written out (no BLAS call: under load its threads made this take seconds)
        C = G
        for k in range(d):
            ax = C.ndim - d + k
            f0, d0, f1, d1 = (np.take(C, i, axis=ax) for i in range(4))
            C = np.stack([f0, d0, 3 * (f1 - f0) - 2 * d0 - d1, 2 * (f0 - f1) + d0 + d1], axis=ax)
        return np.ascontiguousarray(C.reshape(-1, 4**d))

    def nodes(self, k: int) -> np.ndarray:
        return self.lo[k] + np.arange(self.n[k]) * self.step[k]

    # ---- vectorised evaluation; inputs in grid units u_k = (x_k - lo_k)/step_k, inside
    def eval_u(self, us, order=None) -> np.ndarray:
        us = [np.asarray(u, float) for u in us]
        shape = np.broadcast(*us).shape
        us = [np.broadcast_to(u, shape).ravel() for u in us]
        order = order or (0,) * self.d
        out = np.empty(us[0].size)
        for a in range(0, out.size, _CHUNK):
            sl = slice(a, a + _CHUNK)
            idx = np.zeros(us[0][sl].size, dtype=np.intp)
            basis = []
            for k in range(self.d):
                u = us[k][sl]
                i = np.minimum(u.astype(np.intp), self.cells[k] - 1)
                i = np.maximum(i, 0)
                t = u - i
                idx = idx * self.cells[k] + i
                if order[k] == 0:
                    B = np.stack([np.ones_like(t), t, t * t, t * t * t], -1)
                else:
                    B = np.stack([np.zeros_like(t), np.ones_like(t), 2 * t, 3 * t * t], -1) * self.inv[k]
                basis.append(B)
            C = self.coef[idx]
            if self.d == 1:
                W = basis[0]
            elif self.d == 2:
                W = (basis[0][:, :, None] * basis[1][:, None, :]).reshape(-1, 16)
            else:
                W = basis[0][:, :, None, None] * basis[1][:, None, :, None] * basis[2][:, None, None, :]
                W = W.reshape(-1, 64)
            out[sl] = np.einsum("nk,nk->n", C, W)
        return out.reshape(shape)

    def at(self, *x, order=None) -> np.ndarray:
        """Vectorised evaluation at physical coordinates (assumed inside)."""
        us = [(np.asarray(v, float) - self.lo[k]) * self.inv[k] for k, v in enumerate(x)]
        return self.eval_u(us, order)

    # ---- storage
    def arrays(self, name: str) -> dict[str, np.ndarray]:
        out = {f"{name}__grid": np.array([self.lo, self.step, self.n], dtype=float)}
        for k, v in self.data.items():
            out[f"{name}__d{k}"] = v
        return out

    @classmethod
    def from_arrays(cls, name: str, arrays: dict[str, np.ndarray]) -> "HermiteTable":
        try:
            g = arrays[f"{name}__grid"]
            d = g.shape[1]
            data = {index_key(m): arrays[f"{name}__d{index_key(m)}"] for m in product((0, 1), repeat=d)}
        except (KeyError, IndexError) as exc:
            raise DataError(f"LUT file lacks table {name!r} ({exc}); {REBUILD}") from None
        return cls(g[0], g[1], g[2].astype(int), data)

    def sub(self, axis: int, i0: int, i1: int) -> "HermiteTable":
        """The table restricted to nodes i0..i1 (inclusive) along ``axis`` (same data)."""
        sl = [slice(None)] * self.d
        sl[axis] = slice(i0, i1 + 1)
        lo = list(self.lo)
        lo[axis] = self.lo[axis] + i0 * self.step[axis]
        n = list(self.n)
        n[axis] = i1 - i0 + 1
        return HermiteTable(lo, self.step, n, {k: v[tuple(sl)] for k, v in self.data.items()})


