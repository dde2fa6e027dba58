"""`ocm robot workspace|fk|ik`: the manipulator model (paper eqs. 26-36) at the command line.

Units (SI): pressures in Pa (gauge), positions in m, masses in kg.
"""

from __future__ import annotations

import contextlib
import json

import click
import numpy as np

from ocm.cli.out import made_file, out_dir, out_file
from ocm.cli.values import NonNegative, Positive, floats
from ocm.compiling import interpret

robot_option = click.option(
    "--robot", "robot_src", default=None, metavar="FILE|NAME",
    help="Robot TOML file with a [robot] table, or a built-in (paper, paper_fit, two_segment_gripper, "
    "two_segment_gripper_fit). Default: paper (Table 1 as printed).",
)
payload_option = click.option(
    "--payload", "payload", type=NonNegative("kg"), default=None, metavar="KG",
    help="Payload at the tool point in kg (default: the robot file's payload_kg).",
)
#: the most pressure levels per channel of `ocm robot workspace` (100^3 = a million FK points)
MAX_LEVELS = 100
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units).")


def _robot(src):
    """The robot of ``--robot`` (a file or name that does not load is a bad --robot, as in `ocm view`)."""
    from ocm.errors import DesignError
    from ocm.lut import default_lut
    from ocm.robot.config import load_robot
    from ocm.robot.model import Robot

    try:
        config = load_robot(src)
    except DesignError as exc:
        raise click.BadParameter(str(exc), param_hint="--robot") from None
    return Robot(config, lut=default_lut)


def _pose(robot, position, quaternion, su):
    """The pose keys of the JSON output, each naming its frame (SI)."""
    from ocm.robot import kinematics as kin
    from ocm.robot.workspace import tilt_from_base

    q = np.asarray(quaternion, dtype=float)
    q_base = kin.quaternion_multiply(kin.quaternion_conjugate(kin.rotation_to_quaternion(robot.base[:3, :3])), q)
    S, theta, phi = _config(su)
    return {
        "position_world_m": [float(v) for v in np.ravel(position)],
        "quaternion_world_wxyz": [float(v) for v in np.ravel(q)],
        "quaternion_base_wxyz": [float(v) for v in np.ravel(q_base)],
        "tilt_base_rad": float(tilt_from_base(robot, q)),
        "S_m": [float(v) for v in np.ravel(S)],
        "theta_rad": [float(v) for v in np.ravel(theta)],
        "phi_rad": [float(v) for v in np.ravel(phi)],
    }


def _report(robot, r, pressures, extra: dict, as_json: bool):
    data = {**_pose(robot, r.position, r.quaternion, r.su),
            "pressures_Pa": [float(v) for v in np.ravel(pressures)],
            "lengths_m": [[float(v) for v in row] for row in np.reshape(r.lengths, (-1, 3))],
            "frames": {"world": "the robot file's world frame (gravity, base_position_m, base_rpy_rad)",
                       "base": "the robot's base frame (segment 1's base); theta_rad and phi_rad: each segment "
                               "in its own base frame"},
            **extra}
    if as_json:
        click.echo(json.dumps(data, indent=2))
        return
    x = data["position_world_m"]
    click.echo(f"position (world) = ({x[0] * 1e3:.3f}, {x[1] * 1e3:.3f}, {x[2] * 1e3:.3f}) mm")
    click.echo("quaternion (world, w x y z) = (" + ", ".join(f"{v:.6f}" for v in data["quaternion_world_wxyz"]) + ")")
    click.echo("quaternion (base frame, w x y z) = ("
               + ", ".join(f"{v:.6f}" for v in data["quaternion_base_wxyz"]) + ")")
    click.echo(f"tilt from the base frame = {data['tilt_base_rad']:.4f} rad")
    click.echo("pressures = " + ", ".join(f"{v:.1f}" for v in data["pressures_Pa"]) + " Pa")
    for k, row in enumerate(data["lengths_m"]):
        click.echo(f"segment {k + 1}: lengths = " + ", ".join(f"{v * 1e3:.3f}" for v in row) + " mm, "
                   f"S = {data['S_m'][k] * 1e3:.3f} mm, theta = {data['theta_rad'][k]:.4f} rad, "
                   f"phi = {data['phi_rad'][k]:.4f} rad (segment base frame)")
    for key, value in extra.items():
        click.echo(f"{key} = {value}")


