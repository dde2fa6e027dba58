"""Building lookup tables: tabulate the forward model on uniform grids, keep the monotone branch
continuous with the rest state, pre-invert (paper eqs. 24, 25, 36; docs/model.md section 6)."""

from __future__ import annotations

import datetime
import time
import warnings
from itertools import product

import numpy as np

import ocm
from ocm.design import Design
from ocm.errors import ConvergenceError, DesignError, RangeError
from ocm.lut.grid import LUTGrid
from ocm.lut.io import FORMAT
from ocm.lut.query import ActuatorLUT
from ocm.lut.table import HermiteTable, fmt, hermite_data, index_key, pressure_nodes

#: Forward models a table can be built from.
MODELS = ("layer", "stack")


class MonotonicityWarning(UserWarning):
    """The forward map is not monotone (or the model does not converge) somewhere in the
    requested grid; the table was restricted to the branch continuous with the rest state."""


class AccuracyWarning(UserWarning):
    """The build self-check found table errors above the documented tolerances."""


#: Self-check tolerances (table vs model at random points); see docs/model.md section 6.
TOLERANCES = {"force_err_N": 1e-4, "strain_err": 1e-4, "moment_err_Nm": 1e-5, "phi_err_rad": 1e-4}



def _runs(good_cells: np.ndarray) -> list[tuple[int, int]]:
    """Runs of consecutive good cells along a 1-D mask, as node spans (a, b): cells a..b-1 good."""
    g = np.concatenate([[False], np.asarray(good_cells, bool), [False]])
    edges = np.flatnonzero(g[1:] != g[:-1])
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def _gap(a: float, b: float, x: float) -> float:
    """Distance of x from the interval [a, b] (0 inside)."""
    return 0.0 if a <= x <= b else min(abs(x - a), abs(x - b))


def _branch(good_cells: np.ndarray, rest_u: float) -> tuple[int, int]:
    """Node range (i0, i1) of the run of good cells that contains (or is nearest to)
    the rest state at grid coordinate ``rest_u``; the longest among equally near runs."""
    runs = _runs(good_cells)
    if not runs:
        raise RangeError("no cell of the table is monotone with converged nodes; choose another grid range")
    return min(runs, key=lambda r: (_gap(r[0], r[1], rest_u), r[0] - r[1]))


def _monotone(tab: HermiteTable, axis: int, sign: float, keep: tuple[int, ...], samples: int = 9) -> np.ndarray:
    """Per cell of the axes in ``keep`` (a boolean array over those cells): is
    sign * d tab / d axis > 0 at every sample in it?

    Sampled at ``samples`` points per cell along ``axis`` (the derivative is a quadratic in
    each cell along it; 9 samples bound its minimum closely) and at the nodes and cell
    midpoints of the other axes; a cell of ``keep`` is good when all samples of the cells of
    the other axes beside it are."""
    grids = []
    for k in range(tab.d):
        if k == axis:
            grids.append((np.arange(tab.cells[k])[:, None] + np.linspace(0, 1, samples)[None, :]).ravel())
        else:
            grids.append(np.arange(2 * tab.cells[k] + 1) / 2.0)
    order = tuple(int(k == axis) for k in range(tab.d))
    ok = sign * tab.eval_u(np.meshgrid(*grids, indexing="ij"), order) > 0
    for k in range(tab.d):  # samples -> cells, axis by axis
        if k == axis:
            shape = ok.shape[:k] + (tab.cells[k], samples) + ok.shape[k + 1 :]
            ok = ok.reshape(shape).all(axis=k + 1)
        else:
            ok = np.moveaxis(ok, k, 0)
            ok = np.moveaxis(ok[0:-1:2] & ok[1::2] & ok[2::2], 0, k)
    drop = tuple(k for k in range(tab.d) if k not in keep)
    return ok.all(axis=drop) if drop else ok


