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
