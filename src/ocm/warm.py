"""``python -m ocm.warm``: compile the numba kernels the CLI, the experiments and the demo use,
and build the lookup tables their defaults use, so that the first real run starts warm (``make``
runs this at install). Prints what it does and how long it took; safe to rerun (then it only loads).
``python -m ocm.warm --demo`` does only what ``ocm demo`` needs (:data:`DEMO`: ``make demo``'s
install step; ``make test``'s adds the rest, ``--after-demo``).

The work is split into "lanes" (the actuator model's kernels, the full N-layer model, the robot's
FK, the controllers' and experiments' inverse model calls in two, the dynamic model, the CLI's IK,
the LUT queries, and the tables: the default LUTs of ``paper`` and ``paper_fit``, the digital
twin's), taken in the order of :data:`LANES` by as many processes as this process has CPUs (at most 4; numba
compiles on one thread): each process, this one and the workers, takes the next lane not yet
taken when it is free. Lanes run one after the other in a process because kernels compiled once
in a process are reused by its later lanes (the robot's statics are in the FK, the IK, the
inverse calls and the dynamics), while two processes compiling at the same time compile the
kernels they share each again: on 2 CPUs, starting every lane at once cost 161 s CPU for the
demo's lanes where one process took 84 s. This process compiles the actuator model's kernels
first, then builds the tables with them (:data:`AFTER_ACTUATOR`: elsewhere they would compile
those kernels again), then takes lanes like the workers; the workers start at once. The compiling
lanes need no real table: a kernel's machine code does not depend on the table it reads, only on
the types of its arguments, so they compile on a coarse table (:data:`COARSE`, one per process),
built with the actuator model's Python source (about a second, :func:`ocm.compiling.interpret`)
where its kernels are not loaded yet, so that no lane waits for the actuator model's. Lanes that
share a kernel may still both compile it; numba's cache writes are locked
(:mod:`ocm.compiling`), so both entries are kept.

The FK and IK of large batches (``ocm robot workspace``) run the same kernels in parts on a thread
pool (:func:`ocm.robot.fast.in_parts`): nothing more to compile.
"""

from __future__ import annotations

import contextlib
import os
import resource
import sys
import time
import warnings
from typing import Any

import numpy as np

#: A coarse LUT grid (a few nodes per axis): the compiling lanes' tables. Every kernel is compiled
#: for the same argument types as on the default grid.
COARSE = dict(n_strain=9, pressure_step_Pa=20000.0, n_force=9, n_bend_strain=5, n_bend_angle=5,
              bend_pressure_step_Pa=20000.0, n_bend_moment=5)


#: this process's coarse tables, by design digest: built once (a later lane of a process that has
#: compiled kernels would compile the actuator model's to build its own)
_COARSE_LUTS: dict = {}


def _coarse_lut(design):
    """This process's LUT of ``design`` on :data:`COARSE` (:func:`_build_coarse`, once)."""
    if design.digest not in _COARSE_LUTS:
        _COARSE_LUTS[design.digest] = _build_coarse(design)
    return _COARSE_LUTS[design.digest]


def _build_coarse(design):
    """A LUT of ``design`` on :data:`COARSE`, built by the kernels' Python source where numba is not
    loaded yet (a worker's first lane: the actuator model's kernels compile in another process)."""
    from ocm.compiling import interpret
    from ocm.lut import LUTGrid, build_lut

    with warnings.catch_warnings(), interpret():
        warnings.simplefilter("ignore")  # monotonicity notes of a table that is never queried for values
        return build_lut(design, LUTGrid(**COARSE), progress=False, selfcheck=0)


def actuator() -> None:
    """The actuator model's kernels (axial and bending states)."""
    import ocm
    from ocm.actuator import Actuator

    act = Actuator(ocm.PAPER)
    act.axial(np.array([0.1, 0.2]), np.array([0.0, 1e4]))
    act.bend(np.array([0.2]), np.array([0.044]), np.array([1e4]))


def tables() -> None:
    """The default LUTs of ``paper`` and ``paper_fit`` and the twin's LUT (built if not cached)."""
    from ocm.design import PAPER, PAPER_FIT
    from ocm.lut import default_lut
    from ocm.robot.config import load_robot
    from ocm.twin.mismatch import MismatchParams, true_design
    from ocm.twin.plant import twin_lut

    default_lut(PAPER, progress=False)
    default_lut(PAPER_FIT, progress=False)
    twin_lut(true_design(load_robot("paper_fit").designs[0], MismatchParams()))


