"""The paper's experiments (Fig. 7, Table 2) on any :class:`ocm.plant.Plant`.

Each experiment takes a :class:`~ocm.experiments.common.Setup` (the controller's model, a
factory of plants, the Hall calibrations, controller settings) and an output directory, runs
open and closed loop where both apply, and writes CSV logs, a metrics JSON and PNG plots.
:func:`run_all_experiments` runs them all on the digital twin and writes the report.
"""

from __future__ import annotations

import time
from pathlib import Path

from ocm.experiments.characterisation import run_characterisation
from ocm.experiments.common import Setup, twin_setup
from ocm.experiments.load_ramp import run_load_ramp
from ocm.experiments.points import run_points
from ocm.experiments.rom import run_rom
from ocm.experiments.trajectories import run_trajectory

__all__ = ["Setup", "twin_setup", "run_characterisation", "run_rom", "run_trajectory", "run_points", "run_load_ramp",
           "run_all_experiments", "EXPERIMENTS"]

#: Experiment name -> (function, output sub-directory).
EXPERIMENTS = ("rom", "triangle", "circle", "points", "load_ramp")


def run_experiment(name: str, setup: Setup, out_dir, seed: int = 0, quick: bool = False) -> dict:
    """Run one experiment by name into ``out_dir`` (its files are prefixed with the name)."""
    if name == "rom":
        return run_rom(setup, out_dir, n_levels=8 if quick else 16)
    if name in ("triangle", "circle"):
        return run_trajectory(setup, name, out_dir, cycles=1 if quick else 3)
    if name == "points":
        return run_points(setup, out_dir, n_targets=4 if quick else 10, seed=seed)
    if name == "load_ramp":
        return run_load_ramp(setup, out_dir, **({"settle_s": 3.0, "hold_s": 2.0, "ramp_s": 10.0} if quick else {}))
    raise KeyError(f"unknown experiment {name!r}: one of {', '.join(EXPERIMENTS)}")


def run_all_experiments(out_dir, seed: int = 0, quick: bool = False, robot="paper_fit",
                        experiments_dir=None) -> dict:
    """The OCM characterisation (example data), then every experiment on the digital twin of
    ``robot`` (``seed``) into ``experiments_dir`` (default ``out_dir/experiments``), then the
    Markdown report ``out_dir/report.md``. Returns {name: metrics} plus ``runtime_s``."""
    from ocm.experiments.report import write_report

    t0 = time.perf_counter()
    out = Path(out_dir)
    exp_dir = out / "experiments" if experiments_dir is None else Path(experiments_dir)
    t1 = time.perf_counter()
    results = {"ocm": run_characterisation(exp_dir)}
    results["ocm"]["runtime_s"] = time.perf_counter() - t1
    setup = twin_setup(robot, seed)
    for name in EXPERIMENTS:
        t1 = time.perf_counter()
        results[name] = run_experiment(name, setup, exp_dir, seed, quick)
        results[name]["runtime_s"] = time.perf_counter() - t1
    results["runtime_s"] = time.perf_counter() - t0
    write_report(out, exp_dir, results)
    return results
