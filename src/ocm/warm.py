"""``python -m ocm.warm``: compile the numba kernels the CLI and the demo use, and build the
paper design's default LUT, so that the first real run starts warm (``make`` runs this at
install). Prints what it does and how long it took; safe to rerun (then it only loads)."""

from __future__ import annotations

import sys
import time

import numpy as np


def warm(progress: bool = True) -> dict[str, float]:
    """Compile (or load from the cache) the kernels of the actuator model, every LUT query
    (scalar and batch) and the robot's FK/IK; build the default LUT if it is not cached.
    Returns the seconds per step."""
    import ocm
    from ocm.actuator import Actuator
    from ocm.robot.model import Robot

    times: dict[str, float] = {}

    def step(name, fn):
        t = time.perf_counter()
        fn()
        times[name] = round(time.perf_counter() - t, 2)
        if progress:
            print(f"  {name}: {times[name]:.1f} s", file=sys.stderr, flush=True)

    act = Actuator(ocm.PAPER)
    step("actuator model", lambda: (act.axial(np.array([0.1, 0.2]), np.array([0.0, 1e4])),
                                    act.bend(np.array([0.1]), np.array([0.2]), np.array([1e4]))))
    lut = None

    def load_lut():
        nonlocal lut
        lut = ocm.default_lut(ocm.PAPER, progress=progress)

    step("default LUT (paper design)", load_lut)

    def queries():
        e, P, s = np.array([0.1, 0.2]), np.array([1e4, 2e4]), np.array([0.045, 0.046])
        for args in ((lut.strain, 5.0, 1e4), (lut.dstrain, 5.0, 1e4), (lut.force, 0.1, 1e4),
                     (lut.pressure, 5.0, 0.1), (lut.phi, 0.01, 0.045, 1e4), (lut.moment, 0.2, 0.045, 1e4)):
            args[0](*args[1:])
        F = lut.force(e, P).value
        lut.strain(F, P), lut.dstrain(F, P), lut.pressure(F, e), lut.force_range(P)
        M = lut.moment(np.array([0.1, 0.2]), s, P).value
        lut.phi(M, s, P)

    step("LUT queries", queries)

    def robot():
        r = Robot("paper", lut=lut)
        fk = r.fk(np.array([0.0, 2000.0, 4000.0]))
        r.fk(np.array([[0.0, 2000.0, 4000.0], [1000.0, 0.0, 0.0]]))
        r.ik(fk.position)
        r.column_forces(fk.su, 0.0)  # the controllers' tool-force estimate

    step("robot FK/IK", robot)

    def dynamics():
        from ocm.dynamics import DynamicModel
        from ocm.robot.segment import RobotModel

        d = DynamicModel(RobotModel("paper", lut=lut))
        p = np.array([1000.0, 0.0, 0.0])
        l, v = d.static(p), np.zeros(3)
        d.step(l, v, p)
        d.advance(l, v, d.content(l, p), p, p, 2, f_base=np.array([0.0, 0.0, -1.0]))

    step("dynamic model", dynamics)
    return times


def main() -> None:
    print("ocm: compiling the numba kernels and building the default lookup table once "
          "(1-3 minutes on a fresh install; later runs load them from the cache)...", file=sys.stderr, flush=True)
    t = time.perf_counter()
    warm()
    print(f"ocm: warm in {time.perf_counter() - t:.1f} s", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
