"""Workspace sweep (paper Fig. 7A, range-of-motion test): all pressure combinations -> tip poses.

The paper's sweep: 16 pressure levels per actuator (0-30 kPa in 2 kPa steps), 16^3 = 4096
combinations, each solved by the FK (eq. 35) with strain limits as hard stops. The ROM figures
are ``l_max`` (eq. 40, from the extents of the tool-point cloud) and ``theta_max``, the largest
rotation angle of the tip frame relative to the base frame (= the bending angle for one segment).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ocm.metrics import rom_size
from ocm.robot import kinematics as kin

#: pose columns of every pose CSV of the robot: tool point and tip orientation in the world frame, the
#: tip's rotation angle relative to the robot's base frame
POSE_COLUMNS = ["x_world_m", "y_world_m", "z_world_m", "qw_world", "qx_world", "qy_world", "qz_world",
                "tilt_base_rad"]


def pressure_columns(n_segments):
    """CSV column names of the pressures: p1_Pa .. p{3K}_Pa, base segment first."""
    return [f"p{i + 1}_Pa" for i in range(3 * n_segments)]


def tilt_from_base(robot, quaternion):
    """Rotation angle (rad) of the tip orientation ``quaternion`` (..., 4) (world) relative to the
    robot's base frame: ``2 acos |w|`` of ``q_base^-1 q`` (the bending angle theta for one segment)."""
    return kin.quaternion_angle_error(quaternion, kin.rotation_to_quaternion(robot.base[:3, :3]))


def pressure_levels(p_min=0.0, p_max=30e3, step=2e3) -> np.ndarray:
    """The levels ``p_min, p_min + step, ..., <= p_max`` (Pa; ``p_max`` itself where the steps
    reach it to rounding)."""
    n = int(np.floor((p_max - p_min) / step + 1e-9)) + 1
    return p_min + step * np.arange(max(n, 1))


def pressure_grid(n_segments=1, p_min=0.0, p_max=30e3, step=2e3) -> np.ndarray:
    """All combinations (M, 3) of :func:`pressure_levels` for the first segment's three actuators
    (the other segments, if any, at ``p_min``)."""
    levels = pressure_levels(p_min, p_max, step)
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), axis=-1).reshape(-1, 3)
    if n_segments > 1:
        grid = np.concatenate([grid, np.full((len(grid), 3 * (n_segments - 1)), p_min)], axis=1)
    return grid


@dataclass
class Workspace:
    pressures: np.ndarray  # (M, 3K) Pa
    position: np.ndarray  # (M, 3) m, world
    quaternion: np.ndarray  # (M, 4) (w, x, y, z), world
    tilt: np.ndarray  # (M,) rotation angle of the tip relative to the base (rad)
    saturated: np.ndarray  # (M,) bool: an OCM at a strain limit
    payload_kg: float
    iterations: int

    def rom(self) -> dict:
        size = rom_size(self.position)
        return {
            "l_max_m": size.l_max,
            "theta_max_rad": float(self.tilt.max()),
            "extent_m": [float(v) for v in size.extents],
            "n_points": int(len(self.position)),
            "saturated_fraction": float(self.saturated.mean()),
            "payload_kg": float(self.payload_kg),
            "newton_iterations": int(self.iterations),
        }


def sweep(robot, pressures=None, payload_kg=None, f_ext=None) -> Workspace:
    """FK of every pressure combination (default: the paper's 16^3 grid), strain limits as stops."""
    P = pressure_grid(robot.K) if pressures is None else np.asarray(pressures, dtype=float)
    fk = robot.fk(P, payload_kg=payload_kg, f_ext=f_ext, saturate=True)
    tilt = tilt_from_base(robot, fk.quaternion)
    m = robot.config.payload_kg if payload_kg is None else float(payload_kg)
    return Workspace(P, fk.position, fk.quaternion, tilt, fk.saturated, m, fk.iterations)


def write(ws: Workspace, out_dir, plot=True) -> dict:
    """Write ``workspace.csv``, ``rom.json`` and (``plot``) ``workspace.png`` into ``out_dir``.

    CSV columns: every pressure ``p1_Pa .. p{3K}_Pa``, then :data:`POSE_COLUMNS` (world frame; the tilt
    relative to the base frame) and ``saturated`` (1: an OCM at a strain stop)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with (out / "workspace.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(pressure_columns(ws.pressures.shape[1] // 3) + POSE_COLUMNS + ["saturated"])
        for p, x, q, t, s in zip(ws.pressures, ws.position, ws.quaternion, ws.tilt, ws.saturated):
            w.writerow([f"{v:.6g}" for v in p] + [f"{v:.9g}" for v in x] + [f"{v:.9g}" for v in q]
                       + [f"{t:.9g}", int(s)])
    rom = ws.rom()
    (out / "rom.json").write_text(json.dumps(rom, indent=2) + "\n")
    if plot:
        plot_workspace(ws, out / "workspace.png")
    return rom


def plot_workspace(ws: Workspace, path, title=None):
    """Fig. 7A-like figure: the tip cloud in 3D and its three projections, coloured by tilt."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ocm.plots.ticks import sparse_3d_ticks

    x, y, z = (ws.position * 1e3).T
    c = np.degrees(ws.tilt)
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    sc = ax.scatter(x, y, z, c=c, s=3, cmap="viridis")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    sparse_3d_ticks(ax)
    for i, (a, b, la, lb) in enumerate([(x, y, "x", "y"), (x, z, "x", "z"), (y, z, "y", "z")]):
        axp = fig.add_subplot(2, 2, i + 2)
        axp.scatter(a, b, c=c, s=3, cmap="viridis")
        axp.set_xlabel(f"{la} (mm)")
        axp.set_ylabel(f"{lb} (mm)")
        axp.set_aspect("equal", adjustable="datalim")
        axp.grid(alpha=0.3)
    fig.subplots_adjust(left=0.07, right=0.84, wspace=0.6, hspace=0.3)  # the 3-D z label clear of its neighbour
    fig.colorbar(sc, ax=fig.axes, shrink=0.6, label="tip tilt (deg)")
    rom = ws.rom()
    fig.suptitle(title or (f"workspace, {len(x)} pressure combinations, payload {ws.payload_kg:g} kg: "
                           f"l_max = {rom['l_max_m'] * 1e3:.1f} mm, theta_max = {rom['theta_max_rad']:.3f} rad, "
                           f"{100 * rom['saturated_fraction']:.0f} % at a strain limit"), fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
