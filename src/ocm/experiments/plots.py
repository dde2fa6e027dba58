"""Figures of the experiments, after the paper's Fig. 7 (PNG). Data come in SI; axes are
labelled in mm, kPa, N, rad as they say."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STYLE = {"open_loop": dict(color="tab:orange", label="open loop (OL)"),
         "closed_loop": dict(color="tab:blue", label="closed loop (CL)")}


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def trajectory(path, shape, ref, runs, start):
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
    _save(fig, path)


def z_and_pressures(path, shape, ref, runs):
    """z against time (Fig. 7D) and the pressure commands."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a1.plot(ref.t, ref.position[:, 2] * 1e3, "k--", lw=1, label="reference")
    for name, r in runs.items():
        t = r.log["t"]
        a1.plot(t, r.position[:, 2] * 1e3, lw=1, **STYLE[name])
        for j, ls in enumerate(("-", "--", ":")):
            a2.plot(t, r.log["p_cmd"][:, j] / 1e3, ls, color=STYLE[name]["color"], lw=0.8,
                    label=f"{name} P{j + 1}" if name == "closed_loop" or j == 0 else None)
    a1.set(ylabel="z (mm)", title=f"{shape}: z of the tool point (Fig. 7D)")
    a2.set(xlabel="t (s)", ylabel="pressure command (kPa)")
    a1.legend(fontsize=7)
    a2.legend(fontsize=7, ncol=2)
    _save(fig, path)


def points(path, ref, runs, targets, windows):
    """Targets and paths (Fig. 7E, x-y and x-z) and the three axes against time (Fig. 7F)."""
    fig = plt.figure(figsize=(10, 6.5))
    gs = fig.add_gridspec(2, 6)
    ax1, ax2 = fig.add_subplot(gs[0, :3]), fig.add_subplot(gs[0, 3:])
    for name, r in runs.items():
        ax1.plot(r.position[:, 0] * 1e3, r.position[:, 1] * 1e3, lw=0.8, **STYLE[name])
        ax2.plot(r.position[:, 0] * 1e3, r.position[:, 2] * 1e3, lw=0.8, **STYLE[name])
    for ax, (i, j) in ((ax1, (0, 1)), (ax2, (0, 2))):
        ax.scatter(targets[:, i] * 1e3, targets[:, j] * 1e3, s=60, facecolors="none", edgecolors="r", label="targets")
        for k, p in enumerate(targets):
            ax.annotate(str(k + 1), (p[i] * 1e3, p[j] * 1e3), fontsize=7)
    ax1.set(xlabel="x (mm)", ylabel="y (mm)", title="10 targets, 250 g payload (Fig. 7E)")
    ax2.set(xlabel="x (mm)", ylabel="z (mm)")
    ax1.legend(fontsize=7)
    for a, lab in enumerate("xyz"):
        ax = fig.add_subplot(gs[1, 2 * a:2 * a + 2])
        ax.plot(ref.t, ref.position[:, a] * 1e3, "k--", lw=0.8, label="target")
        for name, r in runs.items():
            ax.plot(r.log["t"], r.position[:, a] * 1e3, lw=0.8, **STYLE[name])
        for w in windows:
            ax.axvline(ref.t[w], color="0.85", lw=0.5)
        ax.set(xlabel="t (s)", ylabel=f"{lab} (mm)", title=f"{lab} (Fig. 7F)")
    _save(fig, path)


def load_ramp(path, ref, runs, angle_error, force, t_ramp):
    """Pressures (Fig. 7H), orientation error (Fig. 7I) and estimated vs true tool force."""
    fig, (a1, a2, a3) = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for name, r in runs.items():
        t = r.log["t"]
        for j, ls in enumerate(("-", "--", ":")):
            a1.plot(t, r.log["p_cmd"][:, j] / 1e3, ls, color=STYLE[name]["color"], lw=0.8,
                    label=f"{name} P{j + 1}")
        a2.plot(t, angle_error[name], lw=0.9, **STYLE[name])
    for label, (t, w) in force.items():
        a3.plot(t, w, lw=0.9, label=label)
    for ax in (a1, a2, a3):
        for tr in t_ramp:
            ax.axvline(tr, color="0.7", lw=0.6)
    a1.set(ylabel="pressure (kPa)", title="orientation holding under a rising load (Fig. 7G-I)")
    a2.set(ylabel="orientation error e_q (rad)")
    a3.set(xlabel="t (s)", ylabel="tool force along gravity (N)")
    a1.legend(fontsize=6, ncol=2)
    a2.legend(fontsize=7)
    a3.legend(fontsize=7)
    _save(fig, path)


def rom(path, model_xyz, measured_xyz, error):
    """Workspace: model estimate against measured points, coloured by the error (Fig. 7A)."""
    fig = plt.figure(figsize=(10, 4.5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    sc = ax.scatter(measured_xyz[:, 0] * 1e3, measured_xyz[:, 1] * 1e3, measured_xyz[:, 2] * 1e3, c=error * 1e3,
                    s=3, cmap="viridis")
    ax.set(xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)", title="measured tool points (Fig. 7A)")
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # fewer ticks: the labels of a 3-D panel crowd
        axis.set_major_locator(plt.MaxNLocator(5))
    fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.15, label="|X - X_hat| (mm)")  # clear of the z ticks
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.scatter(model_xyz[:, 0] * 1e3, model_xyz[:, 2] * 1e3, s=2, color="0.6", label="model FK (X)")
    ax2.scatter(measured_xyz[:, 0] * 1e3, measured_xyz[:, 2] * 1e3, s=2, color="tab:blue", label="measured (X_hat)")
    ax2.set(xlabel="x (mm)", ylabel="z (mm)", title="x-z projection")
    ax2.legend(fontsize=7, markerscale=4)
    _save(fig, path)
