"""Queries of a lookup table (paper eqs. 24, 25, 36) and their error messages.

Every query returns ``Query(value, inside, in_operating_range)``. Outside the table
``clamp=False`` (default) raises :class:`RangeError` naming the query and the table's range;
``clamp=True`` clamps to the table and reports ``inside=False``. ``in_operating_range`` tells
whether the query's strain (the result of ``strain``, the strain argument of ``force`` and
``pressure``, the initial strain s/l0 - 1 of the bending queries) lies inside the design's
operating limits [strain_min, strain_max], which are narrower than the table. Scalars in give
Python floats and bools out. Every query runs the compiled evaluators of :mod:`ocm.lut_kernels`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ocm import lut_kernels as lk
from ocm.errors import RangeError
from ocm.lut.table import REBUILD, HermiteTable
from ocm.lut.table import fmt as _fmt

if TYPE_CHECKING:  # (a query loads no pydantic model: the design record is validated on first use)
    from ocm.design import Design

_NUM = (float, int)
#: each query's name in its error messages
_WHAT = {"strain": "strain query (eq. 24)", "force": "force query", "pressure": "pressure query (eq. 36)",
         "phi": "bending-angle query (eq. 25)", "moment": "moment query"}


def _value(value, *x):
    return value


def _first(value, x, *rest):
    return x


def _second(value, x, y, *rest):
    return y


#: A strain this close to an operating limit counts as inside it: the inverse tables round at about
#: 1e-9 (the force a table's own axial.csv lists at strain -0.6 comes back as -0.600000001), far
#: below any strain a sensor resolves.
OPERATING_TOL = 1e-6


class Query(NamedTuple):
    """Result of a table query: the value(s), whether each query was inside the table, and
    whether its strain lies inside the design's operating limits. ``float(q)`` is the value of
    a scalar query."""

    value: Any  # float for scalar queries, else np.ndarray (dstrain: a pair of them)
    inside: Any  # bool for scalar queries, else np.ndarray of bool (same shape)
    in_operating_range: Any = True  # like ``inside``

    def __float__(self) -> float:
        return float(self.value)


class ActuatorLUT:
    """Lookup tables of one design: axial inverse/forward maps and bending maps.

    Build with :func:`build_lut` (or :func:`default_lut`), store with :meth:`save`,
    read back with :meth:`load`. ``meta`` holds the provenance (design, digest, model
    version, model name, inner mode, units, build time, grid, notes).
    """

    def __init__(self, design: Design | None, meta: dict, tables: dict[str, HermiteTable], packed=None,
                 source: str = "LUT"):
        """``design``: the design of the tables, or None: made from ``meta['design']`` on first use of
        :attr:`design` (:func:`ocm.lut.io.stored_design`, whose errors name ``source``), so that a query
        on a loaded table loads no pydantic model. ``packed``: (blob, row) of these tables if known
        (the pack cache of :meth:`load`), else packed here (:func:`ocm.lut_kernels.pack`)."""
        self._design = design
        self._source = source
        self.meta = meta
        self._t = tables
        self._setup(packed)

    @property
    def design(self) -> Design:
        """The design the tables were built for (validated)."""
        if self._design is None:
            from ocm.lut.io import stored_design

            self._design = stored_design(self._source, self.meta)
        return self._design

    @property
    def design_name(self) -> str:
        """The name of that design (from the metadata record: for messages)."""
        return str(self.meta["design"].get("name"))

    # ---------------------------------------------------------------- set-up
    def _setup(self, packed=None) -> None:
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
        pe = t["pressure_edge_lo"]  # over the strains where pressure is tabulated
        self._pe = (pe.lo[0], pe.inv[0], pe.hi[0], pe.n[0] - 1.0)
        self._bend = "bend_moment" in t
        if self._bend:
            bm = t["bend_moment"]
            self._bm = bm
            self._be = (bm.lo[0], bm.inv[0], bm.hi[0], bm.n[0] - 1.0)
            self._bw = (bm.lo[1], bm.inv[1], bm.hi[1], bm.n[1] - 1.0)
            self._bp = (bm.lo[2], bm.inv[2], bm.hi[2], bm.n[2] - 1.0)
        d = self.meta["design"]
        self._operating_range = (float(d["strain_min"]), float(d["strain_max"]))
        self._B: np.ndarray
        self._B, row = lk.pack(self) if packed is None else packed
        self._LM = row[None]
        self._R, self._l0 = float(row[lk.L_R]), float(row[lk.L_BL0])  # ring radius, rest length (m)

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
            raise RangeError(f"this LUT has no bending tables (built with bending = false); {REBUILD}")

    # ---------------------------------------------------------------- evaluation
    @property
    def operating_strain_range(self) -> tuple[float, float]:
        """The design's operating strain limits (strain_min, strain_max), inside the table."""
        return self._operating_range

    def _operating(self, eps):
        """Whether strain(s) ``eps`` lie inside the design's operating limits, to
        :data:`OPERATING_TOL` (bool or array)."""
        lo, hi = self.operating_strain_range
        ok = (eps >= lo - OPERATING_TOL) & (eps <= hi + OPERATING_TOL)
        return bool(ok) if isinstance(eps, float) else ok

    def _query(self, kernel, batch_kernel, name, clamp, strain_of, *x):
        """The query ``name`` (a key of ``_WHAT``): Python numbers through the scalar evaluator
        ``kernel``, anything else through ``batch_kernel``; outside the table :meth:`_refuse`."""
        if all(isinstance(v, _NUM) for v in x):
            return self._scalar(kernel, name, clamp, strain_of, *map(float, x))
        return self._batch(batch_kernel, name, clamp, strain_of, *x)

    def _scalar(self, kernel, name, clamp, strain_of, *x):
        """One scalar query through a compiled evaluator: Query(float, bool, bool);
        ``strain_of(value, *x)`` is the query's strain, for the operating-range flag."""
        value, *_, inside = kernel(self._LM, 0, self._B, *x)
        if not inside and (not clamp or not all(map(math.isfinite, x))):
            self._refuse(name, np.array(False), *x)
        return Query(value, inside, self._operating(float(strain_of(value, *x))))

    def _batch(self, kernel, name, clamp, strain_of, *x, n_values: int = 1):
        """A vectorised query through a compiled batch kernel: Query(array, bool array, bool array),
        the value a tuple of ``n_values`` arrays when the kernel gives more than one
        (``strain_of`` then gets that tuple)."""
        shape, args = lk.flat_args(*x)
        n = math.prod(shape)
        inside = np.empty(n, dtype=bool)
        values = [np.empty(n) for _ in range(n_values)]
        bad = lk.run(kernel, self._LM, 0, self._B, args, (inside, *values))
        inside = inside.reshape(shape)
        if bad or (not clamp and not inside.all()):
            self._refuse(name, inside, *np.broadcast_arrays(*(np.asarray(v, float) for v in x)))
        shaped = tuple(v.reshape(shape) for v in values)
        value = shaped[0] if n_values == 1 else shaped
        eps = strain_of(value, *(a.reshape(shape) for a in args))
        return Query(value, inside, self._operating(np.asarray(eps, float)))

    def _bend_strain(self, value, x, s, p):
        """Initial strain s/l0 - 1 of a bending query at backbone length s."""
        return s / self._l0 - 1.0

    # ---------------------------------------------------------------- errors
    def _refuse(self, name: str, inside, *arrays):
        """The RangeError of the query ``name`` whose inputs ``arrays`` left the table where ``inside``
        is False: NaN or inf named as such, else the first such point and what the table covers there
        (``_<name>_why(*point)`` -> (point, reason))."""
        what = _WHAT[name]
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise RangeError(f"{what}: inputs must be finite; got NaN or inf")
        i = int(np.flatnonzero(~np.ravel(inside))[0])
        point, why = getattr(self, f"_{name}_why")(*(float(np.ravel(a)[i]) for a in arrays))
        n_bad, n_all = int(np.size(inside) - np.count_nonzero(inside)), int(np.size(inside))
        count = "" if n_all == 1 else f"{n_bad} of {n_all} queries outside the table, first: "
        raise RangeError(
            f"{what}: {count}{point} is outside the table: {why}",
            remedy=("clamp", "pass clamp=True to clamp to the table (inside=False reports it), or build a LUT "
                             "with a larger grid (`ocm lut build --help`)"))

    # ---------------------------------------------------------------- eq. 24
    def strain(self, force, pressure, clamp: bool = False) -> Query:
        """eq. 24: strain eps with F_A(eps, P) = force (N) at gauge pressure (Pa)."""
        return self._query(lk.strain, lk.strain_batch, "strain", clamp, _value, force, pressure)

    def _strain_why(self, f, p):
        p0, p1 = self._p[0], self._p[2]
        point = f"force {_fmt(f, 'N')} at pressure {_fmt(p, 'Pa')}"
        if not (p0 <= p <= p1):
            why = f"the table's pressure range is [{_fmt(p0)}, {_fmt(p1)}] Pa"
        else:
            a, b = (float(v) for v in self.force_range(p))
            a, b = max(a, self._fmin), min(b, self._fmax)
            why = (f"at that pressure it covers force [{_fmt(a)}, {_fmt(b)}] N (strain "
                   f"[{_fmt(self._e[0])}, {_fmt(self._e[2])}])")
        return point, why

    def dstrain(self, force, pressure, clamp: bool = False) -> Query:
        """Query((d eps/dF in 1/N, d eps/dP in 1/Pa), inside, in_operating_range) of :meth:`strain`
        at the query (for Jacobians).

        The exact derivatives of the tabulated map (consistent with :meth:`strain`); with
        ``clamp`` those of the clamped map (a clamped coordinate contributes nothing)."""
        if isinstance(force, _NUM) and isinstance(pressure, _NUM):
            F, P = float(force), float(pressure)
            e, dF, dP, inside = lk.dstrain(self._LM, 0, self._B, F, P)
            if not inside and (not clamp or not (math.isfinite(F) and math.isfinite(P))):
                self._refuse("strain", np.array(False), F, P)
            return Query((dF, dP), inside, self._operating(e))
        q = self._batch(lk.dstrain_batch, "strain", clamp, lambda v, F, P: v[0], force, pressure,
                        n_values=3)
        return q._replace(value=q.value[1:])

    # ---------------------------------------------------------------- forward F_A
    def force(self, strain, pressure, clamp: bool = False) -> Query:
        """F_A(eps, P) (N, push positive) from the table (cubic Hermite in eps and P)."""
        return self._query(lk.force, lk.force_batch, "force", clamp, _first, strain, pressure)

    def _force_why(self, e, p):
        e0, e1 = self._e[0], self._e[2]
        p0, p1 = self._p[0], self._p[2]
        return (f"strain {_fmt(e)} at pressure {_fmt(p, 'Pa')}",
                f"it covers strain [{_fmt(e0)}, {_fmt(e1)}] and pressure [{_fmt(p0)}, {_fmt(p1)}] Pa")

    # ---------------------------------------------------------------- eq. 36
    def pressure(self, force, strain, clamp: bool = False) -> Query:
        """eq. 36 for one actuator: gauge pressure P (Pa) with F_A(strain, P) = force (N)."""
        return self._query(lk.pressure, lk.pressure_batch, "pressure", clamp, _second, force, strain)

    def _pressure_why(self, f, e):
        e0, e1 = self._pe[0], self._pe[2]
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
        return point, why

    # ---------------------------------------------------------------- eq. 25
    def _bend_why(self, xname, x, s, p):
        e0, e1 = self._be[0], self._be[2]
        p0, p1 = self._bp[0], self._bp[2]
        s0, s1 = self._l0 * (1 + e0), self._l0 * (1 + e1)
        point = (f"{xname} {_fmt(x, 'N m' if xname == 'moment' else 'rad')} at backbone length {_fmt(s, 'm')} "
                 f"and pressure {_fmt(p, 'Pa')}")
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
        return point, why

    def _phi_why(self, m, s, p):
        return self._bend_why("moment", m, s, p)

    def _moment_why(self, phi, s, p):
        return self._bend_why("bending angle", phi, s, p)

    def phi(self, moment, s, pressure=0.0, clamp: bool = False) -> Query:
        """eq. 25: bending angle phi (rad) carrying ``moment`` (N m) at backbone length s (m)."""
        if not self._bend:
            self._need_bend()
        return self._query(lk.phi, lk.phi_batch, "phi", clamp, self._bend_strain, moment, s, pressure)

    def moment(self, phi, s, pressure=0.0, clamp: bool = False) -> Query:
        """F_B(phi, s) (N m) from the table: the moment at bending angle phi and backbone length s."""
        if not self._bend:
            self._need_bend()
        return self._query(lk.moment, lk.moment_batch, "moment", clamp, self._bend_strain, phi, s, pressure)

    # ---------------------------------------------------------------- info
    def summary(self) -> str:
        """A few human-readable lines: provenance, ranges, notes."""
        m = self.meta
        lines = [
            f"OCM lookup table ({m.get('format')}) for design {self.design_name!r} "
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
            errors = ", ".join(f"{k} = {v:.2g}" for k, v in chk.items())
            lines.append(f"  self-check vs the model at random points: {errors}")
        for n in m.get("notes", []):
            lines.append(f"  note: {n}")
        return "\n".join(lines)

    # ---------------------------------------------------------------- storage
    def save(self, path) -> None:
        """Write the LUT file (:func:`ocm.lut.io.save_lut`: .npz, checksummed metadata, atomic)."""
        from ocm.lut.io import save_lut

        save_lut(self, path)

    @classmethod
    def load(cls, path, design: Design | None = None) -> "ActuatorLUT":
        """Read a LUT file (:func:`ocm.lut.io.read_lut`); refuse another design (if given), model
        version or format, edited metadata or a corrupt file with a :class:`DataError`."""
        from ocm.lut.cache import cached_pack, store_pack
        from ocm.lut.io import read_lut

        stored, meta, tables = read_lut(path, design)
        packed = cached_pack(path, meta)
        lut = cls(stored, meta, tables, packed, source=str(path))
        if packed is None:
            store_pack(path, meta, *lut.packed)
        return lut
