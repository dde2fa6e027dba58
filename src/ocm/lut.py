"""Lookup tables for the inverse maps of the OCM model (paper eqs. 24, 25, 36).

The forward model is an equilibrium solve per point (a few microseconds compiled, and
an inverse would need a root search around it); a controller needs the inverse maps many
times per sample. :func:`build_lut` tabulates the forward maps once on uniform grids and
pre-inverts them, so every query is a cell index computed arithmetically plus one
piecewise-cubic evaluation:

``strain(F, P)``      eq. 24, eps = F_A*(F, P): table eps(u, P), u the force normalised
                      between the table's force at its strain ends at that pressure.
``pressure(F, eps)``  eq. 36 per actuator, P with F_A(eps, P) = F: F is increasing in P
                      (dF/dP = dV/dl > 0); closed form when F is affine in P
                      (``inner="prescribed"``), else a table P(eps, v) with v the force
                      normalised between its values at the table's pressure ends.
``force(eps, P)``     forward F_A from the table (cubic Hermite in eps and P with the
                      model's exact derivatives dF/dl and dF/dP = area).
``phi(M, s, P)``      eq. 25, phi = F_B*(M, s): table w(eps0, mu, P) with w = phi R / s
                      the fraction of the feasible wedge phi < s/R and mu = M / M(w_max).
``moment(phi, s, P)`` forward F_B from a table M(eps0, w, P).

All tables are C1 piecewise-cubic tensor products on uniform grids, built from
Hermite data (values, first and mixed derivatives at the nodes; exact model
derivatives where the model provides them, cubic-spline derivatives otherwise).
The inverse tables get their nodal values by solving on the forward table and their
first derivatives by implicit differentiation. Decisions and accuracy: docs/model.md section 6.

Every query returns ``Query(value, inside)``. Outside the table ``clamp=False``
(default) raises :class:`RangeError` naming the query and the table's range;
``clamp=True`` clamps to the table and reports ``inside=False``. Scalars in give a
float and a bool out. Every query runs the compiled evaluators of :mod:`ocm.lut_kernels`
(a few microseconds per scalar call, tens of nanoseconds per query in a batch).
"""

from __future__ import annotations

import datetime
import hashlib
import io
import json
import math
import os
import time
import warnings
import zipfile
import zlib
from itertools import product
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pydantic

import ocm
from ocm.config import Frozen
from ocm.design import Design, make_design
from ocm import lut_kernels as lk
from ocm.errors import ConvergenceError, DataError, DesignError, RangeError

__all__ = [
    "Query",
    "LUTGrid",
    "ActuatorLUT",
    "MonotonicityWarning",
    "AccuracyWarning",
    "TOLERANCES",
    "build_lut",
    "default_lut",
    "cache_dir",
    "FORMAT",
    "MODELS",
]

#: File format tag stored in every LUT file.
FORMAT = "ocm-lut/1"
#: Forward models a table can be built from.
MODELS = ("layer", "stack")
#: Largest default strain for the ``prescribed`` inner mode: its kinematic path is
#: singular at eps* (dr/dh ~ 1/sqrt(h_max - h)); see docs/model.md section 6.
PRESCRIBED_STRAIN_MAX = 1.8
_REBUILD = "rebuild it with `ocm lut build --design DESIGN --out FILE`"


class Query(NamedTuple):
    """Result of a table query: the value(s) and whether each query was inside the table."""

    value: Any  # float for scalar queries, else np.ndarray
    inside: Any  # bool for scalar queries, else np.ndarray of bool (same shape)


class MonotonicityWarning(UserWarning):
    """The forward map is not monotone (or the model does not converge) somewhere in the
    requested grid; the table was restricted to the branch continuous with the rest state."""


class AccuracyWarning(UserWarning):
    """The build self-check found table errors above the documented tolerances."""


#: Self-check tolerances (table vs model at random points); see docs/model.md section 6.
TOLERANCES = {"force_err_N": 1e-4, "strain_err": 1e-4, "moment_err_Nm": 1e-5, "phi_err_rad": 1e-4}


class LUTGrid(Frozen):
    """Grid of a lookup table (SI). ``None`` picks the documented default.

    Axial tables: uniform in strain (``n_strain`` nodes over [strain_min, strain_max])
    and pressure (step ``pressure_step_Pa``); the inverted tables have ``n_force``
    nodes along the normalised force. Bending tables: uniform in initial strain
    eps0 = s/l0 - 1, in the wedge fraction w = phi R / s (``n_bend_angle`` nodes over
    [0, bend_angle_fraction_max]) and in pressure (step ``bend_pressure_step_Pa``).
    """

    strain_min: float | None = pydantic.Field(default=None, gt=-1.0, description="lowest strain (default -0.99)")
    strain_max: float | None = pydantic.Field(
        default=None, description="highest strain (default eps* relaxed, 1.8 prescribed)"
    )
    n_strain: int = pydantic.Field(default=129, ge=4, le=20001, description="strain nodes of the forward table")
    pressure_min_Pa: float = pydantic.Field(default=0.0, ge=-101_325.0, description="lowest gauge pressure (Pa)")
    pressure_max_Pa: float = pydantic.Field(default=40_000.0, description="highest gauge pressure (Pa)")
    pressure_step_Pa: float = pydantic.Field(default=2_000.0, gt=0, description="pressure step (Pa)")
    n_force: int = pydantic.Field(default=129, ge=4, le=20001, description="nodes along the normalised force")
    force_min_N: float | None = pydantic.Field(default=None, description="optional: refuse strain queries below this force")
    force_max_N: float | None = pydantic.Field(default=None, description="optional: refuse strain queries above this force")
    bending: bool = pydantic.Field(default=True, description="also build the bending tables")
    bend_strain_min: float | None = pydantic.Field(default=None, gt=-1.0, description="default: strain_min")
    bend_strain_max: float | None = pydantic.Field(default=None, description="default: strain_max")
    n_bend_strain: int = pydantic.Field(default=49, ge=4, le=2001)
    n_bend_angle: int = pydantic.Field(default=33, ge=4, le=2001)
    bend_angle_fraction_max: float = pydantic.Field(
        default=0.98, gt=0, lt=1, description="largest phi as a fraction of phi_max = s/R"
    )
    bend_pressure_step_Pa: float = pydantic.Field(default=2_500.0, gt=0)
    n_bend_moment: int = pydantic.Field(default=33, ge=4, le=2001, description="nodes along the normalised moment")

    @pydantic.model_validator(mode="after")
    def _order(self) -> "LUTGrid":
        if self.pressure_max_Pa <= self.pressure_min_Pa:
            raise ValueError(f"pressure_max_Pa = {self.pressure_max_Pa} must exceed pressure_min_Pa = {self.pressure_min_Pa}")
        for lo, hi, what in (
            (self.strain_min, self.strain_max, "strain"),
            (self.bend_strain_min, self.bend_strain_max, "bend_strain"),
            (self.force_min_N, self.force_max_N, "force"),
        ):
            if lo is not None and hi is not None and hi <= lo:
                raise ValueError(f"{what}_max = {hi} must exceed {what}_min = {lo}")
        return self

    def resolve(self, design: Design, inner: str) -> dict:
        """The concrete ranges for a design (defaults filled in), checked against eps*."""
        e_lo = -0.99 if self.strain_min is None else self.strain_min
        if self.strain_max is not None:
            e_hi = self.strain_max
        else:
            e_hi = design.eps_star if inner == "relaxed" else min(PRESCRIBED_STRAIN_MAX, design.eps_star)
        b_lo = e_lo if self.bend_strain_min is None else self.bend_strain_min
        b_hi = e_hi if self.bend_strain_max is None else self.bend_strain_max
        for name, v in (("strain_max", e_hi), ("bend_strain_max", b_hi)):
            if v > design.eps_star:
                raise DesignError(f"LUT grid: {name} = {v} exceeds eps* = {design.eps_star:.6g} of design {design.name!r}")
        for name, lo, hi in (("strain", e_lo, e_hi), ("bend_strain", b_lo, b_hi)):
            if hi <= lo:
                raise DesignError(f"LUT grid: {name}_max = {hi:.6g} must exceed {name}_min = {lo:.6g}")
        return dict(strain=(e_lo, e_hi), bend_strain=(b_lo, b_hi))


