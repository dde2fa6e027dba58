"""Actuator figures: force-strain (Fig. 6C), moment-angle (Fig. 6D), volume change during
bending (Fig. 3B), backbone length during bending (Fig. 3C), 3-D picture of the cylinder.

Plots label human units (mm, kPa, deg where said); the data passed in are SI.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from ocm.plots.ticks import sparse_3d_ticks  # noqa: E402


def _family(ax, values, curves, label, fmt):
    """Curves coloured by a parameter, with a colour bar for it instead of a legend (a legend
    of 12-16 entries covers the curves). ``curves``: (x, y) per value."""
    norm = plt.Normalize(min(values), max(values))
    cmap = plt.cm.viridis
    for v, (x, y) in zip(values, curves):
        ax.plot(x, y, color=cmap(norm(v)), lw=1.1)
    bar = ax.figure.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, pad=0.02)
    bar.set_label(label)
    bar.ax.yaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: fmt(v)))


def axial_curves(strain, pressures, force, path, title="F_A(eps, P), Fig. 6C"):
    """force (len(pressures), len(strain)) in N."""
    fig, ax = plt.subplots(figsize=(6.4, 4.5))
    _family(ax, [p / 1e3 for p in pressures], [(strain, f) for f in force], "pressure P (kPa)", lambda v: f"{v:g}")
    ax.set(xlabel="strain eps", ylabel="axial force F_A (N), push positive", title=title)
    ax.axhline(0, color="k", lw=0.5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def bending_curves(curves, path):
    """curves: list of (strain0, phi_rad array, moment_Nm array)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.5))
    _family(ax, [c[0] for c in curves], [(phi, m) for _, phi, m in curves], "initial strain eps0",
            lambda v: f"{v:+.1f}")
    ax.set(xlabel="bending angle phi (rad)", ylabel="moment M (N m)", title="F_B(phi, s), Fig. 6D (P = 0)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def volume_curves(curves, path):
    """curves: list of (strain0, psi_rad array (per layer), dV m^3 array (per layer))."""
    fig, ax = plt.subplots(figsize=(6.4, 4.5))
    _family(ax, [c[0] for c in curves], [(psi, dv * 1e9) for _, psi, dv in curves], "initial strain eps0",
            lambda v: f"{v:+.1f}")
    ax.set(xlabel="bending angle per layer phi/N (rad)", ylabel="volume change per layer (mm^3)",
           title="Volume change at constant backbone length, Fig. 3B")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def backbone_curve(h, s_layer, path):
    """How far the arc length of a layer bent to its limit, chord height h held, departs from h
    (both m): the paper's assumption s = l0 (Fig. 3C), as a deviation in micrometres."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    dev = (s_layer - h) * 1e6
    ax.plot(h * 1e3, dev, label="s/N - l0/N at the largest bend (chord held)")
    ax.axhline(0, color="k", lw=0.6, label="s = l0 (the paper's assumption)")
    k = int(np.argmax(np.abs(dev)))
    ax.annotate(f"max {dev[k]:.1f} um ({100 * dev[k] / (h[k] * 1e6):.2f} % of l0/N)", (h[k] * 1e3, dev[k]),
                xytext=(0.35, 0.6), textcoords="axes fraction", fontsize=8, arrowprops=dict(arrowstyle="->", lw=0.6))
    ax.set(xlabel="layer height before bending l0/N (mm)", ylabel="backbone deviation s/N - l0/N (um)",
           title="Backbone length during bending, Fig. 3C")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def cylinder(points, facets, path, title=""):
    """3-D picture: points (N, 3) in m, facets (F, 3) indices."""
    fig = plt.figure(figsize=(5, 6))
    ax = fig.add_subplot(projection="3d")
    mm = points * 1e3
    poly = Poly3DCollection(mm[facets], facecolor="#9ecae1", edgecolor="#08306b", linewidths=0.3, alpha=0.85)
    ax.add_collection3d(poly)
    lo, hi = mm.min(0), mm.max(0)
    centre, span = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set(xlim=(centre[0] - span, centre[0] + span), ylim=(centre[1] - span, centre[1] + span),
           zlim=(centre[2] - span, centre[2] + span), xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)", title=title)
    ax.set_box_aspect(None, zoom=0.9)
    sparse_3d_ticks(ax)
    fig.savefig(path, dpi=120, bbox_inches="tight", pad_inches=0.25)  # the 3-D axes' z label outside the axes box
    plt.close(fig)
