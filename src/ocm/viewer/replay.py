"""Replay data from a run log directory: tool paths, robot frames on a timeline, linked 2-D series.

A run log is a CSV written by ``ocm experiment`` (``experiments.common.write_log``; on the twin or
through a rig, e.g. ``circle_closed_loop.csv``): SI units in the column names, ``t_s``, the reference
``ref_{x,y,z}_world_m``, the estimate ``est_{x,y,z}_world_m`` and configuration ``est_{S_m,ux_rad,uy_rad}``,
the twin's truth ``true_{x,y,z}_world_m`` when the plant had one (positions in the world frame), the
pressures ``p{1,2,3}_{cmd,meas}_Pa``.

The robot drawn in a frame is the estimated configuration (the measured robot: what the sensors
and the estimator saw); the reference where there is no estimate. Frames are taken at ``fps``
(default 20 per second of log time, at most ``MAX_FRAMES``); paths and plots keep every tick up to
``MAX_POINTS``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocm.errors import DataError
from ocm.robot.segment import RobotModel
from ocm.viewer import scene

REQUIRED = ("t_s", "ref_x_world_m", "ref_y_world_m", "ref_z_world_m", "ref_S_m", "ref_ux_rad", "ref_uy_rad",
            "p1_cmd_Pa", "p2_cmd_Pa", "p3_cmd_Pa")
MAX_FRAMES = 1200
CHANNEL_COLORS = ("#1f5fbf", "#e08a00", "#1a9a3a")  # p1, p2, p3 in the pressure plot
MAX_POINTS = 4000
EXPECTED = ("a run log of `ocm experiment` (e.g. circle_closed_loop.csv, points_open_loop.csv) with the columns "
            + ", ".join(REQUIRED))


def read_log(path) -> dict:
    """The columns of one run log CSV as float arrays; DataError naming what is missing."""
    path = Path(path)
    try:
        with path.open(encoding="ascii") as fh:
            header = fh.readline().strip().split(",")
            data = np.loadtxt(fh, delimiter=",", ndmin=2) if header != [""] else None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"--log: {path} cannot be read as a CSV of numbers ({exc})") from None
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise DataError(f"--log: {path} is not a run log: it lacks {', '.join(missing)}; expected {EXPECTED}")
    if data is None or data.size == 0:
        raise DataError(f"--log: {path} has no rows")
    if data.shape[1] != len(header):
        raise DataError(f"--log: {path}: rows have {data.shape[1]} values, the header {len(header)} names")
    return {name: data[:, i] for i, name in enumerate(header)}


def find_logs(log_dir) -> list[Path]:
    """The run logs in ``log_dir`` (sorted), DataError if it is not a directory or holds none."""
    d = Path(log_dir)
    if not d.is_dir():
        raise DataError(f"--log {d}: not a directory; give the output directory of `ocm experiment`")
    logs = []
    for p in sorted(d.glob("*.csv")):
        with p.open(encoding="ascii", errors="replace") as fh:
            head = fh.readline().strip().split(",")
        if all(c in head for c in REQUIRED):
            logs.append(p)
    if not logs:
        raise DataError(f"--log {d}: no run log found; expected {EXPECTED}")
    return logs


def _xyz(cols, prefix):
    names = [f"{prefix}_{a}_world_m" for a in "xyz"]
    if not all(n in cols for n in names):
        return None
    return np.column_stack([cols[n] for n in names])


def _thin(n: int, most: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, most)).round().astype(int))


def _series(values) -> list:
    v = np.asarray(values, dtype=float)
    good = np.isfinite(v)
    return [x if ok else None for x, ok in zip(np.where(good, v, 0.0).round(4).tolist(), good.tolist())]


def _path(xyz, idx):
    if xyz is None:
        return None
    pts = xyz[idx]
    good = np.isfinite(pts).all(axis=1)
    return [p if ok else [None] * 3 for p, ok in zip(scene.rounded(np.where(good[:, None], pts, 0.0)), good)]


def run_data(robot, path, fps: float = 20.0) -> dict:
    """Replay data of one run log for ``robot`` (one segment: the logs have three channels)."""
    cols = read_log(path)
    model = RobotModel(robot.config, lut=robot.luts[0]) if robot.K == 1 else None
    if model is None:
        raise DataError(f"--log {path}: the log has three pressure channels (one segment); robot "
                        f"{robot.config.name!r} has {robot.K} segments: pass the robot the run used with --robot")
    t = cols["t_s"]
    ref = _xyz(cols, "ref")
    est, true = _xyz(cols, "est"), _xyz(cols, "true")
    su_ref = np.column_stack([cols["ref_S_m"], cols["ref_ux_rad"], cols["ref_uy_rad"]])
    names = ("est_S_m", "est_ux_rad", "est_uy_rad")
    su = np.column_stack([cols[n] for n in names]) if all(n in cols for n in names) else su_ref
    su = np.where(np.isfinite(su).all(axis=1, keepdims=True), su, su_ref)
    span = float(t[-1] - t[0])
    n_frames = min(MAX_FRAMES, max(2, int(span * fps) + 1))
    frame_idx = np.searchsorted(t, np.linspace(t[0], t[-1], n_frames)).clip(0, len(t) - 1)
    lengths = robot.lengths_from_su(su[frame_idx][:, None])[:, 0]  # (frames, 3)
    strain = model.ocm_strain(lengths)  # mean strain per column, the same on every floor
    pressures = scene.rounded(np.column_stack([cols.get(f"p{j}_meas_Pa", cols[f"p{j}_cmd_Pa"])[frame_idx]
                                               for j in (1, 2, 3)]))
    saturated = cols.get("saturated", t * 0)[frame_idx] > 0
    floors, s_range = robot.segments[0].floors, scene.strain_range(robot)
    frames = scene.geometries(robot, su[frame_idx][:, None])
    for f, g in enumerate(frames):
        g.update(pressures_Pa=pressures[f], payload_kg=float(robot.config.payload_kg), saturated=bool(saturated[f]),
                 strains=scene.column_strains(robot, [np.broadcast_to(strain[f], (floors, 3))]),
                 strain_range=s_range)
    idx = _thin(len(t), MAX_POINTS)
    measured = true if true is not None else est
    pressure = [{"name": f"p{j}", "t": _series(t[idx]), "y": _series(cols[f"p{j}_cmd_Pa"][idx] / 1e3),
                 "color": CHANNEL_COLORS[j - 1]} for j in (1, 2, 3)]
    pressure += [{"name": "", "t": _series(t[idx]),
                  "y": _series(cols[f"p{j}_meas_Pa"][idx] / 1e3), "dash": True, "color": CHANNEL_COLORS[j - 1]}
                 for j in (1, 2, 3) if f"p{j}_meas_Pa" in cols]
    error = []
    for name, xyz, color in (("|true - ref|", true, "#1a9a3a"), ("|estimate - ref|", est, "#e08a00")):
        if xyz is not None:
            error.append({"name": name, "t": _series(t[idx]), "color": color,
                          "y": _series(1e3 * np.linalg.norm(xyz - ref, axis=1)[idx])})
    return {
        "name": Path(path).stem,
        "frames": frames,
        "frame_t": _series(t[frame_idx]),
        "paths": {"ref": _path(ref, idx), "est": _path(est, idx), "true": _path(true, idx)},
        "series": {"pressure": pressure, "error": error},
        "measured": "true (twin)" if measured is true and true is not None else "estimate",
    }


def replay(robot, log_dir, fps: float = 20.0, logs=None) -> dict:
    """Replay data of the run logs ``logs`` (paths; default every run log in ``log_dir``)."""
    return {"log_dir": str(Path(log_dir)), "runs": [run_data(robot, p, fps) for p in logs or find_logs(log_dir)]}


def replay_page(robot, log_dir, title: str, fps: float = 20.0, logs=None) -> dict:
    """The page data (:func:`ocm.viewer.page.html`) of the :func:`replay` of ``log_dir`` (``logs``)."""
    return {"mode": "replay", "robot": scene.robot_info(robot), "replay": replay(robot, log_dir, fps, logs),
            "title": title}
