"""Pictures of the full stack model: the deformed truss with bars coloured by strain, and
the comparison figures of docs/model.md section 9. Data are SI; axes label mm, kPa."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from ocm.plots.ticks import sparse_3d_ticks  # noqa: E402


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
    sparse_3d_ticks(ax)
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


def comparison(design, out_dir, pressures=(0.0, 10e3, 20e3, 30e3)) -> dict:
    """The per-layer and the full model side by side (docs/model.md section 9): writes
    ``stack_force_length.png``, ``stack_layer_heights.png``, ``stack_bending.png`` and
    ``stack_show.png`` into ``out_dir`` and returns the numbers quoted there (SI)."""
    from pathlib import Path

    from ocm.actuator import Actuator
    from ocm.stack import squirm_pressure
    from ocm.stack.solve import Stack

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    l0 = design.l0_m
    eps = np.linspace(design.strain_min, design.strain_max, 25)
    L = l0 * (1 + eps)
    act = Actuator(design)
    variants = {
        "full (ring creases, free rings)": dict(),
        "no ring creases, free rings": dict(ring_creases=False),
        "ring creases, rigid rings": dict(rings="rigid"),
        "per-layer freedom (rigid rings, no ring creases)": dict(ring_creases=False, rings="rigid"),
    }
    stacks = {k: Stack(design, **v) for k, v in variants.items()}

    def curve(st, P):
        lo = st.path(L[eps <= 0][::-1], P)[::-1]
        hi = st.path(L[eps > 0], P)
        return lo + hi

    states = {(k, P): curve(st, P) for k, st in stacks.items() for P in pressures}
    forces = {key: np.array([s.force for s in v]) for key, v in states.items()}
    per_layer = {P: act.axial(eps, P).force for P in pressures}
    numbers: dict = {"strain": eps.tolist()}
    styles = ["-", "--", "-.", ":"]
    curves = []
    for i, P in enumerate(pressures):
        c = plt.cm.viridis(i / max(len(pressures) - 1, 1))
        curves.append((f"per-layer x N, {P / 1e3:.0f} kPa", "k" + styles[i % 4], L, per_layer[P]))
        curves.append((f"full, {P / 1e3:.0f} kPa", styles[i % 4], L, forces[("full (ring creases, free rings)", P)]))
        del c
    force_curves(curves, out_dir / "stack_force_length.png", f"F_A(l): per-layer model vs full stack ({design.name})")
    key_full, key_eq = "full (ring creases, free rings)", "per-layer freedom (rigid rings, no ring creases)"
    numbers["equivalence_max_rel_error"] = {
        str(P): float(np.max(np.abs(forces[(key_eq, P)] - per_layer[P])) / np.max(np.abs(per_layer[P])))
        for P in pressures
    }
    numbers["force_at_strain"] = {
        k: {str(P): {f"{e:+.2f}": float(f) for e, f in zip(eps[[0, 6, 18, 24]], forces[(k, P)][[0, 6, 18, 24]])}
            for P in pressures} for k in variants
    }
    numbers["per_layer_force_at_strain"] = {
        str(P): {f"{e:+.2f}": float(f) for e, f in zip(eps[[0, 6, 18, 24]], per_layer[P][[0, 6, 18, 24]])}
        for P in pressures
    }
    # layer-height profiles
    profiles = []
    full = stacks[key_full]
    for P in (pressures[0], pressures[-1]):
        for j in (0, 6, 12, 24):
            s = states[(key_full, P)][j]
            profiles.append((f"l = {s.length * 1e3:.0f} mm, {P / 1e3:.0f} kPa", s.heights))
    layer_profiles(profiles, out_dir / "stack_layer_heights.png", "layer heights, full model (plates at both ends)")
    numbers["height_ratio_end_to_middle"] = {
        str(P): {f"{eps[j]:+.2f}": float(h[0] / h[design.N // 2])
                 for j in (0, 6, 18, 24) for h in [states[(key_full, P)][j].heights]} for P in pressures
    }
    # force carried by the shared-ring creases, stability
    numbers["ring_crease_share"] = {
        str(P): {f"{eps[j]:+.2f}": float(full.force_parts(states[(key_full, P)][j])["ring_creases"]
                                         / states[(key_full, P)][j].force) for j in (0, 6, 18, 24)}
        for P in pressures
    }
    numbers["smallest_eigenvalue_N_per_m"] = {
        k: {str(P): {f"{eps[j]:+.2f}": stacks[k].stability(states[(k, P)][j]) for j in (0, 12, 24)} for P in pressures}
        for k in (key_full, "no ring creases, free rings", key_eq)
    }
    squirm = squirm_pressure(full, l0, pressures[-1], resolution_Pa=pressures[-1] / 2**30)
    if squirm is not None:
        numbers["squirm_pressure_at_l0_Pa"] = squirm
    # bending: moment and backbone length, P = 0
    phis = np.linspace(0.0, 0.5 * full.phi_max(l0), 11)
    bent = full.bend(phis, l0, 0.0)
    bent_nc = stacks["no ring creases, free rings"].bend(phis, l0, 0.0)
    pl = act.bend(phis, l0, 0.0)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    a1.plot(phis, pl.moment, "k--", label="per-layer M = dPi/dphi at fixed s")
    a1.plot(phis, [s.dpi_dphi for s in bent], "o-", ms=3, label="full, ring creases: dPi/dphi")
    a1.plot(phis, [s.moment for s in bent], "x:", ms=4, label="full, ring creases: plate reaction moment")
    a1.plot(phis, [s.dpi_dphi for s in bent_nc], "s-", ms=3, label="full, no ring creases: dPi/dphi")
    a1.set(xlabel="phi (rad)", ylabel="moment (N m)", title=f"bending at s = {l0 * 1e3:.0f} mm, P = 0")
    a1.legend(fontsize=7)
    a2.plot(phis, (np.array([s.s for s in bent]) - l0) * 1e3, "o-", ms=3, label="full, ring creases")
    a2.plot(phis, (np.array([s.s for s in bent_nc]) - l0) * 1e3, "s-", ms=3, label="full, no ring creases")
    a2.axhline(0, color="k", ls="--", lw=0.8, label="per-layer (s held)")
    a2.set(xlabel="phi (rad)", ylabel="s - l (mm)", title="backbone length through the ring centres")
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "stack_bending.png", dpi=120)
    plt.close(fig)
    six = design.replace(l0_m=0.006 * design.N)  # the paper's s check is quoted at l0/N = 6 mm
    st6 = Stack(six)
    phis6 = np.linspace(0.0, 0.5 * st6.phi_max(six.l0_m), 11)
    numbers["bending"] = {
        "phi_rad": phis.tolist(),
        "dpi_dphi_full_Nm": [s.dpi_dphi for s in bent],
        "moment_reaction_full_Nm": [s.moment for s in bent],
        "dpi_dphi_no_ring_creases_Nm": [s.dpi_dphi for s in bent_nc],
        "moment_per_layer_Nm": pl.moment.tolist(),
        "s_full_m": [s.s for s in bent],
        "max_s_deviation_l0_per_N_6mm_m": max(abs(s.s - six.l0_m) for s in st6.bend(phis6, six.l0_m, 0.0)),
    }
    show_state(states[(key_full, pressures[-1])][6], full.mesh, out_dir / "stack_show.png")
    return numbers