def _solve_column(tab: HermiteTable, axis: int, fixed: tuple, target: np.ndarray) -> np.ndarray:
    """Solve tab(x, fixed) = target for x along ``axis`` (monotone), other axes at the
    node indices ``fixed`` (tuple with None at ``axis``); vectorised over ``target``."""
    sl = tuple(slice(None) if k == axis else fixed[k] for k in range(tab.d))
    f = tab.data[index_key((0,) * tab.d)][sl]
    df = tab.data[index_key(tuple(int(k == axis) for k in range(tab.d)))][sl]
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


def _invert(fwd: HermiteTable, axis: int, n_u: int) -> tuple[HermiteTable, HermiteTable, HermiteTable]:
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
            data[index_key(m)] = fwd.data[index_key(tuple(full))][sl]
        return HermiteTable([fwd.lo[k] for k in others], [fwd.step[k] for k in others], [fwd.n[k] for k in others],
                            data)

    e0, e1 = face(0), face(fwd.n[axis] - 1)
    u = np.linspace(0.0, 1.0, n_u)
    shape = list(fwd.n)
    shape[axis] = n_u
    X = np.empty(shape)
    ranges = [range(fwd.n[k]) for k in others]
    v0 = e0.data[index_key((0,) * (d - 1))]
    v1 = e1.data[index_key((0,) * (d - 1))]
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
        g0 = np.expand_dims(e0.data[index_key(m_face)], axis)
        g1 = np.expand_dims(e1.data[index_key(m_face)], axis)
        f_k = fwd.at(*coords, order=tuple(int(i == k) for i in range(d)))
        exact[k] = (g0 + uu * (g1 - g0) - f_k) / f_x
    steps = list(fwd.step)
    steps[axis] = 1.0 / (n_u - 1)
    data = hermite_data(X, steps, exact)
    lo = list(fwd.lo)
    lo[axis] = 0.0
    return HermiteTable(lo, steps, shape, data), e0, e1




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
                for k in res:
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
    from ocm.stack import stack_axial_force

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
            for a, b in _runs(cols):  # nodes a..b
                de, dp = _gap(a, b, rest[0]), _gap(j0, j1 + 1, rest[1])
                area = (b - a) / nce * (j1 + 1 - j0) / ncp
                key = (de + dp, -area)
                if best_key is None or key < best_key:
                    best, best_key = (a, b, j0, j1 + 1), key
    if best is None:
        raise RangeError("the forward map is monotone in no cell of the requested grid; choose another range")
    return best


