"""Bounded logs for long runs: a windowed record keeps exactly the latest rows of the full one,
and the streamed CSV holds every row."""

from __future__ import annotations

import numpy as np
import pytest

from ocm.errors import DesignError
from ocm.records import BLOCK_ROWS, Records


def _rows(n):
    k = np.arange(n, dtype=float)
    return np.column_stack([k * 0.01, k, np.sin(k), np.cos(k), k ** 2])


@pytest.mark.parametrize("n", [0, 3, 7, 8, 23, BLOCK_ROWS + 5])
def test_window_keeps_the_latest_rows_in_order_and_the_csv_keeps_all(tmp_path, n):
    full, win = Records({"t": 0, "seq": 0, "v": 3}), Records({"t": 0, "seq": 0, "v": 3}, 8, tmp_path / "r.csv")
    data = _rows(n)
    for row in data:
        full.append(row.tolist())
        win.append(row.tolist())
    win.close()
    np.testing.assert_array_equal(full.matrix(), data)
    np.testing.assert_array_equal(win.matrix(), data[-8:] if n else data)
    a = win.arrays()
    assert a["v"].shape == (min(n, 8), 3) and a["t"].shape == (min(n, 8),)
    assert (full.total, win.total, len(win)) == (n, n, min(n, 8))
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0] == "t,seq,v_1,v_2,v_3" and len(lines) == n + 1
    if n:
        np.testing.assert_allclose(np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=1, ndmin=2), data,
                                   rtol=1e-8, atol=1e-12)


def test_window_must_be_a_positive_integer():
    with pytest.raises(DesignError, match="window"):
        Records({"t": 0}, 0)


