"""`ocm robot workspace|fk|ik`: the manipulator model (paper eqs. 26-36) at the command line.

Units (SI): pressures in Pa (gauge), positions in m, masses in kg.
"""

from __future__ import annotations

import json

import click
import numpy as np

robot_option = click.option(
    "--robot", "robot_src", default=None, metavar="FILE|NAME",
    help="Robot TOML file with a [robot] table, or a built-in (paper, two_segment_gripper). Default: paper.",
)
payload_option = click.option(
    "--payload", "payload", type=float, default=None, metavar="KG",
    help="Payload at the tool point in kg (default: the robot file's payload_kg).",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object (SI units).")


def _floats(text: str, n: int | None, what: str):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise click.BadParameter(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(values) != n:
        raise click.BadParameter(f"{what}: expected {n} comma-separated numbers, got {len(values)}")
    return np.array(values)


def _robot(src):
    from ocm.robot.model import Robot

    return Robot(src)


def _report(fk_or_ik, pressures, extra: dict, as_json: bool):
    r = fk_or_ik
    S, theta, phi = _config(r.su)
    data = {
        "position_m": [float(v) for v in np.ravel(r.position)],
        "quaternion_wxyz": [float(v) for v in np.ravel(r.quaternion)],
        "pressures_Pa": [float(v) for v in np.ravel(pressures)],
        "lengths_m": [[float(v) for v in row] for row in np.reshape(r.lengths, (-1, 3))],
        "S_m": [float(v) for v in np.ravel(S)],
        "theta_rad": [float(v) for v in np.ravel(theta)],
        "phi_rad": [float(v) for v in np.ravel(phi)],
        **extra,
    }
    if as_json:
        click.echo(json.dumps(data, indent=2))
        return
    x = data["position_m"]
    click.echo(f"position  = ({x[0] * 1e3:.3f}, {x[1] * 1e3:.3f}, {x[2] * 1e3:.3f}) mm (world)")
    click.echo("quaternion (w, x, y, z) = (" + ", ".join(f"{v:.6f}" for v in data["quaternion_wxyz"]) + ")")
    click.echo("pressures = " + ", ".join(f"{v:.1f}" for v in data["pressures_Pa"]) + " Pa")
    for k, row in enumerate(data["lengths_m"]):
        click.echo(f"segment {k + 1}: lengths = " + ", ".join(f"{v * 1e3:.3f}" for v in row) + " mm, "
                   f"S = {data['S_m'][k] * 1e3:.3f} mm, theta = {data['theta_rad'][k]:.4f} rad, "
                   f"phi = {data['phi_rad'][k]:.4f} rad")
    for key, value in extra.items():
        click.echo(f"{key} = {value}")


def _config(su):
    su = np.reshape(su, (-1, 3))
    theta = np.hypot(su[:, 1], su[:, 2])
    return su[:, 0], theta, np.where(theta == 0, 0.0, np.arctan2(su[:, 2], su[:, 1]))


@click.group("robot")
def command() -> None:
    """The OCM manipulator: workspace, forward and inverse kinematics from pressures (eqs. 26-36).

    Units: pressures in Pa (gauge), positions in m, masses in kg; world frame of the robot file.
    """


@command.command("fk")
@click.option("--pressures", required=True, metavar="P1,P2,P3",
              help="Actuator pressures in Pa (gauge), three per segment, base segment first.")
@robot_option
@payload_option
@click.option("--saturate", is_flag=True, help="Treat the OCM strain limits as hard stops instead of an error.")
@json_option
def fk_cmd(pressures, robot_src, payload, saturate, as_json):
    """Tip pose from pressures, with gravity and payload (paper eq 35).

    Example: ocm robot fk --pressures 2000,0,1000 --payload 0.1 --json
    """
    robot = _robot(robot_src)
    P = _floats(pressures, 3 * robot.K, "--pressures")
    r = robot.fk(P, payload_kg=payload, saturate=saturate)
    _report(r, P, {"iterations": int(r.iterations), "saturated": bool(r.saturated)}, as_json)


@command.command("ik")
@click.option("--target", required=True, metavar="X,Y,Z", help="Tool-point target in m, world frame.")
@robot_option
@payload_option
@json_option
def ik_cmd(target, robot_src, payload, as_json):
    """Pressures for a tool-point target, with gravity and payload (paper eq 36; one segment).

    An unreachable target is an error naming the nearest reachable point.
    Example: ocm robot ik --target 0.02,0.0,-0.22 --json
    """
    robot = _robot(robot_src)
    x = _floats(target, 3, "--target")
    r = robot.ik(x, payload_kg=payload)
    _report(r, r.pressures, {}, as_json)


@command.command("workspace")
@robot_option
@payload_option
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output directory.")
@click.option("--max-pressure", "p_max", type=float, default=30e3, show_default=True, metavar="PA",
              help="Highest pressure level in Pa.")
@click.option("--step", "step", type=float, default=2e3, show_default=True, metavar="PA",
              help="Pressure step in Pa (the paper: 16 levels, 0-30 kPa in 2 kPa steps).")
@click.option("--no-plot", is_flag=True, help="Skip the PNG figure.")
def workspace_cmd(robot_src, payload, out_dir, p_max, step, no_plot):
    """All pressure combinations -> tip poses, like Fig 7A: DIR/workspace.csv, rom.json, workspace.png.

    CSV columns p1_Pa,p2_Pa,p3_Pa,x_m,y_m,z_m,qw,qx,qy,qz (world frame); rom.json holds l_max_m
    (eq. 40), theta_max_rad and extent_m = [dx, dy, dz]. Strain limits act as hard stops.
    """
    from ocm.robot import workspace as ws

    robot = _robot(robot_src)
    grid = ws.pressure_grid(robot.K, robot.p_min, p_max, step)
    result = ws.sweep(robot, grid, payload_kg=payload)
    rom = ws.write(result, out_dir, plot=not no_plot)
    click.echo(f"{len(grid)} points -> {out_dir}/workspace.csv; l_max = {rom['l_max_m'] * 1e3:.2f} mm, "
               f"theta_max = {rom['theta_max_rad']:.4f} rad, extent = "
               + " x ".join(f"{v * 1e3:.1f}" for v in rom["extent_m"]) + " mm, "
               f"{100 * rom['saturated_fraction']:.1f} % at a strain limit")
