"""Studies at scale: design sweeps and batches over seeds, run on dask.distributed.

:mod:`ocm.sweep.spec` (the spec TOML: axes, menu items, options; expansion into points),
:mod:`ocm.sweep.menu` (the fixed menu of per-point computations, each calling the library
function that owns the figure), :mod:`ocm.sweep.runner` (the client, resume, the Parquet file
and its metadata), :mod:`ocm.sweep.plot` (scatter and Pareto front of a results file).
"""

from ocm.sweep.spec import Sweep, load_spec, sweep_from_dict

__all__ = ["Sweep", "load_spec", "sweep_from_dict"]
