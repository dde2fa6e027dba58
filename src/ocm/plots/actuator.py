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


def _colours(k):
    return plt.cm.viridis(np.linspace(0, 1, k))


def axial_curves(strain, pressures, force, path, title="F_A(eps, P), Fig. 6C"):
    """force (len(pressures), len(strain)) in N."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for c, p, f in zip(_colours(len(pressures)), pressures, force):
        ax.plot(strain, f, color=c, label=f"{p / 1e3:.0f} kPa")
    ax.set(xlabel="strain eps", ylabel="axial force F_A (N), push positive", title=title)
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(ncol=2, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def bending_curves(curves, path):
    """curves: list of (strain0, phi_rad array, moment_Nm array)."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for c, (e0, phi, m) in zip(_colours(len(curves)), curves):
        ax.plot(phi, m, color=c, label=f"eps0 = {e0:+.2f}")
    ax.set(xlabel="bending angle phi (rad)", ylabel="moment M (N m)", title="F_B(phi, s), Fig. 6D (P = 0)")
    ax.legend(ncol=2, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def volume_curves(curves, path):
    """curves: list of (strain0, psi_rad array (per layer), dV m^3 array (per layer))."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for c, (e0, psi, dv) in zip(_colours(len(curves)), curves):
        ax.plot(psi, dv * 1e9, color=c, label=f"eps0 = {e0:+.2f}")
    ax.set(xlabel="bending angle per layer phi/N (rad)", ylabel="volume change per layer (mm^3)",
           title="Volume change at constant backbone length, Fig. 3B")
    ax.legend(ncol=2, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def backbone_curve(h, s_layer, path):
    """Arc length of a layer bent to its limit while its chord height h is held (both m)."""
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(h * 1e3, s_layer * 1e3, label="s/N at the largest bend (chord held)")
    ax.plot(h * 1e3, h * 1e3, "k--", lw=0.8, label="s/N = l0/N")
    ax.set(xlabel="layer height before bending l0/N (mm)", ylabel="backbone length per layer s/N (mm)",
           title=f"Backbone length during bending, Fig. 3C (max deviation {np.max(s_layer - h) * 1e3:.3f} mm)")
    ax.legend()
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
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