def _config(su):
    su = np.reshape(su, (-1, 3))
    theta = np.hypot(su[:, 1], su[:, 2])
    return su[:, 0], theta, np.where(theta == 0, 0.0, np.arctan2(su[:, 2], su[:, 1]))


def _read_csv(path, flag, columns, refused=(), why=""):
    """Rows (N, len(columns)) of the named columns of a CSV file, else a UsageError naming ``flag``.
    ``columns``: a list of alternatives per column (the first name present is used); a column named
    in ``refused`` is an error, ``why`` saying why."""
    import csv

    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise click.UsageError(f"{flag} {path}: cannot read it ({exc.strerror})") from None
    if not rows:
        raise click.UsageError(f"{flag} {path}: the file is empty (expected a header row)")
    header = [h.strip() for h in rows[0]]
    bad = [h for h in header if h in refused]
    if bad:
        raise click.UsageError(f"{flag} {path}: has column {bad[0]}: {why}")
    idx = []
    for names in columns:
        hit = [header.index(n) for n in names if n in header]
        if not hit:
            raise click.UsageError(f"{flag} {path}: no column {' or '.join(names)} (the header has "
                                   f"{', '.join(header)})")
        idx.append(hit[0])
    out = np.empty((len(rows) - 1, len(idx)))
    for n, row in enumerate(rows[1:]):
        for j, i in enumerate(idx):
            try:
                out[n, j] = float(row[i])
            except (ValueError, IndexError):
                what = f"{row[i]!r} is not a number" if i < len(row) else "missing (the row is short)"
                raise click.UsageError(f"{flag} {path}: row {n + 2}, column {header[i]}: {what}") from None
    return out


