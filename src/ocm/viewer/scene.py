"""What the viewer draws, as plain JSON-able data: the manipulator at a pose, the workspace cloud.

Every point is in the world frame in metres, computed here from the robot model (eq. 26 by
:func:`ocm.robot.kinematics.segment_transform`, FK eq. 35 and IK eq. 36 by :class:`ocm.robot.Robot`),
so the browser only draws: no kinematics is written twice.

Geometry of one segment k with ``F`` floors and configuration ``(S, ux, uy)`` (constant curvature):
the frame at arc fraction ``s`` of the segment is ``T_k(s) = B_k @ segment_transform(s S, s ux, s uy)``
(the bending vector grows linearly along a constant-curvature arc); column ``i`` passes through
``T_k(s) (d cos gamma_i, d sin gamma_i, 0)``; the plate of floor ``j`` sits at ``s = j / F``; the
backbone is the axis ``T_k(s) (0, 0, 0)``; ``B_{k+1} = T_k(1)``; the tool point is ``T_K(1) @ tool``.
"""

from __future__ import annotations

import math

import numpy as np

from ocm.errors import RangeError
from ocm.robot import kinematics as kin
from ocm.robot.inverse import REACH_TOL
from ocm.robot.workspace import pressure_grid, sweep

SAMPLES_PER_FLOOR = 4  # polyline points per floor and column (plus the ends)
DIGITS = 6  # decimals of metres written out: 1 um


def rounded(a) -> list:
    """Rounded nested lists (JSON)."""
    return np.round(np.asarray(a, dtype=float), DIGITS).tolist()


def robot_info(robot) -> dict:
    """The fixed description the page needs: segments, channels, pressure range, masses."""
    cfg = robot.config
    return {
        "name": cfg.name,
        "segments": [{"d_m": s.d_m, "floors": s.floors, "gamma1_rad": s.gamma1_rad, "backbone": s.backbone}
                     for s in cfg.segments],
        "n_channels": 3 * robot.K,
        "pressure_min_Pa": robot.p_min,
        "pressure_max_Pa": robot.p_max,
        "payload_kg": cfg.payload_kg,
        "tool_mass_kg": cfg.tool_mass_kg,
        "plate_radius_m": 1.3 * max(s.d_m for s in cfg.segments),
        "ocm_radius_m": [des.ring_radius for des in cfg.designs],
    }


def mesh_count(robot, payload_kg: float, ik_target: bool = False) -> int:
    """Meshes a pose holds: per segment 3 F column pieces, a backbone, F plates; the base plate, the
    tool, the payload when it is > 0 kg, the IK target when shown."""
    n = sum(3 * s.floors + 1 + s.floors for s in robot.config.segments)
    return n + 2 + (payload_kg > 0) + bool(ik_target)


def geometry(robot, su) -> dict:
    """Polylines and frames of the robot at configuration ``su`` (K, 3) = (S, ux, uy) per segment."""
    return geometries(robot, np.asarray(su, dtype=float).reshape(1, robot.K, 3))[0]


def geometries(robot, su) -> list[dict]:
    """:func:`geometry` of each of ``n`` configurations ``su`` (n, K, 3), computed as one batch."""
    su = np.asarray(su, dtype=float).reshape(-1, robot.K, 3)
    n = len(su)
    base = np.broadcast_to(robot.base, (n, 4, 4))
    columns, backbone, plates = [], [], [np.broadcast_to(base[:, None], (n, 1, 4, 4))]
    for k, seg in enumerate(robot.segments):
        F = seg.floors
        s = np.linspace(0.0, 1.0, SAMPLES_PER_FLOOR * F + 1)
        s[0] = 1e-12  # segment_transform needs S > 0: the base frame itself to 1e-12 m
        T = base[:, None] @ kin.segment_transform(*(s[None, :] * su[:, k, i, None] for i in range(3)))  # (n, m, 4, 4)
        backbone.append(T[:, :, :3, 3])
        for i in range(3):
            g = seg.gamma1 + i * 2.0 * math.pi / 3.0
            off = np.array([seg.d * math.cos(g), seg.d * math.sin(g), 0.0, 1.0])
            pts = (T @ off)[..., :3]  # (n, m, 3)
            for j in range(F):  # one piece per floor: one OCM (and its caps)
                columns.append(pts[:, j * SAMPLES_PER_FLOOR:(j + 1) * SAMPLES_PER_FLOOR + 1])
        plates.append(T[:, SAMPLES_PER_FLOOR::SAMPLES_PER_FLOOR])
        base = T[:, -1]
    tool = (base @ robot.tool)[:, :3, 3]
    cols = rounded(np.stack(columns, axis=1))  # (n, pieces, samples, 3)
    bones = [rounded(b) for b in backbone]
    plts = rounded(np.concatenate(plates, axis=1))
    tools, tips = rounded(tool), rounded(base)
    return [{"columns": cols[f], "backbone": [b[f] for b in bones], "plates": plts[f], "tool": tools[f],
             "tip_frame": tips[f]} for f in range(n)]


