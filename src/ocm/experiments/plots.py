"""Figures of the experiments, after the paper's Fig. 7 (PNG). Data come in SI; axes are
labelled in mm, kPa, N, rad as they say."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ocm.plots.ticks import sparse_3d_ticks  # noqa: E402

STYLE = {"open_loop": dict(color="tab:orange", label="open loop (OL)"),
         "closed_loop": dict(color="tab:blue", label="closed loop (CL)")}


def _save(fig, path, rect=None, source=None):
    """Lay out and write ``fig``; ``source`` (the plant that produced the data, e.g. "digital twin
    (stack truth, seed 0)") goes in a line of its own above the panels, so every figure names its truth."""
    if source:
        fig.suptitle(f"plant: {source}", fontsize=8, color="0.3")
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def trajectory(path, shape, ref, runs, start, source=None):
    """x-y path of reference, OL and CL (Fig. 7B/C)."""
    fig, ax = plt.subplots(figsize=(5.2, 5))
    ax.plot(ref.position[start:, 0] * 1e3, ref.position[start:, 1] * 1e3, "k--", lw=1.2, label="reference")
    for name, r in runs.items():
        n = r.log["t"].size
        if n > start:
            ax.plot(r.position[start:n, 0] * 1e3, r.position[start:n, 1] * 1e3, lw=1, **STYLE[name])
    ax.set(xlabel="x (mm)", ylabel="y (mm)", title=f"{shape} on z = {ref.position[start, 2] * 1e3:.0f} mm (Fig. 7B/C)",
           aspect="equal")
    ax.legend(fontsize=8)
    _save(fig, path, source=source)


CHANNELS = ("-", "--", ":")  # line style of pressure P1, P2, P3


def _pressure_legend(ax, names, saturation=False):
    """One legend for pressure panels: colour = controller, line style = channel (all six lines
    named by two short lists instead of six entries), and the shading of saturated ticks."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [Line2D([], [], color=STYLE[n]["color"], label=STYLE[n]["label"]) for n in names]
    handles += [Line2D([], [], color="k", ls=ls, lw=0.8, label=f"P{j + 1}") for j, ls in enumerate(CHANNELS)]
    if saturation:
        handles.append(Patch(color=STYLE["closed_loop"]["color"], alpha=0.15, label="CL saturated"))
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def _pressures(ax, runs):
    for name, r in runs.items():
        for j, ls in enumerate(CHANNELS):
            ax.plot(r.log["t"], r.log["p_cmd"][:, j] / 1e3, ls, color=STYLE[name]["color"], lw=0.8)


def _shade_saturated(ax, r):
    """Shade the ticks where the closed loop saturated (pressures or correction at a limit)."""
    t, sat = r.log["t"], r.log["saturated"].astype(bool)
    if t.size and sat.any():
        ax.fill_between(t, 0, 1, where=sat, transform=ax.get_xaxis_transform(), color=STYLE["closed_loop"]["color"],
                        alpha=0.15, lw=0)
    return bool(sat.any())


def z_and_pressures(path, shape, ref, runs, source=None):
    """z against time (Fig. 7D) and the pressure commands."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.4), sharex=True)
    a1.plot(ref.t, ref.position[:, 2] * 1e3, "k--", lw=1, label="reference")
    for name, r in runs.items():
        a1.plot(r.log["t"], r.position[:, 2] * 1e3, lw=1, **STYLE[name])
    _pressures(a2, runs)
    a1.set(ylabel="z (mm)", title=f"{shape}: z of the tool point (Fig. 7D)")
    a2.set(xlabel="t (s)", ylabel="pressure command (kPa)")
    a1.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    _pressure_legend(a2, list(runs))
    _save(fig, path, source=source)


def points(path, ref, runs, targets, windows, source=None):
    """Targets and paths (Fig. 7E, x-y and x-z) and the three axes against time (Fig. 7F)."""
    fig = plt.figure(figsize=(10, 7))
    gs = fig.add_gridspec(2, 6)
    ax1, ax2 = fig.add_subplot(gs[0, :3]), fig.add_subplot(gs[0, 3:])
    for name, r in runs.items():
        ax1.plot(r.position[:, 0] * 1e3, r.position[:, 1] * 1e3, lw=0.8, **STYLE[name])
        ax2.plot(r.position[:, 0] * 1e3, r.position[:, 2] * 1e3, lw=0.8, **STYLE[name])
    for ax, (i, j) in ((ax1, (0, 1)), (ax2, (0, 2))):
        ax.scatter(targets[:, i] * 1e3, targets[:, j] * 1e3, s=60, facecolors="none", edgecolors="r", zorder=3,
                   label="targets")
        _number(ax, targets[:, i] * 1e3, targets[:, j] * 1e3)
    ax1.set(xlabel="x (mm)", ylabel="y (mm)", title=f"{len(targets)} targets, 250 g payload (Fig. 7E)")
    ax2.set(xlabel="x (mm)", ylabel="z (mm)", title="x-z")
    ax1.legend(fontsize=7)
    for a, lab in enumerate("xyz"):
        ax = fig.add_subplot(gs[1, 2 * a:2 * a + 2])
        ax.plot(ref.t, ref.position[:, a] * 1e3, "k--", lw=0.8, label="target")
        for name, r in runs.items():
            ax.plot(r.log["t"], r.position[:, a] * 1e3, lw=0.8, **STYLE[name])
        for w in windows:
            ax.axvline(ref.t[w], color="0.85", lw=0.5)
        ax.set(xlabel="t (s)", ylabel=f"{lab} (mm)", title=f"{lab} (Fig. 7F)")
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=8, frameon=False)
    _save(fig, path, rect=(0, 0.04, 1, 1), source=source)


