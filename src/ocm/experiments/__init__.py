"""The paper's experiments (Fig. 7, Table 2) on any :class:`ocm.plant.Plant`.

Each experiment takes a :class:`~ocm.experiments.common.Setup` (the controller's model, a
factory of plants, the Hall calibrations, controller settings) and an output directory, runs
open and closed loop where both apply, and writes CSV logs, a metrics JSON and PNG plots.
:func:`run_all_experiments` runs them all on the digital twin (in one process or a pool of
worker processes), then the paper's other systems (:data:`SYSTEMS`: the vacuum lifting test and
the two-segment pick-and-place, each on its own robot and truth), and writes the report.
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
           "run_all_experiments", "EXPERIMENTS", "SYSTEMS", "run_system", "worker_pool", "submit_experiments",
           "finish_experiments"]

#: Experiment name -> (function, output sub-directory).
EXPERIMENTS = ("rom", "triangle", "circle", "points", "load_ramp")
#: The paper's other systems (Table 3's vacuum lifting test, Fig. 8's two-segment pick-and-place):
#: each brings its own robot and truth, so they take no :class:`Setup` (not hardware or sweep items).
SYSTEMS = ("max_load", "pick_place")


def run_experiment(name: str, setup: Setup, out_dir, seed: int = 0, quick: bool = False, plot: bool = True) -> dict:
    """Run one experiment by name into ``out_dir`` (its files are prefixed with the name; ``plot``:
    with its PNG plots)."""
    if name == "rom":
        return run_rom(setup, out_dir, n_levels=8 if quick else 16, plot=plot)
    if name in ("triangle", "circle"):
        return run_trajectory(setup, name, out_dir, cycles=1 if quick else 3, plot=plot)
    if name == "points":
        return run_points(setup, out_dir, n_targets=4 if quick else 10, seed=seed, plot=plot)
    if name == "load_ramp":
        return run_load_ramp(setup, out_dir, plot=plot,
                             **({"settle_s": 3.0, "hold_s": 2.0, "ramp_s": 10.0} if quick else {}))
    raise KeyError(f"unknown experiment {name!r}: one of {', '.join(EXPERIMENTS)}")


def run_system(name: str, out_dir, seed: int = 0, quick: bool = False) -> dict:
    """One of :data:`SYSTEMS` on its defaults into ``out_dir``: the vacuum lifting test on ``paper_fit``
    (no twin; without the full N-layer model's check, whose kernels the install does not compile:
    ``ocm experiment max-load`` runs it), the pick-and-place on ``two_segment_gripper_fit``'s chain
    twin (``quick``: 2 s steps)."""
    if name == "max_load":
        from ocm.experiments.max_load import run_max_load

        return run_max_load(out_dir=out_dir, check=False)
    if name == "pick_place":
        from ocm.experiments.pick_place import run_experiment_pick_place

        return run_experiment_pick_place(out_dir, seed=seed, step_s=2.0 if quick else 5.0)
    raise KeyError(f"unknown system {name!r}: one of {', '.join(SYSTEMS)}")


#: Everything :func:`run_all_experiments` runs, the longest first (packs a pool of workers).
BY_RUNTIME = ("points", "load_ramp", "circle", "triangle", "pick_place", "ocm", "rom", "max_load")


def _twin_setup(robot, seed: int, plant: str) -> Setup:
    from ocm.twin.plant import TwinConfig

    return twin_setup(robot, seed, TwinConfig(plant=plant))


def run_in_worker(name: str, robot, seed: int, quick: bool, exp_dir, plant: str = "quasi-static") -> dict:
    """One experiment (or ``"ocm"``, the characterisation) with its own twin setup of ``robot``,
    ``seed`` and truth ``plant``: what a worker process of :func:`worker_pool` runs. The same figures
    as a run on a shared setup (every plant is made afresh from the seed). Adds ``runtime_s``."""
    t1 = time.perf_counter()
    if name == "ocm":
        m = run_characterisation(exp_dir)
    elif name in SYSTEMS:
        m = run_system(name, exp_dir, seed, quick)
    else:
        m = run_experiment(name, _twin_setup(robot, seed, plant), exp_dir, seed, quick)
    m["runtime_s"] = time.perf_counter() - t1
    return m


def _one_thread() -> None:
    from ocm import compiling, threads

    compiling.compile_all()
    threads.set_limit(1)  # the processes are the parallelism: no nested threads


def worker_pool(workers: int):
    """A pool of ``workers`` fresh processes (spawned: ocm's thread pool does not survive a fork),
    each running its batches on one thread. The kernels come from numba's disk cache (``python -m ocm.warm``)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_one_thread)


def submit_experiments(pool, exp_dir, seed: int = 0, quick: bool = False, robot="paper_fit",
                       plant: str = "quasi-static") -> dict:
    """Submit everything :func:`run_all_experiments` runs, into ``exp_dir``, to ``pool``; returns
    {name: future}."""
    return {name: pool.submit(run_in_worker, name, robot, seed, quick, Path(exp_dir), plant) for name in BY_RUNTIME}


def finish_experiments(out_dir, exp_dir, futures: dict, t0: float) -> dict:
    """Wait for the futures of :func:`submit_experiments`, write the report ``out_dir/report.md`` on
    the metrics in ``exp_dir``; results as :func:`run_all_experiments` (``t0``: the start,
    :func:`time.perf_counter`)."""
    from ocm.experiments.report import write_report

    results = {name: futures[name].result() for name in ("ocm", *EXPERIMENTS, *SYSTEMS)}
    results["runtime_s"] = time.perf_counter() - t0
    write_report(Path(out_dir), Path(exp_dir), results)
    return results


def run_all_experiments(out_dir, seed: int = 0, quick: bool = False, robot="paper_fit", workers: int = 1,
                        experiments_dir=None, plant: str = "quasi-static") -> dict:
    """The OCM characterisation (example data), then every experiment on the digital twin of
    ``robot`` (``seed``, truth model ``plant``: :data:`ocm.twin.plant.PLANTS`) into
    ``experiments_dir`` (default ``out_dir/experiments``), then the Markdown report
    ``out_dir/report.md``. ``workers`` > 1: the experiments run in that many processes
    (:func:`worker_pool`; the same figures). Returns {name: metrics} plus ``runtime_s``."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    exp_dir = out / "experiments" if experiments_dir is None else Path(experiments_dir)
    if workers > 1:
        with worker_pool(workers) as pool:
            return finish_experiments(out, exp_dir, submit_experiments(pool, exp_dir, seed, quick, robot, plant), t0)
    from ocm.experiments.report import write_report

    t1 = time.perf_counter()
    results: dict = {"ocm": run_characterisation(exp_dir)}
    results["ocm"]["runtime_s"] = time.perf_counter() - t1
    setup = _twin_setup(robot, seed, plant)
    for name in EXPERIMENTS:
        t1 = time.perf_counter()
        results[name] = run_experiment(name, setup, exp_dir, seed, quick)
        results[name]["runtime_s"] = time.perf_counter() - t1
    for name in SYSTEMS:
        t1 = time.perf_counter()
        results[name] = run_system(name, exp_dir, seed, quick)
        results[name]["runtime_s"] = time.perf_counter() - t1
    results["runtime_s"] = time.perf_counter() - t0
    write_report(out, exp_dir, results)
    return results