def test_bounded_loop_log_and_truth_equal_the_tail_of_the_full_ones(tmp_path):
    """The same closed run twice, once keeping everything and once with windows of 40 and
    streamed CSVs: windows = last 40 rows of the full logs; the CSVs = the full logs."""
    from ocm.control.loop import run
    from ocm.control.openloop import OpenLoopController
    from ocm.control.reference import configuration_reference
    from ocm.twin.plant import DigitalTwin

    results = []
    for window in (None, 40):
        tw = DigitalTwin(seed=3, truth_window=window, truth_path=tmp_path / "truth.csv" if window else None)
        t = np.arange(150) * 0.01
        rest = tw.model.equilibrium(np.zeros(3)).su
        su = rest + np.clip(t / 1.0, 0, 1)[:, None] * np.array([0.01, 0.1, -0.05])
        ref = configuration_reference(tw.model, t, su, limits=tw.limits)
        res = run(tw, OpenLoopController(tw.limits, 0.01), ref, log_window=window,
                  log_path=tmp_path / "loop.csv" if window else None)
        tw.close()
        results.append((res, tw.truth))
    (full, full_truth), (short, short_truth) = results
    assert full.completed and short.completed and full.ticks == short.ticks == 150
    for k, v in full.log.items():
        if k == "compute_s":  # wall-clock time of each step: differs between the runs
            continue
        np.testing.assert_array_equal(short.log[k], v[-40:], err_msg=k)
    np.testing.assert_array_equal(short_truth.position, full_truth.position[-40:])
    loop_csv = np.loadtxt(tmp_path / "loop.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(loop_csv[:, 0], full.log["t"], atol=1e-9)
    np.testing.assert_allclose(loop_csv[:, 2:5], full.log["p_cmd"], rtol=1e-8)
    truth_csv = np.loadtxt(tmp_path / "truth.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(truth_csv[:, 7:10], full_truth.position, rtol=1e-8, atol=1e-12)


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _data_lines(path):
    return [ln for ln in path.read_text().splitlines()[1:]]


def test_csv_rows_reach_the_file_in_batches_of_rows_or_time_and_comments_at_once(tmp_path):
    """Injected clock (times in 2^-4 s steps, exact): rows wait until the 5th row or until
    0.25 s after the last batch, whichever first; a comment writes the pending rows and itself."""
    clock, path = _Clock(), tmp_path / "r.csv"
    rec = Records({"t": 0, "v": 2}, 10, path, flush_rows=5, flush_s=0.25, clock=clock)
    seen = []
    for k in range(12):
        if k == 7:
            clock.t = 0.1875  # 3/16 s after the batch at 0: not yet
        if k == 8:
            clock.t = 0.25  # exactly flush_s after it: this row goes out with the 3 before it
        rec.append([float(k), 2.0 * k, -1.0 * k])
        seen.append(len(_data_lines(path)))
    assert seen == [0, 0, 0, 0, 5, 5, 5, 5, 9, 9, 9, 9]
    rec.comment("fault: something\nhappened")
    lines = _data_lines(path)
    assert len(lines) == 13 and lines[-1] == "# fault: something happened"
    assert lines[11] == "11,22,-11"
    rec.append([12.0, 24.0, -12.0])
    rec.close()
    rec.close()
    assert _data_lines(path)[-1] == "12,24,-12" and rec.total == 13


def test_flush_settings_are_checked():
    for kw in ({"flush_rows": 0}, {"flush_rows": 2.0}, {"flush_s": 0.0}):
        with pytest.raises(DesignError, match="flush_rows"):
            Records({"t": 0}, 4, None, **kw)


def test_a_tripped_loop_ends_its_streamed_log_with_the_fault_line_after_every_row(tmp_path):
    """A NaN Hall voltage at tick 30 trips the loop: the CSV holds the 30 rows run, then the
    fault line with the loop's own message (written at once, not left in a batch)."""
    from ocm.control.loop import run
    from ocm.control.openloop import OpenLoopController
    from ocm.control.reference import configuration_reference
    from ocm.twin.plant import DigitalTwin

    class NanAt30(DigitalTwin):
        reads = 0

        def read(self):
            m = super().read()
            self.reads += 1
            if self.reads == 31:
                m.hall_V[1] = float("nan")
            return m

    tw = NanAt30(seed=3)
    t = np.arange(60) * 0.01
    su = np.repeat(tw.model.equilibrium(np.zeros(3)).su[None, :], len(t), axis=0)
    ref = configuration_reference(tw.model, t, su, limits=tw.limits)
    res = run(tw, OpenLoopController(tw.limits, 0.01), ref, log_window=8, log_path=tmp_path / "loop.csv")
    tw.close()
    assert res.status == "tripped" and res.kind == "sensor" and res.ticks == 30
    lines = _data_lines(tmp_path / "loop.csv")
    assert len(lines) == 31 and lines[-1] == "# fault: " + " ".join(res.message.split())  # one line
    assert float(lines[29].split(",")[0]) == pytest.approx(0.29, abs=1e-9)


def test_the_loop_freezes_what_existed_and_its_own_objects_do_not_grow_with_the_ticks(tmp_path):
    """What a full collection walks during a bounded run (the objects the collector tracks
    outside the frozen generation, counted after a collection) is the same at tick 350 as at
    tick 50: nothing kept per tick (a leak of one tracked object per tick would add 300).
    Everything that existed before the run is frozen meanwhile, and thawed when it returns."""
    import gc

    from ocm.control.loop import run
    from ocm.control.openloop import OpenLoopController
    from ocm.control.reference import configuration_reference
    from ocm.twin.plant import DigitalTwin

    class Counting(DigitalTwin):
        ticks, seen = 0, {}

        def wait_until(self, t):
            if self.ticks in (50, 350):
                gc.collect()
                self.seen[self.ticks] = (gc.get_freeze_count(), len(gc.get_objects()))
            self.ticks += 1
            super().wait_until(t)

    tw = Counting(seed=3, truth_window=50, truth_path=tmp_path / "truth.csv")
    t = np.arange(400) * 0.01
    rest = tw.model.equilibrium(np.zeros(3)).su
    su = rest + (0.5 - 0.5 * np.cos(2 * np.pi * t / 2.0))[:, None] * np.array([0.01, 0.1, -0.05])
    ref = configuration_reference(tw.model, t, su, limits=tw.limits)
    gc.collect()
    frozen_before, tracked_before = gc.get_freeze_count(), len(gc.get_objects())
    res = run(tw, OpenLoopController(tw.limits, 0.01), ref, log_window=50, log_path=tmp_path / "loop.csv")
    tw.close()
    assert res.completed and res.ticks == 400
    (frozen_50, tracked_50), (frozen_350, tracked_350) = tw.seen[50], tw.seen[350]
    assert frozen_50 == frozen_350 >= frozen_before + tracked_before - 100
    assert tracked_50 < tracked_before / 10
    assert abs(tracked_350 - tracked_50) < 100
    assert gc.get_freeze_count() == frozen_before
