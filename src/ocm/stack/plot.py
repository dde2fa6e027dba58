"""Pictures of the full stack model: the deformed truss with bars coloured by strain, and
the comparison figures of docs/stack.md. Data are SI; axes label mm, kPa."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402


def show_state(state, mesh, path, title: str | None = None) -> None:
    """3-D picture of a solved state: translucent facets, bars coloured by their strain
    (l - l0)/l0 on a diverging scale centred on zero; writes a PNG to ``path``."""
    X = state.X * 1e3
    fig = plt.figure(figsize=(6, 7))
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(X[mesh.facets], facecolor="0.85", edgecolor="none", alpha=0.35))
    strain = state.bar_strain
    lim = max(float(np.max(np.abs(strain))), 1e-9)
    norm = plt.Normalize(-lim, lim)
    lines = Line3DCollection(X[mesh.bars], colors=plt.cm.coolwarm(norm(strain)), linewidths=1.6)
    ax.add_collection3d(lines)
    span = np.ptp(X, axis=0).max() / 2
    mid = (X.max(axis=0) + X.min(axis=0)) / 2
    ax.set(xlim=(mid[0] - span, mid[0] + span), ylim=(mid[1] - span, mid[1] + span),
           zlim=(mid[2] - span, mid[2] + span), xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
    ax.set_box_aspect((1, 1, 1))
    sm = plt.cm.ScalarMappable(norm=norm, cmap="coolwarm")
    fig.colorbar(sm, ax=ax, shrink=0.6, label="bar strain (l - l0)/l0")
    ax.set_title(title or (f"l = {state.length * 1e3:.2f} mm, P = {state.pressure / 1e3:.1f} kPa, "
                           f"phi = {state.phi:.3f} rad, F = {state.force:.3f} N"), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def force_curves(curves, path, title: str) -> None:
    """``curves``: list of (label, style, lengths (m), forces (N)); one figure, lengths in mm."""
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for label, style, lengths, force in curves:
        ax.plot(np.asarray(lengths) * 1e3, force, style, label=label, lw=1.3, ms=3)
    ax.set(xlabel="length l (mm)", ylabel="axial force F_A (N), push positive", title=title)
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def layer_profiles(profiles, path, title: str) -> None:
    """``profiles``: list of (label, heights (N,) m); layer heights against layer index."""
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for label, h in profiles:
        ax.plot(np.arange(1, len(h) + 1), np.asarray(h) * 1e3, "o-", label=label, ms=3)
    ax.set(xlabel="layer (1 = base)", ylabel="layer height (mm)", title=title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