def column_strains(robot, strains) -> list:
    """Strain of each column piece, in the order of :func:`geometry` (segment, column, floor)."""
    out = []
    for k, seg in enumerate(robot.segments):
        e = np.asarray(strains[k], dtype=float).reshape(seg.floors, 3)
        out += [float(e[j, i]) for i in range(3) for j in range(seg.floors)]
    return out


def pose(robot, pressures, payload_kg: float | None = None) -> dict:
    """The robot drawn at FK of ``pressures`` (3K,) Pa with ``payload_kg`` (default the robot's):
    geometry, strains per OCM, tool point, saturation flag (strain stops act as hard stops)."""
    P = robot.check_pressures(np.asarray(pressures, dtype=float).reshape(-1))
    m = robot.config.payload_kg if payload_kg is None else float(payload_kg)
    fk = robot.fk(P, payload_kg=m, saturate=True)
    out = geometry(robot, fk.su)
    out.update(pressures_Pa=rounded(P), payload_kg=m, strains=column_strains(robot, fk.strains),
               saturated=bool(fk.saturated), tool=rounded(fk.position), strain_range=strain_range(robot))
    return out


def pose_page(robot, pressures, payload_kg: float | None = None, mode: str = "pose", title: str | None = None) -> dict:
    """The page data (:func:`ocm.viewer.page.html`) of ``robot`` at FK of ``pressures`` (Pa) with
    ``payload_kg`` (:func:`pose`): ``mode`` "pose" (an exported pose), "interactive" (served: sliders
    and IK) or "live" (served: a running loop's frames, this pose until the first). Its ``workspace``
    (:func:`workspace_cloud`) is the caller's to add."""
    return {"mode": mode, "robot": robot_info(robot), "live_pose" if mode == "live" else "pose":
            pose(robot, pressures, payload_kg), "title": title or f"ocm view: {robot.config.name}"}


def strain_range(robot) -> list:
    return [min(s.strain_min for s in robot.segments), max(s.strain_max for s in robot.segments)]


def ik(robot, target_m, payload_kg: float | None = None) -> dict:
    """IK of a tool target (3,) m, world: the pose reached and whether the target was refused.

    A target off the reachable set is refused (``reachable`` false, the model's reason) and the pose
    shown is the nearest reachable point's, with its distance to the target."""
    target = np.asarray(target_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(target)):
        raise RangeError(f"IK target {target.tolist()} m is not allowed: three finite coordinates")
    m = robot.config.payload_kg if payload_kg is None else float(payload_kg)
    res = robot.ik(target, payload_kg=m, strict=False)
    reachable, reason, P = bool(np.all(res.reachable)), str(np.reshape(res.reason, -1)[0]), res.pressures
    if not reachable:
        P, point = robot.nearest_reachable(target, payload_kg=m)
        reachable = float(np.linalg.norm(point - target)) <= REACH_TOL  # on the set within its tolerance
    out = pose(robot, np.clip(P, robot.p_min, robot.p_max), m)
    out.update(target=rounded(target), reachable=reachable, reason="" if reachable else reason,
               distance_m=float(np.linalg.norm(np.asarray(out["tool"]) - target)))
    return out


def workspace_cloud(robot, payload_kg: float | None = None, levels: int | None = None) -> dict:
    """Tool points of the pressure sweep (levels per channel: 6 for one segment, 4 for more, so at most
    4096 FK points), strain stops as hard stops; the saturated points flagged."""
    n = levels or (6 if robot.K == 1 else 4)
    step = (robot.p_max - robot.p_min) / (n - 1)
    grid = pressure_grid(1, robot.p_min, robot.p_max, step)[:, :3]
    P = grid
    for _ in range(robot.K - 1):
        P = np.concatenate([np.repeat(P, len(grid), axis=0), np.tile(grid, (len(P), 1))], axis=1)
    ws = sweep(robot, P, payload_kg=payload_kg)
    return {"points": rounded(ws.position), "saturated": ws.saturated.astype(bool).tolist()}
