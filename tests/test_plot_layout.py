"""Figure layouts, measured on the drawn figure: 3-D panels with few enough ticks that their labels
do not run together, no legend over the data. Each plotting function draws and saves; its figure is caught at ``plt.close``."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest


@pytest.fixture
def figures(monkeypatch):
    """The figures the code under test closes (kept open, then closed here)."""
    caught: list = []
    monkeypatch.setattr(plt, "close", lambda fig=None: caught.append(fig))
    yield caught
    monkeypatch.undo()
    for fig in caught:
        plt.close(fig)


def _ticks_in_view(axis, lo, hi):
    return [v for v in axis.get_major_locator()() if lo - 1e-9 <= v <= hi + 1e-9]


def _legends_clear_of_their_axes(fig, renderer):
    legends = [(ax, ax.get_legend()) for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    for ax, leg in legends:
        assert not leg.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer)), ax.get_title()


def test_the_cylinders_3d_tick_labels_do_not_run_together(figures, tmp_path):
    from ocm.actuator import Actuator, surface
    from ocm.design import PAPER
    from ocm.plots.actuator import cylinder

    act = Actuator(PAPER)
    cylinder(*surface(act, 0.0, PAPER.l0_m, 0.0), tmp_path / "c.png")  # 40 mm wide: labels every 5 mm ran together
    ax = figures[-1].axes[0]
    for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim()), (ax.zaxis, ax.get_zlim())):
        assert 3 <= len(_ticks_in_view(axis, *lim)) <= 6, axis  # 9 labels on 40 mm, 5 mm apart, ran together


def test_the_simulate_and_rom_legends_are_off_the_data(figures, tmp_path):
    from ocm.experiments.plots import rom
    from ocm.twin.simulate import plot, simulate

    plot(simulate("paper_fit", (15e3, 5e3, 0.0), 0.3), tmp_path / "t.png")
    rng = np.random.default_rng(0)
    X = rng.uniform(-0.08, 0.08, (300, 3)) + [0, 0, -0.22]
    rom(tmp_path / "rom.png", X, X + rng.normal(0, 1e-3, X.shape), np.full(len(X), 1e-3))
    for fig in figures:
        _legends_clear_of_their_axes(fig, fig.canvas.get_renderer())