def _pressure_nodes(lo: float, hi: float, step: float) -> np.ndarray:
    """Uniform pressure nodes from lo to hi with a step of at most ``step``."""
    n = max(2, int(math.ceil((hi - lo) / step - 1e-9)) + 1)
    return np.linspace(lo, hi, max(n, 4))


# =====================================================================================
# piecewise-cubic tensor-product tables on uniform grids
# =====================================================================================
#: [f(0), f'(0), f(1), f'(1)] (unit cell) -> monomial coefficients a_0..a_3
_HM = np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [-3, -2, 3, -1], [2, 1, -2, 1]])
_CHUNK = 1 << 15


def _key(m: tuple[int, ...]) -> str:
    return "".join(str(int(k)) for k in m)


def _dspline(values: np.ndarray, axis: int, step: float) -> np.ndarray:
    """Derivative along ``axis`` of the not-a-knot cubic spline through uniform samples."""
    from scipy.interpolate import make_interp_spline

    n = values.shape[axis]
    x = np.arange(n) * step
    spl = make_interp_spline(x, values, k=min(3, n - 1), axis=axis)
    return spl.derivative()(x)


def _complete(values: np.ndarray, steps, exact: dict[int, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Hermite data {multi-index: array}: exact first derivatives where given, spline
    derivatives otherwise; mixed derivatives as the mean of the spline derivatives of
    the lower-order data along each of their axes."""
    d = values.ndim
    data = {_key((0,) * d): values}
    exact = exact or {}
    for k in range(d):
        m = tuple(int(i == k) for i in range(d))
        data[_key(m)] = exact[k] if k in exact else _dspline(values, k, steps[k])
    for order in range(2, d + 1):
        for m in product((0, 1), repeat=d):
            if sum(m) != order:
                continue
            ests = []
            for k in range(d):
                if m[k]:
                    lower = tuple(m[i] - (i == k) for i in range(d))
                    ests.append(_dspline(data[_key(lower)], k, steps[k]))
            data[_key(m)] = np.mean(ests, axis=0)
    return data


class _Table:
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
        self.coef = self._coefficients()

    def _coefficients(self) -> np.ndarray:
        d, cells = self.d, self.cells
        G = np.empty(cells + (4,) * d)
        for m in product((0, 1), repeat=d):
            scale = math.prod(self.step[k] for k in range(d) if m[k])
            A = self.data[_key(m)] * scale
            for o in product((0, 1), repeat=d):
                sl = tuple(slice(o[k], o[k] + cells[k]) for k in range(d))
                p = tuple(2 * o[k] + m[k] for k in range(d))
                G[(Ellipsis,) + p] = A[sl]
        letters = "abc"[:d]
        inner = "pqr"[:d]
        spec = ",".join(f"{letters[k]}{inner[k]}" for k in range(d)) + f",...{inner}->...{letters}"
        C = np.einsum(spec, *([_HM] * d), G)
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
                W = (basis[0][:, :, None, None] * basis[1][:, None, :, None] * basis[2][:, None, None, :]).reshape(-1, 64)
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
    def from_arrays(cls, name: str, arrays: dict[str, np.ndarray]) -> "_Table":
        try:
            g = arrays[f"{name}__grid"]
            d = g.shape[1]
            data = {_key(m): arrays[f"{name}__d{_key(m)}"] for m in product((0, 1), repeat=d)}
        except (KeyError, IndexError) as exc:
            raise DataError(f"LUT file lacks table {name!r} ({exc}); {_REBUILD}") from None
        return cls(g[0], g[1], g[2].astype(int), data)

    def sub(self, axis: int, i0: int, i1: int) -> "_Table":
        """The table restricted to nodes i0..i1 (inclusive) along ``axis`` (same data)."""
        sl = [slice(None)] * self.d
        sl[axis] = slice(i0, i1 + 1)
        lo = list(self.lo)
        lo[axis] = self.lo[axis] + i0 * self.step[axis]
        n = list(self.n)
        n[axis] = i1 - i0 + 1
        return _Table(lo, self.step, n, {k: v[tuple(sl)] for k, v in self.data.items()})


# =====================================================================================
# building: monotone branches, inversion
# =====================================================================================
def _branch(good_cells: np.ndarray, rest_u: float) -> tuple[int, int]:
    """Node range (i0, i1) of the run of good cells that contains (or is nearest to)
    the rest state at grid coordinate ``rest_u``."""
    n_cells = good_cells.size
    runs, start = [], None
    for i, g in enumerate(good_cells):
        if g and start is None:
            start = i
        if not g and start is not None:
            runs.append((start, i - 1))
            start = None
    if start is not None:
        runs.append((start, n_cells - 1))
    if not runs:
        raise RangeError("no cell of the table is monotone with converged nodes; choose another grid range")

    def dist(run):
        a, b = run[0], run[1] + 1  # node span
        return 0.0 if a <= rest_u <= b else min(abs(rest_u - a), abs(rest_u - b))

    a, b = min(runs, key=lambda r: (dist(r), -(r[1] - r[0])))
    return a, b + 1


def _monotone_cells(tab: _Table, axis: int, sign: float, samples: int = 9) -> np.ndarray:
    """For each cell along ``axis``: is sign * d tab / d axis > 0 everywhere sampled?

    Sampled at ``samples`` points per cell along ``axis`` and at the nodes and cell
    midpoints of the other axes (the derivative is a quadratic in each cell along the
    axis; 9 samples per cell bound its minimum closely)."""
    grids = []
    for k in range(tab.d):
        if k == axis:
            g = (np.arange(tab.cells[k])[:, None] + np.linspace(0, 1, samples)[None, :]).ravel()
        else:
            g = np.arange(0, tab.n[k] - 0.5, 0.5)
        grids.append(g)
    mesh = np.meshgrid(*grids, indexing="ij")
    order = tuple(int(k == axis) for k in range(tab.d))
    der = sign * tab.eval_u(mesh, order)
    der = np.moveaxis(der, axis, 0).reshape(tab.cells[axis], samples, -1)
    return np.all(der > 0, axis=(1, 2))


def _solve_column(tab: _Table, axis: int, fixed: tuple, target: np.ndarray) -> np.ndarray:
    """Solve tab(x, fixed) = target for x along ``axis`` (monotone), other axes at the
    node indices ``fixed`` (tuple with None at ``axis``); vectorised over ``target``."""
    sl = tuple(slice(None) if k == axis else fixed[k] for k in range(tab.d))
    f = tab.data[_key((0,) * tab.d)][sl]
    df = tab.data[_key(tuple(int(k == axis) for k in range(tab.d)))][sl]
    h = tab.step[axis]
    inc = f[-1] > f[0]
    fs = f if inc else -f
    tg = target if inc else -target
    i = np.clip(np.searchsorted(fs, tg) - 1, 0, f.size - 2)
    f0, f1 = f[i], f[i + 1]
    d0, d1 = df[i] * h, df[i + 1] * h
    a2 = -3 * f0 - 2 * d0 + 3 * f1 - d1
    a3 = 2 * f0 + d0 - 2 * f1 + d1
    lo_t, hi_t = np.zeros_like(target), np.ones_like(target)
    t = np.clip((target - f0) / np.where(f1 != f0, f1 - f0, 1.0), 0.0, 1.0)
    for _ in range(60):
        val = f0 + t * (d0 + t * (a2 + t * a3)) - target
        der = d0 + t * (2 * a2 + 3 * t * a3)
        up = (val > 0) == inc
        hi_t = np.where(up, t, hi_t)
        lo_t = np.where(up, lo_t, t)
        tn = t - val / np.where(der != 0, der, 1.0)
        bad = ~((tn > lo_t) & (tn < hi_t)) | (der == 0)
        tn = np.where(bad, 0.5 * (lo_t + hi_t), tn)
        if np.all(np.abs(tn - t) < 1e-15):
            t = tn
            break
        t = tn
    return tab.lo[axis] + (i + t) * h


def _invert(fwd: _Table, axis: int, n_u: int) -> tuple[_Table, _Table, _Table]:
    """Pre-invert a table monotone along ``axis``: returns (inverse, edge_lo, edge_hi).

    The inverse has the normalised value u = (f - f_lo)/(f_hi - f_lo) in place of
    ``axis`` (u in [0, 1]; f_lo, f_hi the table at the two ends of ``axis``), the
    other axes unchanged, and gives the ``axis`` coordinate. Edges are tables over
    the other axes with the forward table's exact Hermite data on those faces.
    """
    d = fwd.d
    others = [k for k in range(d) if k != axis]

    def face(idx):
        data = {}
        for m in product((0, 1), repeat=d - 1):
            full = [0] * d
            for kk, mm in zip(others, m):
                full[kk] = mm
            sl = tuple(idx if k == axis else slice(None) for k in range(d))
            data[_key(m)] = fwd.data[_key(tuple(full))][sl]
        return _Table([fwd.lo[k] for k in others], [fwd.step[k] for k in others], [fwd.n[k] for k in others], data)

    e0, e1 = face(0), face(fwd.n[axis] - 1)
    u = np.linspace(0.0, 1.0, n_u)
    shape = list(fwd.n)
    shape[axis] = n_u
    X = np.empty(shape)
    ranges = [range(fwd.n[k]) for k in others]
    v0 = e0.data[_key((0,) * (d - 1))]
    v1 = e1.data[_key((0,) * (d - 1))]
    for idx in product(*ranges):
        fixed = [None] * d
        for kk, ii in zip(others, idx):
            fixed[kk] = ii
        target = v0[idx] + u * (v1[idx] - v0[idx])
        sl = tuple(slice(None) if k == axis else fixed[k] for k in range(d))
        X[sl] = _solve_column(fwd, axis, tuple(fixed), target)
    X = np.clip(X, fwd.lo[axis], fwd.hi[axis])
    ends = [slice(None)] * d
    ends[axis] = 0
    X[tuple(ends)] = fwd.lo[axis]  # u = 0 and u = 1 are the table's ends exactly
    ends[axis] = n_u - 1
    X[tuple(ends)] = fwd.hi[axis]
    # implicit first derivatives at the inverse nodes, from the forward table
    coords = []
    for k in range(d):
        if k == axis:
            coords.append(X)
        else:
            sh = [1] * d
            sh[k] = fwd.n[k]
            coords.append(np.broadcast_to(fwd.nodes(k).reshape(sh), X.shape))
    f_x = fwd.at(*coords, order=tuple(int(k == axis) for k in range(d)))
    ush = [1] * d
    ush[axis] = n_u
    uu = u.reshape(ush)
    exact = {axis: np.broadcast_to(np.expand_dims(v1 - v0, axis), X.shape) / f_x}
    for j, k in enumerate(others):
        m_face = tuple(int(i == j) for i in range(d - 1))
        g0 = np.expand_dims(e0.data[_key(m_face)], axis)
        g1 = np.expand_dims(e1.data[_key(m_face)], axis)
        f_k = fwd.at(*coords, order=tuple(int(i == k) for i in range(d)))
        exact[k] = (g0 + uu * (g1 - g0) - f_k) / f_x
    steps = list(fwd.step)
    steps[axis] = 1.0 / (n_u - 1)
    data = _complete(X, steps, exact)
    lo = list(fwd.lo)
    lo[axis] = 0.0
    return _Table(lo, steps, shape, data), e0, e1


# =====================================================================================
# the table object
# =====================================================================================
_NUM = (float, int)

def _fmt(x: float, unit: str = "") -> str:
    return f"{x:.6g}{' ' + unit if unit else ''}"


class ActuatorLUT:
    """Lookup tables of one design: axial inverse/forward maps and bending maps.

    Build with :func:`build_lut` (or :func:`default_lut`), store with :meth:`save`,
    read back with :meth:`load`. ``meta`` holds the provenance (design, digest, model
    version, model name, inner mode, units, build time, grid, notes).
    """

    def __init__(self, design: Design, meta: dict, tables: dict[str, _Table]):
        self.design = design
        self.meta = meta
        self._t = tables
        self._setup()

    # ---------------------------------------------------------------- set-up
    def _setup(self) -> None:
        t = self._t
        fw = t["axial_force"]
        self._fw = fw
        self._e = (fw.lo[0], fw.inv[0], fw.hi[0], fw.n[0] - 1.0)
        self._p = (fw.lo[1], fw.inv[1], fw.hi[1], fw.n[1] - 1.0)
        self._sinv = t["strain_inverse"]
        fr = self.meta.get("force_limits_N", [None, None])
        self._fmin = -math.inf if fr[0] is None else float(fr[0])
        self._fmax = math.inf if fr[1] is None else float(fr[1])
        self._affine = "pressure_inverse" not in t
        pe = fw if self._affine else t["pressure_inverse"]
        self._pe = (pe.lo[0], pe.inv[0], pe.hi[0], pe.n[0] - 1.0)
        self._bend = "bend_moment" in t
        if self._bend:
            bm = t["bend_moment"]
            self._bm = bm
            self._be = (bm.lo[0], bm.inv[0], bm.hi[0], bm.n[0] - 1.0)
            self._bw = (bm.lo[1], bm.inv[1], bm.hi[1], bm.n[1] - 1.0)
            self._bp = (bm.lo[2], bm.inv[2], bm.hi[2], bm.n[2] - 1.0)
        self._R = self.design.ring_radius
        self._l0 = self.design.l0_m
        self._B, row = lk.pack(self)
        self._LM = row[None]

    @property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(blob, row) of this LUT for the compiled evaluators of :mod:`ocm.lut_kernels`."""
        return self._B, self._LM[0]

    # ---------------------------------------------------------------- raw tables
    def hermite_tables(self) -> dict[str, tuple]:
        """The raw tables, for compiled evaluators (:mod:`ocm.lut_kernels`).

        ``name -> (lo, step, n, coef)`` for every table (names as in the file format:
        ``axial_force``, ``strain_inverse``, ``strain_edge_lo``, ...): per axis the first node
        ``lo``, the node spacing ``step`` and the node count ``n``; ``coef`` (read-only view,
        not a copy), shape ``(prod(n - 1), 4**d)``, the monomial coefficients of each cell
        (cells row major, power index ``a*16 + b*4 + c`` in the cell's local coordinates in
        [0, 1]).
        """
        out = {}
        for name, t in self._t.items():
            coef = t.coef.view()
            coef.flags.writeable = False
            out[name] = (t.lo, t.step, t.n, coef)
        return out

    # ---------------------------------------------------------------- ranges
    @property
    def strain_range(self) -> tuple[float, float]:
        return self._e[0], self._e[2]

    @property
    def pressure_range(self) -> tuple[float, float]:
        return self._p[0], self._p[2]

    @property
    def pressure_strain_range(self) -> tuple[float, float]:
        """Strains at which :meth:`pressure` is tabulated (F increasing in P there)."""
        return self._pe[0], self._pe[2]

    def force_range(self, pressure) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) tabulated force (N) at ``pressure`` (Pa)."""
        shape, (P,) = lk.flat_args(pressure)
        fa, fb = np.empty(math.prod(shape)), np.empty(math.prod(shape))
        lk.strain_edges_batch(self._LM, 0, self._B, P, fa, fb)
        return np.minimum(fa, fb).reshape(shape), np.maximum(fa, fb).reshape(shape)

    def _need_bend(self):
        if not self._bend:
            raise RangeError(f"this LUT has no bending tables (built with bending = false); {_REBUILD}")

    # ---------------------------------------------------------------- evaluation
    def _scalar(self, kernel, error, clamp, *x):
        """One scalar query through a compiled evaluator: Query(float, bool)."""
        value, *_, inside = kernel(self._LM, 0, self._B, *x)
        if not inside and (not clamp or not all(map(math.isfinite, x))):
            error(*(np.array(v) for v in x), inside=np.array(False))
        return Query(value, inside)

    def _batch(self, kernel, error, clamp, *x, n_values: int = 1):
        """A vectorised query through a compiled batch kernel: Query(array, bool array), the
        value a tuple of ``n_values`` arrays when the kernel gives more than one."""
        shape, args = lk.flat_args(*x)
        n = math.prod(shape)
        inside = np.empty(n, dtype=bool)
        values = [np.empty(n) for _ in range(n_values)]
        bad = lk.run(kernel, self._LM, 0, self._B, args, (inside, *values))
        inside = inside.reshape(shape)
        if bad or (not clamp and not inside.all()):
            error(*np.broadcast_arrays(*(np.asarray(v, float) for v in x)), inside=inside)
        values = tuple(v.reshape(shape) for v in values)
        return Query(values[0] if n_values == 1 else values, inside)

    # ---------------------------------------------------------------- errors
    @staticmethod
    def _first_bad(mask, *arrays):
        i = int(np.flatnonzero(~mask.ravel())[0])
        return int((~mask).sum()), [float(np.ravel(a)[i]) for a in arrays]

    def _raise(self, what: str, n_bad: int, n_all: int, point: str, why: str):
        count = "" if n_all == 1 else f"{n_bad} of {n_all} queries outside the table, first: "
        raise RangeError(
            f"{what}: {count}{point} is outside the table: {why}. Pass clamp=True to clamp to "
            f"the table (inside=False reports it), or build a LUT with a larger grid (`ocm lut build --help`)"
        )

    @staticmethod
    def _check_finite(what: str, *arrays):
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise RangeError(f"{what}: inputs must be finite; got NaN or inf")

    # ---------------------------------------------------------------- eq. 24
    def strain(self, force, pressure, clamp: bool = False) -> Query:
        """eq. 24: strain eps with F_A(eps, P) = force (N) at gauge pressure (Pa)."""
        if isinstance(force, _NUM) and isinstance(pressure, _NUM):
            return self._scalar(lk.strain, self._strain_error, clamp, float(force), float(pressure))
        return self._batch(lk.strain_batch, self._strain_error, clamp, force, pressure)

    def _strain_error(self, F, P, inside):
        what = "strain(force, pressure)"
        self._check_finite(what, F, P)
        p0, p1 = self._p[0], self._p[2]
        n_bad, (f, p) = self._first_bad(inside, F, P)
        point = f"force {_fmt(f, 'N')} at pressure {_fmt(p, 'Pa')}"
        if not (p0 <= p <= p1):
            why = f"the table's pressure range is [{_fmt(p0)}, {_fmt(p1)}] Pa"
        else:
            a, b = (float(v) for v in self.force_range(p))
            a, b = max(a, self._fmin), min(b, self._fmax)
            why = (f"at that pressure it covers force [{_fmt(a)}, {_fmt(b)}] N (strain "
                   f"[{_fmt(self._e[0])}, {_fmt(self._e[2])}])")
        self._raise(what, n_bad, F.size, point, why)

    def dstrain(self, force, pressure, clamp: bool = False) -> tuple:
        """(d eps/dF in 1/N, d eps/dP in 1/Pa) of :meth:`strain` at the query (for Jacobians).

        The exact derivatives of the tabulated map (consistent with :meth:`strain`); with
        ``clamp`` those of the clamped map (a clamped coordinate contributes nothing)."""
        if isinstance(force, _NUM) and isinstance(pressure, _NUM):
            F, P = float(force), float(pressure)
            _, dF, dP, inside = lk.dstrain(self._LM, 0, self._B, F, P)
            if not inside and (not clamp or not (math.isfinite(F) and math.isfinite(P))):
                self._strain_error(np.array(F), np.array(P), inside=np.array(False))
            return dF, dP
        return self._batch(lk.dstrain_batch, self._strain_error, clamp, force, pressure, n_values=2).value

    # ---------------------------------------------------------------- forward F_A
    def force(self, strain, pressure, clamp: bool = False) -> Query:
        """F_A(eps, P) (N, push positive) from the table (cubic Hermite in eps and P)."""
        if isinstance(strain, _NUM) and isinstance(pressure, _NUM):
            return self._scalar(lk.force, self._force_error, clamp, float(strain), float(pressure))
        return self._batch(lk.force_batch, self._force_error, clamp, strain, pressure)

    def _force_error(self, E, P, inside):
        what = "force(strain, pressure)"
        self._check_finite(what, E, P)
        e0, e1 = self._e[0], self._e[2]
        p0, p1 = self._p[0], self._p[2]
        n_bad, (e, p) = self._first_bad(inside, E, P)
        self._raise(what, n_bad, E.size, f"strain {_fmt(e)} at pressure {_fmt(p, 'Pa')}",
                    f"it covers strain [{_fmt(e0)}, {_fmt(e1)}] and pressure [{_fmt(p0)}, {_fmt(p1)}] Pa")

    # ---------------------------------------------------------------- eq. 36
    def pressure(self, force, strain, clamp: bool = False) -> Query:
        """eq. 36 for one actuator: gauge pressure P (Pa) with F_A(strain, P) = force (N)."""
        if isinstance(force, _NUM) and isinstance(strain, _NUM):
            return self._scalar(lk.pressure, self._pressure_error, clamp, float(force), float(strain))
        return self._batch(lk.pressure_batch, self._pressure_error, clamp, force, strain)

    def _pressure_error(self, F, E, inside):
        what = "pressure(force, strain)"
        self._check_finite(what, F, E)
        e0, e1 = self._pe[0], self._pe[2]
        n_bad, (f, e) = self._first_bad(inside, F, E)
        a, b = np.empty(1), np.empty(1)
        lk.pressure_edges_batch(self._LM, 0, self._B, np.array([e]), a, b)
        point = f"force {_fmt(f, 'N')} at strain {_fmt(e)}"
        if not (e0 <= e <= e1):
            why = f"pressure is tabulated for strain [{_fmt(e0)}, {_fmt(e1)}]"
            if (e0, e1) != (self._e[0], self._e[2]):
                why += " (where the force increases with pressure; see lut.meta['notes'])"
        else:
            why = (f"at that strain pressures [{_fmt(self._p[0])}, {_fmt(self._p[2])}] Pa give "
                   f"force [{_fmt(a[0])}, {_fmt(b[0])}] N")
        self._raise(what, n_bad, F.size, point, why)

    # ---------------------------------------------------------------- eq. 25
    def _bend_error(self, what, xname, X, S, P, inside):
        self._check_finite(what, X, S, P)
        X, S, P = np.broadcast_arrays(X, S, P)
        e0, e1 = self._be[0], self._be[2]
        p0, p1 = self._bp[0], self._bp[2]
        s0, s1 = self._l0 * (1 + e0), self._l0 * (1 + e1)
        n_bad, (x, s, p) = self._first_bad(inside, X, S, P)
        point = f"{xname} {_fmt(x, 'N m' if xname == 'moment' else 'rad')} at backbone length {_fmt(s, 'm')} and pressure {_fmt(p, 'Pa')}"
        if not (s0 <= s <= s1 and p0 <= p <= p1):
            why = (f"it covers backbone length s in [{_fmt(s0)}, {_fmt(s1)}] m (strain "
                   f"[{_fmt(e0)}, {_fmt(e1)}]) and pressure [{_fmt(p0)}, {_fmt(p1)}] Pa")
        elif xname.startswith("bending angle"):
            why = (f"at that length it covers phi in [0, {_fmt(self._bw[2] * s / self._R)}] rad "
                   f"({_fmt(self._bw[2])} of phi_max = s/R)")
        else:
            top = np.empty(1)
            lk.bend_top_batch(self._LM, 0, self._B, np.array([s]), np.array([p]), top)
            why = f"at that length and pressure it covers moment [0, {_fmt(top[0])}] N m"
        self._raise(what, n_bad, S.size, point, why)

    def _phi_error(self, M, S, P, inside):
        self._bend_error("phi(moment, s, pressure)", "moment", M, S, P, inside)

    def _moment_error(self, A, S, P, inside):
        self._bend_error("moment(phi, s, pressure)", "bending angle", A, S, P, inside)

    def phi(self, moment, s, pressure=0.0, clamp: bool = False) -> Query:
        """eq. 25: bending angle phi (rad) carrying ``moment`` (N m) at backbone length s (m)."""
        if not self._bend:
            self._need_bend()
        if isinstance(moment, _NUM) and isinstance(s, _NUM) and isinstance(pressure, _NUM):
            return self._scalar(lk.phi, self._phi_error, clamp, float(moment), float(s), float(pressure))
        return self._batch(lk.phi_batch, self._phi_error, clamp, moment, s, pressure)

    def moment(self, phi, s, pressure=0.0, clamp: bool = False) -> Query:
        """F_B(phi, s) (N m) from the table: the moment at bending angle phi and backbone length s."""
        if not self._bend:
            self._need_bend()
        if isinstance(phi, _NUM) and isinstance(s, _NUM) and isinstance(pressure, _NUM):
            return self._scalar(lk.moment, self._moment_error, clamp, float(phi), float(s), float(pressure))
        return self._batch(lk.moment_batch, self._moment_error, clamp, phi, s, pressure)

    # ---------------------------------------------------------------- info
    def summary(self) -> str:
        """A few human-readable lines: provenance, ranges, notes."""
        m = self.meta
        lines = [
            f"OCM lookup table ({m.get('format')}) for design {self.design.name!r} "
            f"(digest {m['design_digest'][:12]}), model {m['model']!r} (inner {m['inner']!r}), "
            f"model version {m['model_version']}, ocm {m.get('ocm_version')}",
            f"  built {m.get('built_utc')} in {m.get('build_seconds', float('nan')):.1f} s",
            f"  axial: strain [{_fmt(self._e[0])}, {_fmt(self._e[2])}] ({self._fw.n[0]} nodes), pressure "
            f"[{_fmt(self._p[0] / 1e3)}, {_fmt(self._p[2] / 1e3)}] kPa ({self._fw.n[1]} nodes), "
            f"inverse {self._sinv.n[0]} force nodes",
            f"  pressure inverse: {'closed form (F affine in P)' if self._affine else 'table'} over strain "
            f"[{_fmt(self._pe[0])}, {_fmt(self._pe[2])}]",
        ]
        if self._bend:
            lines.append(
                f"  bending: strain0 [{_fmt(self._be[0])}, {_fmt(self._be[2])}] ({self._bm.n[0]}), phi in "
                f"[0, {_fmt(self._bw[2])}] s/R ({self._bm.n[1]}), pressure [{_fmt(self._bp[0] / 1e3)}, "
                f"{_fmt(self._bp[2] / 1e3)}] kPa ({self._bm.n[2]})"
            )
        else:
            lines.append("  bending: not tabulated")
        chk = m.get("selfcheck", {})
        if chk:
            lines.append("  self-check vs the model at random points: " + ", ".join(f"{k} = {v:.2g}" for k, v in chk.items()))
        for n in m.get("notes", []):
            lines.append(f"  note: {n}")
        return "\n".join(lines)

    # ---------------------------------------------------------------- storage
    def _arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for name, tab in self._t.items():
            out.update(tab.arrays(name))
        return out

    def save(self, path) -> None:
        """Write the LUT as .npz (arrays + JSON metadata with a checksum); atomic replace."""
        path = Path(path)
        arrays = self._arrays()
        meta = dict(self.meta)
        meta["checksum_sha256"] = _checksum(arrays)
        meta["arrays"] = sorted(arrays)
        buf = io.BytesIO()
        np.savez(buf, __meta__=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_bytes(buf.getvalue())
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
        self.meta = meta

    @classmethod
    def load(cls, path, design: Design | None = None) -> "ActuatorLUT":
        """Read a LUT file; refuse another design (if given), model version, format or a
        corrupt file with a :class:`DataError` saying what differs and how to rebuild."""
        path = Path(path)
        if not path.exists():
            raise DataError(f"{path}: LUT file not found; build one with `ocm lut build --out {path}`")
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
            raise DataError(
                f"{path}: not a readable LUT file ({type(exc).__name__}: {exc}): the file is truncated or corrupt "
                f"(or not a LUT); rebuild it with `ocm lut build --design DESIGN --out {path}`"
            ) from None
        if "__meta__" not in arrays:
            raise DataError(f"{path}: no LUT metadata in this .npz file (not an ocm LUT); {_REBUILD}")
        try:
            meta = json.loads(str(arrays.pop("__meta__")))
        except json.JSONDecodeError as exc:
            raise DataError(f"{path}: LUT metadata is not valid JSON ({exc}); {_REBUILD}") from None
        if meta.get("format") != FORMAT:
            raise DataError(f"{path}: LUT format {meta.get('format')!r}, this ocm reads {FORMAT!r}; {_REBUILD}")
        if str(meta.get("model_version")) != ocm.MODEL_VERSION:
            raise DataError(
                f"{path}: LUT built with model version {meta.get('model_version')!r}, this ocm has model version "
                f"{ocm.MODEL_VERSION!r} (the model's numbers changed); {_REBUILD}"
            )
        missing = sorted(set(meta.get("arrays", [])) - set(arrays))
        if missing:
            raise DataError(f"{path}: LUT arrays missing: {missing[:5]}; {_REBUILD}")
        if _checksum(arrays) != meta.get("checksum_sha256"):
            raise DataError(f"{path}: LUT checksum mismatch (the arrays were modified or damaged); {_REBUILD}")
        try:
            stored = make_design(meta["design"])
        except (KeyError, DesignError) as exc:
            raise DataError(f"{path}: LUT design parameters unreadable ({exc}); {_REBUILD}") from None
        if stored.digest != meta.get("design_digest"):
            raise DataError(f"{path}: LUT design digest does not match its parameters; {_REBUILD}")
        if design is not None and design.digest != stored.digest:
            a, b = stored.model_dump(), design.model_dump()
            diff = ", ".join(f"{k}: LUT {a.get(k)!r} vs requested {b.get(k)!r}" for k in sorted(set(a) | set(b))
                             if a.get(k) != b.get(k))
            raise DataError(
                f"{path}: LUT was built for design {stored.name!r} (digest {stored.digest[:12]}), not for the "
                f"requested design {design.name!r} (digest {design.digest[:12]}); differences: {diff}. "
                f"Rebuild it with `ocm lut build --design YOUR_DESIGN.toml --out {path}`"
            )
        names = sorted({k.split("__")[0] for k in arrays})
        tables = {n: _Table.from_arrays(n, arrays) for n in names}
        for need in ("axial_force", "strain_inverse", "strain_edge_lo", "strain_edge_hi", "pressure_edge_lo"):
            if need not in tables:
                raise DataError(f"{path}: LUT lacks table {need!r}; {_REBUILD}")
        return cls(stored, meta, tables)


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


# =====================================================================================
# building
# =====================================================================================
def _evaluate(fn, n_points: int, chunk: int, bar) -> dict[str, np.ndarray]:
    """Call ``fn(slice) -> dict of arrays`` over index chunks; a chunk that raises
    ConvergenceError is split in halves until the failing points are isolated (NaN)."""
    out: dict[str, np.ndarray] = {}

    def run(a, b):
        try:
            res = fn(slice(a, b))
        except ConvergenceError:
            if b - a == 1:
                for k in out:
                    out[k][a] = np.nan
                return
            m = (a + b) // 2
            run(a, m)
            run(m, b)
            return
        for k, v in res.items():
            if k not in out:
                out[k] = np.full(n_points, np.nan)
            out[k][a:b] = v

    for a in range(0, n_points, chunk):
        b = min(a + chunk, n_points)
        if not out:  # make sure the keys exist even if the first point fails
            try:
                res = fn(slice(a, a + 1))
                for k, v in res.items():
                    out[k] = np.full(n_points, np.nan)
            except ConvergenceError:
                pass
        run(a, b)
        if bar is not None:
            bar.update(b - a)
    if not out:
        raise ConvergenceError("the model converged at none of the LUT grid points; choose another grid")
    return out


def _axial_forward(design, inner, model, model_options, eps, P, bar, notes):
    """Forward axial data on the (eps, P) grid: {F, Fe, FP} arrays (n_e, n_P), NaN where
    the model did not converge. Exact derivatives from the layer model; None for stack."""
    E, PP = np.meshgrid(eps, P, indexing="ij")
    if model == "layer":
        from ocm.actuator import Actuator

        act = Actuator(design, inner=inner)
        Ef, Pf = E.ravel(), PP.ravel()

        def fn(sl):
            st = act.axial(Ef[sl], Pf[sl])
            return {"F": st.force, "Fe": st.dforce_dl * design.l0_m, "FP": st.area}

        chunk = 2048 if inner == "relaxed" else 8192
        res = _evaluate(fn, Ef.size, chunk, bar)
        return {k: v.reshape(E.shape) for k, v in res.items()}
    try:
        from ocm.stack import stack_axial_force
    except ImportError as exc:
        if isinstance(exc, ModuleNotFoundError) and not (exc.name or "").startswith("ocm.stack"):
            raise
        raise DesignError(
            "model 'stack' needs the N-layer stack solver (ocm.stack.stack_axial_force), which is not "
            f"available in this installation yet ({exc}); build with --model layer"
        ) from None
    F = np.full(E.shape, np.nan)
    opts = dict(model_options or {})
    for j, p in enumerate(P):
        # each branch is a continuation from the rest length: on failure keep the part
        # nearer to the rest state (drop the outer quarter and retry)
        for branch in (np.flatnonzero(eps >= 0), np.flatnonzero(eps < 0)[::-1]):
            branch = branch[np.argsort(np.abs(eps[branch]))]
            keep = branch
            while keep.size:
                try:
                    F[keep, j] = np.asarray(stack_axial_force(design, eps[keep], [float(p)], **opts), float)[0]
                    break
                except ConvergenceError:
                    keep = keep[: (3 * keep.size) // 4]
        if bar is not None:
            bar.update(eps.size)
    notes.append("stack model: derivatives of the force from cubic splines through the tabulated values; "
                 "the bending tables use the layer model")
    return {"F": F}


def _restrict_valid(ok_nodes: np.ndarray, rest_u: float) -> tuple[int, int]:
    """Node range of the run of fully valid nodes (along axis 0) nearest the rest state."""
    good_cells = ok_nodes[:-1] & ok_nodes[1:]
    return _branch(good_cells, rest_u)


def _best_rectangle(cell_ok: np.ndarray, rest: tuple[float, float]) -> tuple[int, int, int, int]:
    """Node ranges (i0, i1, j0, j1) of the largest rectangle of good cells (2-D mask over
    strain cells x pressure cells) that contains the rest state (grid units); if none
    does, the largest one nearest to it."""
    nce, ncp = cell_ok.shape
    best, best_key = None, None
    for j0 in range(ncp):
        cols = np.ones(nce, dtype=bool)
        for j1 in range(j0, ncp):
            cols &= cell_ok[:, j1]
            if not cols.any():
                break
            runs, start = [], None
            for i, g in enumerate(cols):
                if g and start is None:
                    start = i
                if not g and start is not None:
                    runs.append((start, i))
                    start = None
            if start is not None:
                runs.append((start, nce))
            for a, b in runs:  # nodes a..b
                de = 0.0 if a <= rest[0] <= b else min(abs(rest[0] - a), abs(rest[0] - b))
                dp = 0.0 if j0 <= rest[1] <= j1 + 1 else min(abs(rest[1] - j0), abs(rest[1] - j1 - 1))
                area = (b - a) / nce * (j1 + 1 - j0) / ncp
                key = (de + dp, -area)
                if best_key is None or key < best_key:
                    best, best_key = (a, b, j0, j1 + 1), key
    if best is None:
        raise RangeError("the forward map is monotone in no cell of the requested grid; choose another range")
    return best


def _monotone_cells2(tab: _Table, samples: int = 9) -> np.ndarray:
    """(strain cells, pressure cells): dF/deps < 0 at ``samples`` x 3 points per cell."""
    ue = (np.arange(tab.cells[0])[:, None] + np.linspace(0, 1, samples)[None, :]).ravel()
    up = (np.arange(tab.cells[1])[:, None] + np.array([0.0, 0.5, 1.0])[None, :]).ravel()
    E, PP = np.meshgrid(ue, up, indexing="ij")
    der = tab.eval_u([E, PP], (1, 0)).reshape(tab.cells[0], samples, tab.cells[1], 3)
    return np.all(der < 0, axis=(1, 3))


def _axial_table(raw: dict, eps: np.ndarray, P: np.ndarray, notes: list[str]) -> _Table:
    """The forward axial table on the largest rectangle of the grid where the model
    converged and the force decreases with strain, containing the rest state."""
    step_e, step_p = eps[1] - eps[0], P[1] - P[0]
    finite = np.isfinite(raw["F"])
    for k in ("Fe", "FP"):
        if k in raw:
            finite &= np.isfinite(raw[k])
    node_ok = finite.copy()
    if "Fe" in raw:
        node_ok &= np.where(finite, raw["Fe"], 0.0) < 0
    else:  # values only: decreasing between neighbours
        dec = np.zeros_like(node_ok)
        dec[:-1] |= raw["F"][1:] < raw["F"][:-1]
        node_ok &= np.concatenate([dec[:1], dec[:-1]]) | dec
    cell_ok = node_ok[:-1, :-1] & node_ok[1:, :-1] & node_ok[:-1, 1:] & node_ok[1:, 1:]
    rest = ((0.0 - eps[0]) / step_e, (min(max(0.0, P[0]), P[-1]) - P[0]) / step_p)
    why = []
    if not finite.all():
        bad = np.argwhere(~finite)
        why.append(f"the model does not converge at {len(bad)} grid point(s), e.g. strain {_fmt(eps[bad[0][0]])} "
                   f"at {_fmt(P[bad[0][1]])} Pa")
    nm = finite & ~node_ok
    if nm.any():
        bad = np.argwhere(nm)
        pr = P[np.unique(bad[:, 1])]
        why.append(f"the force is not decreasing in strain (dF/deps >= 0) at strain {_fmt(eps[bad[:, 0].min()])}.."
                   f"{_fmt(eps[bad[:, 0].max()])} for pressure(s) {_fmt(pr.min())}..{_fmt(pr.max())} Pa")
    for _ in range(4):
        i0, i1, j0, j1 = _best_rectangle(cell_ok, rest)
        vals = {k: v[i0 : i1 + 1, j0 : j1 + 1] for k, v in raw.items()}
        exact = {0: vals["Fe"], 1: vals["FP"]} if "Fe" in vals else {}
        fw = _Table([eps[i0], P[j0]], [step_e, step_p], vals["F"].shape, _complete(vals["F"], [step_e, step_p], exact))
        mono = _monotone_cells2(fw)
        if mono.all():
            break
        bad = np.argwhere(~mono)
        why.append(f"the interpolated force is not monotone in strain in {len(bad)} cell(s) near strain "
                   f"{_fmt(fw.nodes(0)[bad[0][0]])}")
        cell_ok[i0:i1, j0:j1] &= mono
    else:
        raise RangeError("could not find a monotone table region; choose another grid")
    if (i0, i1, j0, j1) != (0, eps.size - 1, 0, P.size - 1):
        msg = ("axial: " + "; ".join(why) + f". The table keeps strain [{_fmt(eps[i0])}, {_fmt(eps[i1])}] and "
               f"pressure [{_fmt(P[j0])}, {_fmt(P[j1])}] Pa: the largest such region continuous with the rest "
               f"state (strain 0, pressure {_fmt(min(max(0.0, P[0]), P[-1]))} Pa)")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
    return fw


def build_lut(
    design: Design,
    grid: LUTGrid | None = None,
    model: str = "layer",
    progress: bool = True,
    inner: str = "relaxed",
    model_options: dict | None = None,
    selfcheck: int = 64,
) -> ActuatorLUT:
    """Tabulate the forward maps of ``design`` and pre-invert them (see module doc).

    ``model``: "layer" (the per-layer model, :class:`ocm.actuator.Actuator`) or "stack"
    (``ocm.stack.stack_axial_force``; the bending tables always use the layer model).
    ``inner``: "relaxed" or "prescribed" inner nodes (layer model). Non-monotone or
    non-converged regions are reported as :class:`MonotonicityWarning` and in
    ``meta['notes']``; the tables keep the branch continuous with the rest state.
    ``selfcheck`` random points compare the tables with the model (``meta['selfcheck']``).
    """
    from tqdm import tqdm

    if model not in MODELS:
        raise DesignError(f"LUT model {model!r}: must be one of {MODELS}")
    if inner not in ("relaxed", "prescribed"):
        raise DesignError(f"inner = {inner!r}: must be 'relaxed' or 'prescribed'")
    grid = grid or LUTGrid()
    rng_ = grid.resolve(design, inner)
    t_start = time.perf_counter()
    notes: list[str] = []
    e_lo, e_hi = rng_["strain"]
    eps = np.linspace(e_lo, e_hi, grid.n_strain)
    P = _pressure_nodes(grid.pressure_min_Pa, grid.pressure_max_Pa, grid.pressure_step_Pa)
    n_axial = eps.size * P.size
    n_bend = 0
    if grid.bending:
        bP = _pressure_nodes(grid.pressure_min_Pa, grid.pressure_max_Pa, grid.bend_pressure_step_Pa)
        n_bend = grid.n_bend_strain * grid.n_bend_angle * bP.size
    bar = tqdm(total=n_axial + n_bend, desc="ocm LUT", unit="pt", disable=not progress, leave=False)
    try:
        # ---------------------------------------------------------- axial forward
        bar.set_description("ocm LUT axial")
        raw = _axial_forward(design, inner, model, model_options, eps, P, bar, notes)
        step_e, step_p = eps[1] - eps[0], P[1] - P[0]
        fw = _axial_table(raw, eps, P, notes)
        tables: dict[str, _Table] = {"axial_force": fw}
        sinv, ea, eb = _invert(fw, 0, grid.n_force)
        tables.update(strain_inverse=sinv, strain_edge_lo=ea, strain_edge_hi=eb)
        # ---------------------------------------------------------- pressure inverse
        affine = model == "layer" and inner == "prescribed"
        if affine:
            d = fw.data
            tables["pressure_edge_lo"] = _Table([fw.lo[0]], [fw.step[0]], [fw.n[0]], {"0": d["00"][:, 0], "1": d["10"][:, 0]})
            tables["pressure_slope"] = _Table([fw.lo[0]], [fw.step[0]], [fw.n[0]], {"0": d["01"][:, 0], "1": d["11"][:, 0]})
            slope_ok = np.all(d["01"] > 0, axis=1)
            slope_ok = slope_ok[:-1] & slope_ok[1:]
            if not np.all(slope_ok):
                k0, k1 = _branch(slope_ok, (0.0 - fw.lo[0]) / step_e)
                msg = (f"pressure inverse: dF/dP = dV/dl <= 0 at strains {_fmt(fw.nodes(0)[np.flatnonzero(~slope_ok)[0]])}.."
                       f"; pressure is tabulated for strain [{_fmt(fw.nodes(0)[k0])}, {_fmt(fw.nodes(0)[k1])}]")
                notes.append(msg)
                warnings.warn(msg, MonotonicityWarning, stacklevel=2)
                for name in ("pressure_edge_lo", "pressure_slope"):
                    tables[name] = tables[name].sub(0, k0, k1)
        else:
            gp = _monotone_in_p(fw)  # F increasing in P, per strain cell
            if not np.all(gp):
                k0, k1 = _branch(gp, (0.0 - fw.lo[0]) / step_e)
                msg = (f"pressure inverse: the force does not increase with pressure at some strain in "
                       f"[{_fmt(fw.nodes(0)[np.flatnonzero(~gp)[0]])}, {_fmt(fw.nodes(0)[np.flatnonzero(~gp)[-1] + 1])}]; "
                       f"pressure is tabulated for strain [{_fmt(fw.nodes(0)[k0])}, {_fmt(fw.nodes(0)[k1])}]")
                notes.append(msg)
                warnings.warn(msg, MonotonicityWarning, stacklevel=2)
                fp = fw.sub(0, k0, k1)
            else:
                fp = fw
            pinv, pa, pb = _invert(fp, 1, grid.n_force)
            tables.update(pressure_inverse=pinv, pressure_edge_lo=pa, pressure_edge_hi=pb)
        # ---------------------------------------------------------- bending
        if grid.bending:
            bar.set_description("ocm LUT bending")
            tables.update(_bending_tables(design, inner, grid, rng_["bend_strain"], bP, bar, notes))
    finally:
        bar.close()
    meta = {
        "format": FORMAT,
        "design": design.model_dump(),
        "design_digest": design.digest,
        "model_version": ocm.MODEL_VERSION,
        "ocm_version": ocm.__version__,
        "model": model,
        "model_options": model_options or {},
        "inner": inner,
        "bending_model": "layer" if grid.bending else None,
        "grid": grid.model_dump(),
        "force_limits_N": [grid.force_min_N, grid.force_max_N],
        "built_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "notes": notes,
        "units": _UNITS,
    }
    lut = ActuatorLUT(design, meta, tables)
    if selfcheck and model == "layer":
        chk = _selfcheck(lut, inner, selfcheck)
        lut.meta["selfcheck"] = chk
        over = {k: v for k, v in chk.items() if v > TOLERANCES[k]}
        if over:
            msg = ("self-check: table error above tolerance (" + ", ".join(
                f"{k} = {v:.2g} > {TOLERANCES[k]:g}" for k, v in over.items()) + "), usually near a fold or "
                "singularity of the model (see notes) or on a coarse grid: refine the grid or narrow its range")
            lut.meta["notes"].append(msg)
            warnings.warn(msg, AccuracyWarning, stacklevel=2)
    lut.meta["build_seconds"] = round(time.perf_counter() - t_start, 3)
    return lut


def _monotone_in_p(fw: _Table) -> np.ndarray:
    """Per strain cell: dF/dP > 0 at the cell's nodes and midpoint for every pressure sampled."""
    ue = np.arange(0, fw.n[0] - 0.5, 0.5)
    up = (np.arange(fw.cells[1])[:, None] + np.linspace(0, 1, 9)[None, :]).ravel()
    E, PP = np.meshgrid(ue, up, indexing="ij")
    der = fw.eval_u([E, PP], (0, 1))
    okrow = np.all(der > 0, axis=1)  # per half-node along strain
    return okrow[0:-1:2] & okrow[1::2] & okrow[2::2]


#: Units of the stored tables: value, then one per axis ("" = dimensionless).
_UNITS = {
    "axial_force": {"value": "force_N", "axes": ["strain", "pressure_Pa"]},
    "strain_inverse": {"value": "strain", "axes": ["u (normalised force, 0 at strain_min, 1 at strain_max)", "pressure_Pa"]},
    "strain_edge_lo": {"value": "force_N at strain_min", "axes": ["pressure_Pa"]},
    "strain_edge_hi": {"value": "force_N at strain_max", "axes": ["pressure_Pa"]},
    "pressure_inverse": {"value": "pressure_Pa", "axes": ["strain", "v (normalised force, 0 at pressure_min, 1 at pressure_max)"]},
    "pressure_edge_lo": {"value": "force_N at pressure_min", "axes": ["strain"]},
    "pressure_edge_hi": {"value": "force_N at pressure_max", "axes": ["strain"]},
    "pressure_slope": {"value": "dforce_dpressure_m2", "axes": ["strain"]},
    "bend_moment": {"value": "moment_Nm", "axes": ["strain0 (s/l0 - 1)", "w = phi R / s", "pressure_Pa"]},
    "bend_inverse": {"value": "w = phi R / s", "axes": ["strain0", "mu (moment / moment at w_max)", "pressure_Pa"]},
    "bend_edge_hi": {"value": "moment_Nm at w_max", "axes": ["strain0", "pressure_Pa"]},
    "_arrays": "<table>__grid: rows lo, step, n per axis; <table>__dXYZ: nodal derivative of order X, Y, Z "
               "along the axes (value unit / axis unit^order)",
}


def _bending_tables(design, inner, grid, erange, bP, bar, notes) -> dict[str, _Table]:
    from ocm.actuator import Actuator

    act = Actuator(design, inner=inner)
    e0 = np.linspace(erange[0], erange[1], grid.n_bend_strain)
    w = np.linspace(0.0, grid.bend_angle_fraction_max, grid.n_bend_angle)
    E, W, PP = np.meshgrid(e0, w, bP, indexing="ij")
    Ef, Wf, Pf = E.ravel(), W.ravel(), PP.ravel()
    R = design.ring_radius

    def fn(sl):
        s = design.l0_m * (1.0 + Ef[sl])
        st = act.bend(Ef[sl], Wf[sl] * s / R, Pf[sl])
        return {"M": st.moment, "Mw": st.dmoment_dphi * s / R}

    res = _evaluate(fn, Ef.size, 1024 if inner == "relaxed" else 2048, bar)
    M, Mw = res["M"].reshape(E.shape), res["Mw"].reshape(E.shape)
    M[:, 0, :] = 0.0  # phi = 0: no moment by symmetry (the model gives ~1e-17)
    steps = [e0[1] - e0[0], w[1] - w[0], bP[1] - bP[0]]
    rest_u = (0.0 - e0[0]) / steps[0]
    ok = np.all(np.isfinite(M) & np.isfinite(Mw), axis=(1, 2))
    i0, i1 = _restrict_valid(ok, rest_u)
    if (i0, i1) != (0, e0.size - 1):
        msg = (f"bending: the model does not converge at some initial strains; the bending table keeps "
               f"strain0 [{_fmt(e0[i0])}, {_fmt(e0[i1])}]")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
    M, Mw = M[i0 : i1 + 1], Mw[i0 : i1 + 1]
    okw = np.all(Mw[:, 1:, :] > 0, axis=(0, 2))  # dM/dphi > 0 at every node with phi > 0
    if not np.all(okw):
        j1 = int(np.flatnonzero(~okw)[0])  # last good node index along w is j1 (node j1+1 bad)
        msg = (f"bending: the moment stops increasing with phi at w = phi R/s = {_fmt(w[j1 + 1])}; the table keeps "
               f"w <= {_fmt(w[j1])}")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
        M, Mw = M[:, : j1 + 1], Mw[:, : j1 + 1]
    bm = _Table([e0[i0], 0.0, bP[0]], steps, M.shape, _complete(M, steps, {1: Mw}))
    good = _monotone_cells(bm, 1, 1.0)
    if not np.all(good):
        j0, j1 = _branch(good, 0.0)
        msg = (f"bending: the tabulated moment is not monotone in phi beyond w = {_fmt(bm.nodes(1)[j1])}; "
               f"the table keeps w <= {_fmt(bm.nodes(1)[j1])}")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
        bm = bm.sub(1, 0, j1)
    binv, _, top = _invert(bm, 1, grid.n_bend_moment)
    return {"bend_moment": bm, "bend_inverse": binv, "bend_edge_hi": top}


def _selfcheck(lut: ActuatorLUT, inner: str, n: int) -> dict[str, float]:
    """Largest table-vs-model differences at ``n`` random points (seeded)."""
    from ocm.actuator import Actuator

    act = Actuator(lut.design, inner=inner)
    rng = np.random.default_rng(12345)
    e = rng.uniform(*lut.strain_range, n)
    p = rng.uniform(*lut.pressure_range, n)
    st = act.axial(e, p)
    out = {"force_err_N": float(np.max(np.abs(lut.force(e, p).value - st.force)))}
    eq = lut.strain(st.force, p).value
    out["strain_err"] = float(np.max(np.abs(eq - e)))
    if lut._bend:
        e0 = rng.uniform(lut._be[0], lut._be[2], n)
        s = lut.design.l0_m * (1 + e0)
        w = rng.uniform(0, lut._bw[2], n)
        pb = rng.uniform(lut._bp[0], lut._bp[2], n)
        phi = w * s / lut.design.ring_radius
        M = act.bend(e0, phi, pb).moment
        out["moment_err_Nm"] = float(np.max(np.abs(lut.moment(phi, s, pb).value - M)))
        out["phi_err_rad"] = float(np.max(np.abs(lut.phi(M, s, pb).value - phi)))
    return out


# =====================================================================================
# default tables, cached
# =====================================================================================
_MEMO: dict[tuple, ActuatorLUT] = {}


def cache_dir() -> Path:
    """Directory of cached default LUTs: $OCM_CACHE or ~/.cache/ocm."""
    env = os.environ.get("OCM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "ocm"


def default_lut(design: Design | None = None, inner: str = "relaxed", progress: bool = True) -> ActuatorLUT:
    """The default-grid LUT of ``design`` (default: the paper design), built once per
    process and cached on disk (keyed by design digest, model version, inner mode and
    default grid); a cached file that fails validation is rebuilt."""
    if design is None:
        from ocm.design import PAPER

        design = PAPER
    grid = LUTGrid()
    gkey = hashlib.sha256(json.dumps(grid.model_dump(), sort_keys=True).encode()).hexdigest()[:8]
    key = (design.digest, ocm.MODEL_VERSION, inner, gkey)
    if key in _MEMO:
        return _MEMO[key]
    path = cache_dir() / f"lut-{design.digest[:16]}-m{ocm.MODEL_VERSION}-{inner}-g{gkey}.npz"
    lut = None
    if path.exists():
        try:
            lut = ActuatorLUT.load(path, design)
            if lut.meta.get("inner") != inner or lut.meta.get("model") != "layer":
                lut = None
        except DataError as exc:
            warnings.warn(f"cached LUT {path} rejected ({exc}); rebuilding", stacklevel=2)
            lut = None
    if lut is None:
        lut = build_lut(design, grid, progress=progress, inner=inner)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            lut.save(path)
        except OSError as exc:
            warnings.warn(f"could not cache the LUT in {path}: {exc}", stacklevel=2)
    _MEMO[key] = lut
    return lut