def _axial_table(raw: dict, eps: np.ndarray, P: np.ndarray, notes: list[str]) -> HermiteTable:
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
        why.append(f"the model does not converge at {len(bad)} grid point(s), e.g. strain {fmt(eps[bad[0][0]])} "
                   f"at {fmt(P[bad[0][1]])} Pa")
    nm = finite & ~node_ok
    if nm.any():
        bad = np.argwhere(nm)
        pr = P[np.unique(bad[:, 1])]
        why.append(f"the force is not decreasing in strain (dF/deps >= 0) at strain {fmt(eps[bad[:, 0].min()])}.."
                   f"{fmt(eps[bad[:, 0].max()])} for pressure(s) {fmt(pr.min())}..{fmt(pr.max())} Pa")
    for _ in range(4):
        i0, i1, j0, j1 = _best_rectangle(cell_ok, rest)
        vals = {k: v[i0 : i1 + 1, j0 : j1 + 1] for k, v in raw.items()}
        exact = {0: vals["Fe"], 1: vals["FP"]} if "Fe" in vals else {}
        fw = HermiteTable([eps[i0], P[j0]], [step_e, step_p], vals["F"].shape,
                          hermite_data(vals["F"], [step_e, step_p], exact))
        mono = _monotone(fw, 0, -1.0, (0, 1))  # dF/deps < 0
        if mono.all():
            break
        bad = np.argwhere(~mono)
        why.append(f"the interpolated force is not monotone in strain in {len(bad)} cell(s) near strain "
                   f"{fmt(fw.nodes(0)[bad[0][0]])}")
        cell_ok[i0:i1, j0:j1] &= mono
    else:
        raise RangeError("could not find a monotone table region; choose another grid")
    if (i0, i1, j0, j1) != (0, eps.size - 1, 0, P.size - 1):
        msg = ("axial: " + "; ".join(why) + f". The table keeps strain [{fmt(eps[i0])}, {fmt(eps[i1])}] and "
               f"pressure [{fmt(P[j0])}, {fmt(P[j1])}] Pa: the largest such region continuous with the rest "
               f"state (strain 0, pressure {fmt(min(max(0.0, P[0]), P[-1]))} Pa)")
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
    P = pressure_nodes(grid.pressure_min_Pa, grid.pressure_max_Pa, grid.pressure_step_Pa)
    n_axial = eps.size * P.size
    n_bend = 0
    if grid.bending:
        bP = pressure_nodes(grid.pressure_min_Pa, grid.pressure_max_Pa, grid.bend_pressure_step_Pa)
        n_bend = grid.n_bend_strain * grid.n_bend_angle * bP.size
    bar = tqdm(total=n_axial + n_bend, desc="ocm LUT", unit="pt", disable=not progress, leave=False)
    try:
        # ---------------------------------------------------------- axial forward
        bar.set_description("ocm LUT axial")
        raw = _axial_forward(design, inner, model, model_options, eps, P, bar, notes)
        step_e = eps[1] - eps[0]
        fw = _axial_table(raw, eps, P, notes)
        tables: dict[str, HermiteTable] = {"axial_force": fw}
        sinv, ea, eb = _invert(fw, 0, grid.n_force)
        tables.update(strain_inverse=sinv, strain_edge_lo=ea, strain_edge_hi=eb)
        # ---------------------------------------------------------- pressure inverse
        affine = model == "layer" and inner == "prescribed"
        if affine:
            d, axis0 = fw.data, ([fw.lo[0]], [fw.step[0]], [fw.n[0]])
            tables["pressure_edge_lo"] = HermiteTable(*axis0, {"0": d["00"][:, 0], "1": d["10"][:, 0]})
            tables["pressure_slope"] = HermiteTable(*axis0, {"0": d["01"][:, 0], "1": d["11"][:, 0]})
            slope_ok = np.all(d["01"] > 0, axis=1)
            slope_ok = slope_ok[:-1] & slope_ok[1:]
            if not np.all(slope_ok):
                k0, k1 = _branch(slope_ok, (0.0 - fw.lo[0]) / step_e)
                first = fmt(fw.nodes(0)[np.flatnonzero(~slope_ok)[0]])
                msg = (f"pressure inverse: dF/dP = dV/dl <= 0 at strains {first}.."
                       f"; pressure is tabulated for strain [{fmt(fw.nodes(0)[k0])}, {fmt(fw.nodes(0)[k1])}]")
                notes.append(msg)
                warnings.warn(msg, MonotonicityWarning, stacklevel=2)
                for name in ("pressure_edge_lo", "pressure_slope"):
                    tables[name] = tables[name].sub(0, k0, k1)
        else:
            gp = _monotone(fw, 1, 1.0, (0,))  # F increasing in P, per strain cell
            if not np.all(gp):
                k0, k1 = _branch(gp, (0.0 - fw.lo[0]) / step_e)
                bad = np.flatnonzero(~gp)
                msg = (f"pressure inverse: the force does not increase with pressure at some strain in "
                       f"[{fmt(fw.nodes(0)[bad[0]])}, {fmt(fw.nodes(0)[bad[-1] + 1])}]; "
                       f"pressure is tabulated for strain [{fmt(fw.nodes(0)[k0])}, {fmt(fw.nodes(0)[k1])}]")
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