def queries() -> None:
    """Every LUT query, scalar and batch (``ocm lut query``, the force estimate), and the refusals of
    queries outside the table (their messages name its edges); and the bar-and-hinge energy of a
    section's mesh (:func:`ocm.energy.evaluate`, the element tests' route to the kernels)."""
    import ocm
    from ocm.actuator import Actuator
    from ocm.energy import evaluate

    lut = _coarse_lut(ocm.PAPER)
    e, P, s = np.array([0.1, 0.2]), np.array([1e4, 2e4]), np.array([0.045, 0.046])
    for args in ((lut.strain, 5.0, 1e4), (lut.dstrain, 5.0, 1e4), (lut.force, 0.1, 1e4),
                 (lut.pressure, 5.0, 0.1), (lut.phi, 0.01, 0.045, 1e4), (lut.moment, 0.2, 0.045, 1e4)):
        args[0](*args[1:])
    F = lut.force(e, P).value
    lut.strain(F, P), lut.dstrain(F, P), lut.pressure(F, e), lut.force_range(P)
    M = lut.moment(np.array([0.1, 0.2]), s, P).value
    lut.phi(M, s, P)
    lut.force(e, P, clamp=True)
    from ocm.errors import RangeError

    for refused in ((lut.pressure, 1e6, 0.1), (lut.phi, 10.0, 0.045, 1e4)):  # the refusals name the table's edges
        try:
            refused[0](*refused[1:])
        except RangeError:
            pass
    act = Actuator(ocm.PAPER)
    g = act.geometry
    evaluate(g.nodes(np.array([4e-3]), np.array([0.02]), np.array([0.018])), g.mesh, act.reference, 1.0, 1.0, 0.0)


def fk() -> None:
    """The robot's FK as the CLI calls it (one point, a batch) and the one-segment model's
    equilibria the twin, the references and the experiments ask for (with and without payload and
    tool force). Every FK is in this lane: its kernel is the largest to compile."""
    from ocm.robot.model import Robot
    from ocm.robot.segment import RobotModel

    r = Robot("paper", lut=_coarse_lut)
    r.fk(np.array([0.0, 2000.0, 4000.0]))
    r.fk(np.array([[0.0, 2000.0, 4000.0], [1000.0, 0.0, 0.0]]))
    m = RobotModel("paper", lut=_coarse_lut)
    f = 0.75 * m.down
    P = np.array([[0.0, 2000.0, 4000.0], [3000.0, 0.0, 1000.0]])
    rows = np.broadcast_to(f, P.shape)  # a force per row as the references pass it (the kernels get a copy)
    for args in ((np.zeros(3),), (np.zeros(3), 0.25), (np.zeros(3), 0.0, f), (np.zeros(3), 0.25, f), (P,),
                 (P, 0.0, f), (P, 0.25, f), (P[:1], 0.0, f), (P, 0.0, rows), (P, 0.25, rows)):
        m.equilibrium(*args)


def ik() -> None:
    """The robot's IK as the CLI calls it (``ocm robot ik``: one point, a batch) and the FK Jacobian
    of the pose IK (``ik_pose``), at an FK the fk lane compiled (``make`` runs this lane after the
    demo's, ``--after-demo``)."""
    from ocm.robot.model import Robot

    r = Robot("paper", lut=_coarse_lut)
    x = np.array([0.01, 0.0, -0.23])
    r.ik(x, strict=False)
    r.ik(np.tile(x, (2, 1)), strict=False)
    P = np.array([0.0, 2000.0, 4000.0])
    r.jacobian(P, fk=r.fk(P))


def inverse() -> None:
    """The one-segment model's configuration of tool positions (the controllers' and references'
    inverse model, the demo's experiments): with the model's construction, the robot's statics
    that the other robot lanes reuse."""
    from ocm.robot.segment import RobotModel

    m = RobotModel("paper", lut=_coarse_lut)
    m.su_for_position(np.tile(np.array([0.01, 0.0, -0.23]), (2, 1)))


