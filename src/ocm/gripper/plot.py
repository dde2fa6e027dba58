"""Gripper figures: fingertip path against pressure, and a grasp (side view, force and holdable
mass against pressure). Axes in mm, kPa, N and g (labelled)."""

from __future__ import annotations

import numpy as np

from ocm.gripper.grasp import Gripper


def _legend(ax1, ax2, **where) -> None:
    """One legend on ``ax1`` for the curves of ``ax1`` and of its twin ``ax2``; ``where``: matplotlib's
    ``loc`` and its options."""
    h1, l1 = ax1.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax1.legend(h1 + h2, l1 + l2, fontsize=8, **where)


def _finger_polyline(g: Gripper, phi: float, side: float, n: int = 30):
    """Held (inner) side of one finger in its bending plane: (radial, z) points (m); ``side`` = +1
    for the finger at +x, -1 for its mirror image in the side view."""
    f, t = g.finger, np.linspace(0.0, 1.0, n)
    r0 = f.r_base - f.R
    if phi == 0:
        r, z = np.full(n, r0), t * g.design.l0_m
    else:
        radius = f.pose(phi).tip_z / np.sin(phi)  # rho - R: the circle through the inner corners
        r, z = r0 - radius * (1 - np.cos(t * phi)), radius * np.sin(t * phi)
    return side * r * 1e3, z * 1e3


def plot_info(g: Gripper, path, pressures=None) -> None:
    import matplotlib.pyplot as plt

    P = np.linspace(0.0, g.config.pressure_max_Pa, 9) if pressures is None else np.asarray(pressures)
    rows = g.tip_path(P)
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for i, row in enumerate(rows):
        c = cmap(i / max(1, len(rows) - 1))
        for side in (1.0, -1.0):
            x, z = _finger_polyline(g, row["phi_rad"], side)
            ax0.plot(x, -z, color=c, lw=1.5, label=f"{row['pressure_Pa'] / 1e3:.0f} kPa" if side > 0 else None)
    ax0.axvline(0.0, color="0.6", lw=0.8, ls=":")
    ax0.set_xlabel("radial position (mm)")
    ax0.set_ylabel("height, palm at 0 (mm)")
    ax0.set_title("held side of a finger and its mirror image (side view)")
    ax0.set_aspect("equal")
    ax0.set_ylim(-g.design.l0_m * 1e3 - 3, 30)
    ax0.legend(fontsize=7, loc="upper center", ncol=3, title="pressure", title_fontsize=7)
    p_kpa = [r["pressure_Pa"] / 1e3 for r in rows]
    ax1.plot(p_kpa, [r["tip_radial_m"] * 1e3 for r in rows], "o-", label="fingertip radius (mm)")
    ax1.plot(p_kpa, [r["tip_z_m"] * 1e3 for r in rows], "s-", label="fingertip depth (mm)")
    ax1.set_xlabel("pressure (kPa)")
    ax1.set_ylabel("mm")
    ax2 = ax1.twinx()
    ax2.plot(p_kpa, [r["phi_rad"] for r in rows], "^--", color="C3", label="bending angle (rad)")
    ax2.set_ylabel("bending angle (rad)", color="C3")
    _legend(ax1, ax2, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=3, frameon=False)  # inside, it hid points
    ax1.set_title(f"free fingertip against pressure ({g.design.name})")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_grasp(g: Gripper, result: dict, path, n: int = 25) -> None:
    import matplotlib.pyplot as plt

    phi_c = result["contact_angle_rad"]
    mu, m = result["object"]["friction"], result["object"]["mass_kg"]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
    for side in (1.0, -1.0):
        x, z = _finger_polyline(g, phi_c, side)
        ax0.plot(x, -z, color="C0", lw=2, label="finger (held side)" if side > 0 else None)
    D = result["object"]["diameter_m"] * 1e3
    zc = result["object"]["centre_m"][2] * 1e3
    ax0.add_patch(plt.Circle((0.0, -zc), D / 2, fill=False, color="C1", lw=1.5, label="object"))
    c = result["contacts"][0]
    p, f = np.array(c["point_m"]) * 1e3, np.array(c["force_N"])
    scale = 10.0 / max(np.linalg.norm(f), 1e-12)  # mm per N: a 10 mm arrow
    ax0.annotate("", xy=(p[0] + f[0] * scale, -p[2] - f[2] * scale), xytext=(p[0], -p[2]),
                 arrowprops=dict(arrowstyle="->", color="C3", lw=1.5))
    ax0.plot([], [], color="C3", label=f"contact force on the object, {np.linalg.norm(f):.3g} N")
    ax0.set_aspect("equal")
    ax0.set_xlabel("x (mm)")
    ax0.set_ylabel("height, palm at 0 (mm)")
    ax0.set_title(f"{result['object']['shape']} {D:.1f} mm at {result['pressure_Pa'] / 1e3:.2f} kPa")
    ax0.legend(fontsize=7, loc="upper center")
    P = np.linspace(result["touch_pressure_Pa"], g.config.pressure_max_Pa, n)
    N = np.array([g.normal_force(phi_c, p) for p in P])
    ax1.plot(P / 1e3, N, "C0-", label="normal force per finger")
    ax1.set_xlabel("pressure (kPa)")
    ax1.set_ylabel("normal force per finger (N)")
    ax1.set_ylim(0.0, 1.05 * N.max())
    ax2 = ax1.twinx()  # the same curve read as holdable mass: fingers mu N / g
    k = g.config.fingers * mu / 9.81 * 1e3
    ax2.set_ylim(0.0, 1.05 * N.max() * k)
    ax2.set_ylabel(f"holdable mass at mu = {mu:g} (g)")
    ax2.axhline(m * 1e3, color="C1", lw=1, ls=":", label=f"object {m * 1e3:.4g} g")
    ax2.axvline(result["pressure_Pa"] / 1e3, color="0.5", lw=0.8, label="pressure used")
    _legend(ax1, ax2, loc="upper left")
    ax1.set_title(f"blocked at {phi_c:.3f} rad; touch at {result['touch_pressure_Pa'] / 1e3:.2f} kPa")
    fig.savefig(path, dpi=120)
    plt.close(fig)