#: Units of the stored tables: value, then one per axis ("" = dimensionless).
_UNITS = {
    "axial_force": {"value": "force_N", "axes": ["strain", "pressure_Pa"]},
    "strain_inverse": {"value": "strain",
                       "axes": ["u (normalised force, 0 at strain_min, 1 at strain_max)", "pressure_Pa"]},
    "strain_edge_lo": {"value": "force_N at strain_min", "axes": ["pressure_Pa"]},
    "strain_edge_hi": {"value": "force_N at strain_max", "axes": ["pressure_Pa"]},
    "pressure_inverse": {"value": "pressure_Pa",
                         "axes": ["strain", "v (normalised force, 0 at pressure_min, 1 at pressure_max)"]},
    "pressure_edge_lo": {"value": "force_N at pressure_min", "axes": ["strain"]},
    "pressure_edge_hi": {"value": "force_N at pressure_max", "axes": ["strain"]},
    "pressure_slope": {"value": "dforce_dpressure_m2", "axes": ["strain"]},
    "bend_moment": {"value": "moment_Nm", "axes": ["strain0 (s/l0 - 1)", "w = phi R / s", "pressure_Pa"]},
    "bend_inverse": {"value": "w = phi R / s", "axes": ["strain0", "mu (moment / moment at w_max)", "pressure_Pa"]},
    "bend_edge_hi": {"value": "moment_Nm at w_max", "axes": ["strain0", "pressure_Pa"]},
    "_arrays": "<table>__grid: rows lo, step, n per axis; <table>__dXYZ: nodal derivative of order X, Y, Z "
               "along the axes (value unit / axis unit^order)",
}


def _bending_tables(design, inner, grid, erange, bP, bar, notes) -> dict[str, HermiteTable]:
    from ocm.actuator import Actuator

    act = Actuator(design, inner=inner)
    e0 = np.linspace(erange[0], erange[1], grid.n_bend_strain)
    w = np.linspace(0.0, grid.bend_angle_fraction_max, grid.n_bend_angle)
    E, W, PP = np.meshgrid(e0, w, bP, indexing="ij")
    Ef, Wf, Pf = E.ravel(), W.ravel(), PP.ravel()
    R = design.ring_radius

    def fn(sl):
        s = design.l0_m * (1.0 + Ef[sl])
        st = act.bend(Wf[sl] * s / R, s, Pf[sl])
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
               f"strain0 [{fmt(e0[i0])}, {fmt(e0[i1])}]")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
    M, Mw = M[i0 : i1 + 1], Mw[i0 : i1 + 1]
    okw = np.all(Mw[:, 1:, :] > 0, axis=(0, 2))  # dM/dphi > 0 at every node with phi > 0
    if not np.all(okw):
        j1 = int(np.flatnonzero(~okw)[0])  # last good node index along w is j1 (node j1+1 bad)
        msg = (f"bending: the moment stops increasing with phi at w = phi R/s = {fmt(w[j1 + 1])}; the table keeps "
               f"w <= {fmt(w[j1])}")
        notes.append(msg)
        warnings.warn(msg, MonotonicityWarning, stacklevel=3)
        M, Mw = M[:, : j1 + 1], Mw[:, : j1 + 1]
    bm = HermiteTable([e0[i0], 0.0, bP[0]], steps, M.shape, hermite_data(M, steps, {1: Mw}))
    good = _monotone(bm, 1, 1.0, (1,))
    if not np.all(good):
        j0, j1 = _branch(good, 0.0)
        msg = (f"bending: the tabulated moment is not monotone in phi beyond w = {fmt(bm.nodes(1)[j1])}; "
               f"the table keeps w <= {fmt(bm.nodes(1)[j1])}")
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
        M = act.bend(phi, s, pb).moment
        out["moment_err_Nm"] = float(np.max(np.abs(lut.moment(phi, s, pb).value - M)))
        out["phi_err_rad"] = float(np.max(np.abs(lut.phi(M, s, pb).value - phi)))
    return out