def holding() -> None:
    """The one-segment model's other inverse calls: the pressures holding configurations (with
    and without payload and tool force), the tool-force estimate; and the floor loads of the
    lifting test (``ocm.experiments.max_load``). The tool-force estimate compiles the column forces
    of ``Robot.column_forces`` too (one signature: not in the fk lane, which compiled it again)."""
    from ocm.control.force_estimation import tool_force
    from ocm.experiments.max_load import VacuumLift
    from ocm.robot.segment import RobotModel

    m = RobotModel("paper", lut=_coarse_lut)
    f = 0.75 * m.down
    su = np.array([[0.2, 0.0, 0.0], [0.21, 0.1, -0.05]])
    rows = np.broadcast_to(f, su.shape)  # a force per row as the references pass it (the kernels get a copy)
    for args in ((su,), (su, 0.25), (su, 0.0, f), (su, 0.25, f), (su[:1], 0.0, f), (su[:1], 0.25, f),
                 (su, 0.0, rows), (su, 0.25, rows)):
        m.pressures_for(*args)  # with payload and tool force: the inverse table and references
    lengths = np.array([[0.2, 0.21, 0.22], [0.21, 0.2, 0.2]])
    P = np.array([[0.0, 2000.0, 4000.0], [3000.0, 0.0, 1000.0]])
    tool_force(m, lengths, P)
    tool_force(m, lengths[0], P[0])
    VacuumLift("paper").floor_loads(0.1)


def stack() -> None:
    """The full N-layer model (``ocm stack``, the demo's 3-D view of one OCM): a straight and a
    bent solve of ``paper``. Needs none of the actuator model's kernels."""
    from ocm.design import PAPER
    from ocm.stack import Stack

    s = Stack(PAPER)
    s.solve(0.8 * PAPER.l0_m, 2e4)
    s.bend([0.05], 0.8 * PAPER.l0_m, 1e4)


def dynamics() -> None:
    """The dynamic model's step and pneumatics (``ocm simulate``, the twin's dynamic truth)."""
    from ocm.dynamics import DynamicModel
    from ocm.robot.segment import RobotModel

    d = DynamicModel(RobotModel("paper", lut=_coarse_lut))
    p = np.array([1000.0, 0.0, 0.0])
    x, v = d.static(p), np.zeros(3)
    d.step(x, v, p)
    d.advance(x, v, d.content(x, p), p, p, 2, f_base=np.array([0.0, 0.0, -1.0]))


#: name -> what the lane runs, in the order the lanes are taken (module doc): the inverse model first
#: (it compiles the robot's statics, which every other robot lane reuses from numba's cache), the
#: FK next (on 2 CPUs this process takes it after the tables, by when the statics have compiled:
#: an order, not a lock), then the rest; the tables run here after the actuator model
#: (:data:`AFTER_ACTUATOR`)
LANES = {"inverse": inverse, "fk": fk, "holding": holding, "stack": stack, "ik": ik, "dynamics": dynamics,
         "queries": queries, "tables": tables}
#: the lanes ``ocm demo`` needs (``python -m ocm.warm --demo``, ``make demo``'s install step); the
#: others (the CLI's IK and queries, the dynamic model) only ``make test``'s
DEMO = ("inverse", "fk", "holding", "stack", "tables")
#: lanes that run the actuator model's kernels: they run in this process after those compiled
AFTER_ACTUATOR = ("tables",)

_taken: Any = None  # the shared count of lanes taken (:func:`_share`)


def _share(taken) -> None:
    """Hold ``taken``, the count of lanes taken that every process of a warm-up shares."""
    global _taken
    _taken = taken


def _timed(fn) -> tuple[float, float]:
    """(wall, CPU) seconds of fn() in this process (on a shared machine the wall time also counts
    the waits for a core)."""
    t, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t, time.process_time() - c


def _report(name: str, seconds: tuple[float, float], progress: bool) -> tuple[float, float]:
    if progress:
        print(f"  {name}: {seconds[0]:.1f} s ({seconds[1]:.1f} s CPU)", file=sys.stderr, flush=True)
    return round(seconds[0], 2), round(seconds[1], 2)


