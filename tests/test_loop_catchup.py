"""The control loop's catch-up policy on an injected plant clock: after a pause the ticks
whose successor is already due are skipped (no read, no command) and counted as deadline
misses, instead of being run back to back on one delayed sample. Times are multiples of
2^-7 s, so every comparison is exact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocm.control.loop import SafetyParams, run
from ocm.control.openloop import OpenLoopController
from ocm.experiments.common import Run, write_log
from ocm.plant import Measurement
from ocm.twin.plant import TwinConfig

DT = 2.0**-6  # control period, s
N = 40
PAUSE_TICK = 10


class PausingPlant:
    """A plant on its own exact clock: ``wait_until`` moves time forward, every reading is the
    sample of the current ``DT`` slot; after the read of tick ``PAUSE_TICK`` the host "pauses"
    for ``pause`` s (the plant's time jumps). Records every read and command."""

    n_channels = 3

    def __init__(self, pause: float):
        self.limits = TwinConfig().limits
        self.t, self.pause = 0.0, pause
        self.reads, self.sent, self.actions = [], [], []

    def time(self) -> float:
        return self.t

    def wait_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def read(self) -> Measurement:
        seq = math.floor(self.t / DT)
        self.reads.append((self.t, seq))
        m = Measurement(t=seq * DT, seq=seq, hall_V=np.full(3, 2.5))
        if len(self.reads) == PAUSE_TICK + 1:
            self.t += self.pause
        return m

    def send_pressures(self, p):
        self.sent.append((self.t, np.asarray(p, float).copy()))
        self.actions.append("set")
        return np.asarray(p, float).copy()

    def vent(self) -> None:
        self.actions.append("vent")


class Ramp:
    """What the loop and the open-loop controller read of a reference (``t``, ``dt``,
    ``rows``, ``len``): pressures ramping by 100 Pa per tick, inside the limits and their
    rate limit, so every tick's command differs from the last."""

    def __init__(self):
        self.t, self.dt = np.arange(N) * DT, DT
        k = np.arange(N, dtype=float)[:, None]
        self.rows = {"pressures": 1e3 + 100.0 * k * np.array([1.0, 2.0, 3.0]), "su": np.zeros((N, 3))}
        self.su, self.position = self.rows["su"], np.zeros((N, 3))  # what write_log reads

    def __len__(self):
        return N


@pytest.fixture(scope="module")
def ref():
    return Ramp()


def _run(plant, ref, misses=20):
    return run(plant, OpenLoopController(plant.limits, DT), ref, SafetyParams(max_deadline_misses=misses),
               clock=lambda: 0.0)


def test_owed_ticks_are_skipped_and_counted_not_run_back_to_back(ref):
    """A pause of 3.5 periods after tick 10's read: tick 10 ends late (a miss), ticks 11 and 12
    are already overtaken by their successors (skipped, misses), tick 13 runs half a period
    late on a fresh sample (not a miss)."""
    plant = PausingPlant(3.5 * DT)
    res = _run(plant, ref)
    assert res.completed and res.ticks == N and res.deadline_misses == 3
    skipped = np.flatnonzero(res.log["skipped"])
    assert skipped.tolist() == [PAUSE_TICK + 1, PAUSE_TICK + 2]
    assert len(plant.reads) == len(plant.sent) == N - 2
    seqs = [s for _, s in plant.reads]
    assert len(set(seqs)) == len(seqs)  # no sample acted on twice
    assert plant.reads[PAUSE_TICK + 1] == ((PAUSE_TICK + 3.5) * DT, PAUSE_TICK + 3)
    # a skipped tick's row: its own time, the held command and measurement, no compute
    np.testing.assert_array_equal(res.log["t"][skipped], (skipped * DT))
    for k in skipped:
        np.testing.assert_array_equal(res.log["p_cmd"][k], res.log["p_cmd"][PAUSE_TICK])
        assert res.log["seq"][k] == res.log["seq"][PAUSE_TICK] and res.log["compute_s"][k] == 0.0
    # the commands that were sent follow the reference's ticks without the skipped ones
    run_ticks = [k for k in range(N) if k not in skipped]
    np.testing.assert_array_equal(np.array([p for _, p in plant.sent]), res.log["p_cmd"][run_ticks])


def test_the_experiment_log_marks_the_skipped_ticks(ref, tmp_path):
    """The CSV an experiment writes carries the loop's ``skipped`` column: 1 on exactly the two
    ticks the pause overtook, with their held command; a reader can drop them."""
    res = _run(PausingPlant(3.5 * DT), ref)
    path = tmp_path / "log.csv"
    write_log(path, Run(res, None), ref)
    csv = np.genfromtxt(path, delimiter=",", names=True)
    assert csv.size == N
    assert np.flatnonzero(csv["skipped"]).tolist() == [PAUSE_TICK + 1, PAUSE_TICK + 2]
    assert set(np.unique(csv["skipped"])) == {0.0, 1.0}
    np.testing.assert_array_equal(csv["t_s"], np.arange(N) * DT)
    held = csv["p1_cmd_Pa"][PAUSE_TICK + 1:PAUSE_TICK + 3]
    np.testing.assert_array_equal(held, [res.log["p_cmd"][PAUSE_TICK, 0]] * 2)
    assert csv["p1_cmd_Pa"][PAUSE_TICK + 3] != held[0]


def test_no_pause_no_skip(ref):
    plant = PausingPlant(0.0)
    res = _run(plant, ref)
    assert res.completed and res.deadline_misses == 0 and not res.log["skipped"].any()
    assert len(plant.reads) == len(plant.sent) == N


def test_a_pause_longer_than_the_miss_allowance_vents_at_the_exact_tick(ref):
    """5.5 periods with 4 consecutive misses allowed: tick 10 late (1), 11-13 skipped (2-4):
    the trip is at tick 13 (t = 13 DT), 2.5 periods behind; vented, nothing sent after."""
    plant = PausingPlant(5.5 * DT)
    res = _run(plant, ref, misses=4)
    assert res.kind == "deadline" and res.t_trip == 13 * DT and res.deadline_misses == 4
    assert res.message.endswith("4 consecutive ticks missed the 15.6 ms deadline (last: skipped, 39.06 ms behind)")
    assert plant.actions[-1] == "vent" and plant.actions.count("vent") == 1
    assert len(plant.sent) == PAUSE_TICK + 1 and res.ticks == 14  # 11 run, 3 skipped rows
