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

Every query returns ``Query(value, inside, in_operating_range)``. Outside the table
``clamp=False`` (default) raises :class:`RangeError` naming the query and the table's range;
``clamp=True`` clamps to the table and reports ``inside=False``; ``in_operating_range`` is
False where the query's strain leaves the design's operating limits. Scalars in give a
float and bools out. Every query runs the compiled evaluators of :mod:`ocm.lut_kernels`
(a few microseconds per scalar call, tens of nanoseconds per query in a batch).

The package, by job: :mod:`ocm.lut.grid` (grid schema), :mod:`ocm.lut.table` (Hermite tables), :mod:`ocm.lut.build`
(tabulation, monotone branches, inversion, self-check), :mod:`ocm.lut.query` (``ActuatorLUT``:
queries and their error messages), :mod:`ocm.lut.io` (file format, checksums over arrays and
metadata), :mod:`ocm.lut.cache` (the shared, locked disk cache and ``default_lut``).
"""

from __future__ import annotations

from ocm import lazy_attribute
from ocm.lut.cache import cache_dir, cached_lut, default_lut
from ocm.lut.io import FORMAT
from ocm.lut.query import ActuatorLUT, Query

#: names imported on first use: loading and querying a table needs neither the build
#: (:mod:`ocm.lut.build`) nor the grid schema (:mod:`ocm.lut.grid`, which loads pydantic)
_LAZY = {name: "ocm.lut.build" for name in ("MODELS", "TOLERANCES", "AccuracyWarning", "MonotonicityWarning",
                                             "build_lut")} | {"LUTGrid": "ocm.lut.grid",
                                                               "PRESCRIBED_STRAIN_MAX": "ocm.lut.grid"}


def __getattr__(name: str):
    return lazy_attribute(__name__, _LAZY, name)


def load_lut(path, design=None) -> ActuatorLUT:
    """Read a LUT file (``ActuatorLUT.load``): refused with a DataError naming what is wrong."""
    return ActuatorLUT.load(path, design)


__all__ = [
    "Query",
    "LUTGrid",
    "ActuatorLUT",
    "MonotonicityWarning",
    "AccuracyWarning",
    "TOLERANCES",
    "PRESCRIBED_STRAIN_MAX",
    "build_lut",
    "load_lut",
    "default_lut",
    "cached_lut",
    "cache_dir",
    "FORMAT",
    "MODELS",
]