def _write_csv(path, header, rows):
    import csv

    with open(made_file(path), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def _num(v, fmt=".9g"):
    return format(float(v), fmt)


class _RobotGroup(click.Group):
    """The robot commands, whose library errors say ``--payload`` where the library says "payload"
    (each command has the flag; the robot file's payload_kg is its default)."""

    def invoke(self, ctx):
        from ocm.errors import OcmError, retold

        with retold({"payload": "--payload"}, OcmError):
            return super().invoke(ctx)


@click.group("robot", cls=_RobotGroup)
def command() -> None:
    """The OCM manipulator: workspace, forward and inverse kinematics from pressures (eqs. 26-36).

    Units: pressures in Pa (gauge), positions in m, masses in kg; world frame of the robot file.
    """


@command.command("fk")
@click.option("--pressures", default=None, metavar="P1,P2,P3",
              help="Actuator pressures in Pa (gauge), three per segment, base segment first.")
@click.option("--pressures-file", "pressures_file", default=None, type=click.Path(dir_okay=False), metavar="CSV",
              help="Batch form: a CSV with columns p1_Pa .. p3K_Pa (e.g. workspace.csv); needs --out.")
@out_file("fk.csv", help="Batch output CSV: the pressures, the pose (world frame), saturated, ok, error per row.")
@robot_option
@payload_option
@click.option("--saturate", is_flag=True, help="Treat the OCM strain limits as hard stops instead of an error.")
@json_option
def fk_cmd(pressures, pressures_file, out, robot_src, payload, saturate, as_json):
    """Tip pose from pressures, with gravity and payload (paper eq 35).

    Positions and quaternions in the world frame, also the tip quaternion in the robot's base frame
    and its rotation angle tilt_base_rad = 2 acos|w| (= theta for one segment).
    Example: ocm robot fk --pressures 2000,0,1000 --payload 0.1 --json
    """
    if (pressures is None) == (pressures_file is None):
        raise click.UsageError("give one of --pressures P1,P2,P3 or --pressures-file CSV")
    robot = _robot(robot_src)
    if pressures_file is not None:
        return _fk_batch(robot, pressures_file, out, payload, saturate)
    if out is not None:
        raise click.UsageError("--out goes with --pressures-file (the batch form)")
    P = np.array(floats(pressures, "--pressures", 3 * robot.K))
    with interpret():  # one point: the kernels' Python source, no numba start-up
        r = robot.fk(P, payload_kg=payload, saturate=saturate)
    _report(robot, r, P, {"iterations": int(r.iterations), "saturated": bool(r.saturated)}, as_json)


def _fk_batch(robot, path, out_file, payload, saturate):
    from ocm.robot.workspace import POSE_COLUMNS, pressure_columns, tilt_from_base

    if out_file is None:
        raise click.UsageError("--pressures-file needs --out FILE.csv")
    names = pressure_columns(robot.K)
    more = pressure_columns(robot.K + 1)[len(names):]  # the first columns of a robot with one more segment
    P = _read_csv(path, "--pressures-file", [[n] for n in names], refused=more,
                  why=f"pressures for more channels than --robot has ({len(names)}: {names[0]} .. {names[-1]})")
    inside = np.all(np.isfinite(P) & (P >= robot.p_min) & (P <= robot.p_max), axis=-1)
    fk = robot.fk(np.where(inside[:, None], P, robot.p_min), payload_kg=payload, saturate=True)
    tilt = tilt_from_base(robot, fk.quaternion)
    rows = []
    for n in range(len(P)):
        error = ""
        if not inside[n]:
            error = (f"a pressure outside the regulator range [{robot.p_min:g}, {robot.p_max:g}] Pa "
                     f"(pressure_min_Pa, pressure_max_Pa of --robot)")
        elif fk.saturated[n] and not saturate:
            error = "an OCM at a strain limit (use --saturate to treat the limits as hard stops)"
        pose = [""] * len(POSE_COLUMNS) if error else (
            [_num(v) for v in fk.position[n]] + [_num(v) for v in fk.quaternion[n]] + [_num(tilt[n])])
        rows.append([_num(v, ".6g") for v in P[n]] + pose + [int(fk.saturated[n]) if not error else "",
                                                             0 if error else 1, error])
    _write_csv(out_file, names + POSE_COLUMNS + ["saturated", "ok", "error"], rows)
    bad = sum(r[-2] == 0 for r in rows)
    click.echo(f"{len(rows)} rows -> {out_file}: {len(rows) - bad} ok, {bad} with an error")


@command.command("ik")
@click.option("--target", default=None, metavar="X,Y,Z", help="Tool-point target in m, world frame.")
@click.option("--targets", "targets_file", default=None, type=click.Path(dir_okay=False), metavar="CSV",
              help="Batch form: a CSV with columns x_m,y_m,z_m (or x_world_m,y_world_m,z_world_m as in "
                   "workspace.csv), world frame; needs --out.")
@out_file("ik.csv", help="Batch output CSV: the target, p1_Pa .. p3K_Pa, ok and error per row.")
@robot_option
@payload_option
@json_option
def ik_cmd(target, targets_file, out, robot_src, payload, as_json):
    """Pressures for a tool-point target, with gravity and payload (paper eq 36).

    At a strain stop the least pressures that reach the target. A target within 1e-6 m of the
    reachable set is reached (with a warning saying where); an unreachable target is an error
    naming the nearest reachable point.
    Example: ocm robot ik --target 0.02,0.0,-0.22 --json
    """
    if (target is None) == (targets_file is None):
        raise click.UsageError("give one of --target X,Y,Z or --targets CSV")
    robot = _robot(robot_src)
    if targets_file is not None:
        return _ik_batch(robot, targets_file, out, payload)
    if out is not None:
        raise click.UsageError("--out goes with --targets (the batch form)")
    x = np.array(floats(target, "--target", 3))
    # one target of one segment (closed form): the kernels' Python source, no numba start-up; several
    # segments: compiled, since a missed descent restarts from a grid of 5**(3K) pressures (minutes in Python)
    with interpret() if robot.K == 1 else contextlib.nullcontext():
        r = robot.ik(x, payload_kg=payload, strict=False)
    if not r.reachable:  # the nearest reachable point (or the error naming it): a grid search, compiled
        r = robot.ik(x, payload_kg=payload)
    miss = float(r.clamp_distance)
    if r.clamped:
        click.echo(f"warning: --target is {miss * 1e3:.4g} mm off the reachable set (within the 1e-6 m "
                   f"tolerance): clamped to ({', '.join(f'{v * 1e3:.6f}' for v in r.position)}) mm (world)", err=True)
    _report(robot, r, r.pressures, {"clamped": bool(r.clamped), "clamp_distance_m": miss}, as_json)


def _ik_batch(robot, path, out_file, payload):
    from ocm.robot.workspace import pressure_columns

    if out_file is None:
        raise click.UsageError("--targets needs --out FILE.csv")
    x = _read_csv(path, "--targets", [["x_m", "x_world_m"], ["y_m", "y_world_m"], ["z_m", "z_world_m"]])
    good = np.all(np.isfinite(x), axis=-1)
    r = robot.ik(np.where(good[:, None], x, 0.0), payload_kg=payload, strict=False)
    ok = np.asarray(r.reachable) & good
    miss = r.clamp_distance
    rows = []
    for n in range(len(x)):
        error = "" if ok[n] else ("a coordinate is not a finite number" if not good[n] else str(r.reason[n]))
        p = [_num(v, ".10g") for v in r.pressures[n]] if ok[n] else [""] * (3 * robot.K)
        rows.append([_num(v) for v in x[n]] + p + [1 if ok[n] else 0, error,
                                                   _num(miss[n], ".3g") if ok[n] else ""])
    _write_csv(out_file, ["x_world_m", "y_world_m", "z_world_m"] + pressure_columns(robot.K)
               + ["ok", "error", "clamp_distance_m"], rows)
    clamped = int(np.sum(ok & r.clamped))
    click.echo(f"{len(rows)} targets -> {out_file}: {int(ok.sum())} ok, {len(rows) - int(ok.sum())} with an error")
    if clamped:
        click.echo(f"warning: {clamped} --targets rows were off the reachable set by at most "
                   f"{miss[ok].max() * 1e3:.4g} mm (within the 1e-6 m tolerance) and were clamped to it: "
                   f"column clamp_distance_m of --out", err=True)


@command.command("workspace")
@robot_option
@payload_option
@out_dir("workspace.csv, rom.json, workspace.png", required=True, help="Folder for workspace.csv, rom.json, "
         "workspace.png.")
@click.option("--max-pressure", "p_max", type=NonNegative("Pa"), default=30e3, show_default=True, metavar="PA",
              help="Highest pressure level in Pa.")
@click.option("--step", "step", type=Positive("Pa"), default=2e3, show_default=True, metavar="PA",
              help="Pressure step in Pa (the paper: 16 levels, 0-30 kPa in 2 kPa steps).")
@click.option("--no-plot", is_flag=True, help="Skip the PNG figure.")
def workspace_cmd(robot_src, payload, out, p_max, step, no_plot):
    """The first segment's pressure combinations -> tip poses, like Fig 7A: DIR/workspace.csv, rom.json, workspace.png.

    The levels run from the robot's pressure_min_Pa up by --step to at most --max-pressure (at most
    100 levels); the other segments of a multi-segment robot stay at pressure_min_Pa. CSV columns
    p1_Pa .. p3K_Pa, x_world_m, y_world_m, z_world_m, qw_world .. qz_world (world frame),
    tilt_base_rad (tip rotation relative to the base frame), saturated; rom.json holds l_max_m
    (eq. 40), theta_max_rad and extent_m = [dx, dy, dz]. Strain limits act as hard stops.
    """
    from ocm.robot import workspace as ws

    robot = _robot(robot_src)
    if p_max > robot.p_max:
        click.echo(f"warning: --max-pressure {p_max:g} Pa is above the robot's pressure_max_Pa = {robot.p_max:g} Pa: "
                   f"clamped, the levels stop at {robot.p_max:g} Pa", err=True)
        p_max = robot.p_max
    levels = ws.pressure_levels(robot.p_min, p_max, step)
    if len(levels) > MAX_LEVELS:
        raise click.BadParameter(f"--step {step:g} Pa gives {len(levels)} levels from {robot.p_min:g} to {p_max:g} Pa "
                                 f"({len(levels) ** 3:.3g} points); at most {MAX_LEVELS} levels ({MAX_LEVELS ** 3} "
                                 f"points): use a --step of at least {(p_max - robot.p_min) / (MAX_LEVELS - 1):.4g} Pa",
                                 param_hint="--step")
    grid = ws.pressure_grid(robot.K, robot.p_min, p_max, step)
    result = ws.sweep(robot, grid, payload_kg=payload)
    rom = ws.write(result, out, plot=not no_plot)
    click.echo(f"{len(grid)} points -> {out / 'workspace.csv'}; l_max = {rom['l_max_m'] * 1e3:.2f} mm, "
               f"theta_max = {rom['theta_max_rad']:.4f} rad, extent = "
               + " x ".join(f"{v * 1e3:.1f}" for v in rom["extent_m"]) + " mm, "
               f"{100 * rom['saturated_fraction']:.1f} % at a strain limit")