def _take(queue: tuple[str, ...], progress: bool) -> dict[str, tuple[float, float]]:
    """Run the lanes of ``queue`` not yet taken by another process, the next one each time this
    process is free (the count :func:`_share` holds); (wall, CPU) seconds per lane run here."""
    times: dict[str, tuple[float, float]] = {}
    while True:
        with _taken.get_lock():
            i = _taken.value
            _taken.value += 1
        if i >= len(queue):
            return times
        try:
            times[queue[i]] = _report(queue[i], _timed(LANES[queue[i]]), progress)
        except BaseException:
            _stop()
            raise


def _stop() -> None:
    """Leave no lane to take: after a failure every process stops once its present lane ends (the
    error is reported then, not after the other lanes)."""
    with _taken.get_lock():
        _taken.value = 1 << 30


def warm(progress: bool = True, jobs: int | None = None, lanes=tuple(LANES),
         with_actuator: bool = True) -> dict[str, tuple[float, float]]:
    """Compile (or load from the cache) the kernels of ``lanes`` (default all: every kernel) and the
    actuator model's, build the default tables if asked (module doc), in ``jobs`` processes
    (default: this process's CPUs, at most 4; 1: every lane here, one after the other). This
    process compiles the actuator model's kernels (``with_actuator=False``: not, they are in the
    cache already) and runs the lanes of :data:`AFTER_ACTUATOR`, then takes lanes as the workers
    do. Returns (wall, CPU) seconds per lane run (and "actuator model")."""
    unknown = sorted(set(lanes) - set(LANES))
    if unknown:
        raise ValueError(f"unknown warm-up lanes {unknown}: the lanes are {', '.join(LANES)}")
    jobs = jobs or max(1, min(4, len(os.sched_getaffinity(0))))
    queue = tuple(n for n in LANES if n in lanes and n not in AFTER_ACTUATOR)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    ctx = multiprocessing.get_context("spawn")
    taken = ctx.Value("i", 0)
    _share(taken)
    workers = min(jobs - 1, len(queue))
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_share, initargs=(taken,)) if workers else None
    with pool or contextlib.nullcontext():
        futures = [pool.submit(_take, queue, progress) for _ in range(workers)] if pool else []
        times: dict[str, tuple[float, float]] = {}
        try:
            if with_actuator:
                times["actuator model"] = _report("actuator model", _timed(actuator), progress)
            for name in lanes:
                if name in AFTER_ACTUATOR:
                    times[name] = _report(name, _timed(LANES[name]), progress)
            times.update(_take(queue, progress))
            for f in futures:
                times.update(f.result())
        except BaseException:
            _stop()
            raise
    return times


#: ``python -m ocm.warm`` option -> lanes (every one without an option)
OPTIONS = {"--demo": DEMO, "--after-demo": tuple(n for n in LANES if n not in DEMO)}


def main() -> None:
    """``python -m ocm.warm``: every lane; ``--demo``: the demo's (:data:`DEMO`); ``--after-demo``:
    the lanes ``--demo`` leaves out, without the actuator model's kernels (``make test``'s install
    step after the demo's: they are in the cache)."""
    args = sys.argv[1:]
    if len(args) > 1 or (args and args[0] not in OPTIONS):
        raise SystemExit(f"python -m ocm.warm: unexpected arguments {' '.join(args)} (allowed: one of "
                         f"{', '.join(OPTIONS)}, or none: every kernel)")
    what = {"--demo": " ocm demo uses", "--after-demo": " only the tests use"}.get(args[0] if args else "", "")
    lanes = OPTIONS[args[0]] if args else tuple(LANES)
    tables = " and building the default lookup tables" if "tables" in lanes else ""
    print(f"ocm: compiling the numba kernels{what}{tables} once (about a minute on a fresh install; later runs load "
          "them from the cache)...", file=sys.stderr, flush=True)
    t = time.perf_counter()
    warm(lanes=lanes, with_actuator=not (args and args[0] == "--after-demo"))  # "after": it is cached
    cpu = sum(getattr(resource.getrusage(who), f) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime"))  # the lanes' processes have ended: children
    print(f"ocm: warm in {time.perf_counter() - t:.1f} s ({cpu:.1f} s CPU, every process)", file=sys.stderr,
          flush=True)


if __name__ == "__main__":
    main()
