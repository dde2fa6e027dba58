"""Tick density of 3-D panels. matplotlib's default labels a 40 mm cylinder every 5 mm, and on a
3-D panel those labels run together ("-20-15-10-5"); at most ``n`` ticks per axis keeps them apart."""

from __future__ import annotations

from matplotlib.ticker import MaxNLocator


def sparse_3d_ticks(ax, n: int = 5) -> None:
    """At most ``n`` major ticks on each axis of the 3-D axes ``ax``."""
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(n))