def _number(ax, x, y):
    """Number the targets 1..n beside their circles, each label pushed away from the nearest other
    target (so close targets do not print their numbers on top of each other)."""
    import numpy as np

    span = np.hypot(np.ptp(x), np.ptp(y)) or 1.0
    for k in range(len(x)):
        d = np.hypot(x - x[k], y - y[k])
        d[k] = np.inf
        n = int(np.argmin(d))
        away = np.array([x[k] - x[n], y[k] - y[n]]) if np.isfinite(d[n]) and d[n] < 0.15 * span else np.ones(2)
        away = away / (np.hypot(*away) or 1.0)
        ax.annotate(str(k + 1), (x[k], y[k]), xytext=tuple(10 * away), textcoords="offset points", fontsize=7,
                    ha="center", va="center", color="r", zorder=4,
                    bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8))


def load_ramp(path, ref, runs, angle_error, force, t_ramp, source=None):
    """Pressures (Fig. 7H), orientation error (Fig. 7I) and estimated vs true tool force; the
    ramp's start and end as grey lines, the closed loop's saturated ticks shaded. The first half of
    the settling time before the ramp (the step onto the target) is left out of the error and
    force axes' limits, and the panels say so."""
    import numpy as np

    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(8.5, 8), sharex=True)
    _pressures(a1, runs)
    saturated = _shade_saturated(a1, runs["closed_loop"]) if "closed_loop" in runs else False
    for name, r in runs.items():
        a2.plot(r.log["t"], angle_error[name], lw=0.9, **STYLE[name])
    truth = {k: v for k, v in force.items() if k == "true load"}
    for label, (t, w) in force.items():
        if label not in truth:
            style = STYLE.get(label.split(", ")[-1], {})
            a3.plot(t, w, lw=0.9, color=style.get("color"), label=f"estimate, {style.get('label', label)}")
    for label, (t, w) in truth.items():  # on top: the estimates must not hide it
        a3.plot(t, w, "k--", lw=1.4, label=label, zorder=5)
    for ax in (a1, a2, a3):
        for tr in t_ramp:
            ax.axvline(tr, color="0.6", lw=0.6)
    t0 = min(float(r.log["t"][0]) for r in runs.values() if r.log["t"].size)
    shown = t0 + 0.5 * (t_ramp[0] - t0)
    for ax, series in ((a2, [(r.log["t"], angle_error[n]) for n, r in runs.items()]), (a3, list(force.values()))):
        late = np.concatenate([np.asarray(v)[np.asarray(t) >= shown] for t, v in series if len(t)])
        if late.size:
            ax.set_title(f"axis limits from t = {shown:.1f} s on (the start-up step is clipped)", fontsize=7,
                         loc="right", color="0.4")
            lo, hi = float(late.min()), float(late.max())
            pad = 0.08 * (hi - lo or abs(hi) or 1.0)
            ax.set_ylim(lo - pad, hi + pad)
    a1.set(ylabel="pressure command (kPa)",
           title="orientation holding under a rising load (Fig. 7G-I); grey lines: the ramp's start and end")
    a2.set(ylabel="orientation error e_q (rad)")
    a3.set(xlabel="t (s)", ylabel="tool force along gravity (N)")
    _pressure_legend(a1, list(runs), saturated)
    a2.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    a3.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    _save(fig, path, source=source)


def rom(path, model_xyz, measured_xyz, error, source=None):
    """Workspace: model estimate against measured points, coloured by the error (Fig. 7A)."""
    fig = plt.figure(figsize=(10, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    sc = ax.scatter(measured_xyz[:, 0] * 1e3, measured_xyz[:, 1] * 1e3, measured_xyz[:, 2] * 1e3, c=error * 1e3,
                    s=3, cmap="viridis")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)", title="measured tool points (Fig. 7A)")
    sparse_3d_ticks(ax)
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.15, label="|X - X_hat| (mm)")  # clear of the z ticks
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.scatter(model_xyz[:, 0] * 1e3, model_xyz[:, 2] * 1e3, s=2, color="0.6", label="model FK (X)")
    ax2.scatter(measured_xyz[:, 0] * 1e3, measured_xyz[:, 2] * 1e3, s=2, color="tab:blue", label="measured (X_hat)")
    ax2.set(xlabel="x (mm)", ylabel="z (mm)", title="x-z projection")
    ax2.legend(fontsize=7, markerscale=4, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2,
               frameon=False)  # below the panel: inside, it covered points
    _save(fig, path, source=source)
