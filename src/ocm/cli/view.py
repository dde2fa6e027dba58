"""`ocm view`: the manipulator in 3-D in the browser, served on localhost, or exported to one HTML file.

Units at this edge as in `ocm robot`: pressures in Pa (gauge), payload in kg, positions in m; the page
shows mm, kPa and g, labelled.
"""

from __future__ import annotations

import time

import click

from ocm.cli.out import OutPath
from ocm.cli.robot import payload_option
from ocm.cli.values import floats
from ocm.errors import OcmError


@click.command("view")
@click.option("--robot", "robot_src", default="paper_fit", show_default=True, metavar="FILE|NAME",
              help="Robot TOML file with a [robot] table, or a built-in (paper, paper_fit, two_segment_gripper).")
@click.option("--pressures", default=None, metavar="P1,P2,...",
              help="Channel pressures in Pa (three per segment, base segment first) of the pose shown. Default: "
                   "all at the regulator minimum.")
@payload_option
@click.option("--log", "log_dir", default=None, type=click.Path(), metavar="DIR",
              help="Replay the run logs of an `ocm experiment` output directory (timeline, paths, plots).")
@click.option("--ocm", "ocm_design", default=None, metavar="NAME|FILE",
              help="Show one OCM of this design (built-in paper, paper_fit, or a design TOML) instead: the full "
                   "N-layer model beside the per-layer model, sliders for strain, pressure and bending "
                   "(first state: strain -0.2, 20 kPa, straight).")
@click.option("--live-port", "live_port", default=None, type=click.IntRange(1, 65535), metavar="UDP",
              help="Show a running loop live: receive its frames on this UDP port of 127.0.0.1 (what "
                   "`ocm experiment ... --view` starts).")
@click.option("--workspace", "with_workspace", is_flag=True,
              help="Show the workspace cloud (a pressure sweep) from the start.")
@click.option("--export", "export_file", default=None, type=click.Path(dir_okay=False), metavar="FILE.html",
              help="Write a self-contained HTML file (no server, no network) and exit.")
@click.option("--still", "still_file", default=None, type=OutPath("file", "view.png"), metavar="FILE.png",
              help="With --export: also a still image of the exported page (headless chromium).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to bind the server to (the default serves this machine only).")
@click.option("--port", default=8765, show_default=True, type=click.IntRange(0, 65535),
              help="Port of the server (0: any free port).")
@click.option("--duration", default=None, type=click.FloatRange(min=0, min_open=True), metavar="S",
              help="Stop the server after this many seconds (default: until Ctrl-C).")
def command(robot_src, pressures, payload, log_dir, ocm_design, live_port, with_workspace, export_file, still_file,
            host, port, duration):
    """3-D viewer in the browser: the manipulator with pressure and payload sliders (live FK), a
    draggable IK target (refusals shown), the workspace cloud; `--log DIR` replays an experiment;
    `--export FILE.html` writes one self-contained file of the pose or the replay."""
    from ocm.lut import default_lut
    from ocm.robot.model import Robot
    from ocm.viewer import replay, scene, server

    if still_file and not export_file:
        raise click.UsageError("--still goes with --export FILE.html (it is a picture of that file)")
    if ocm_design is not None:
        return _ocm(ocm_design, export_file, still_file, host, port, duration)
    try:
        robot = Robot(robot_src, lut=default_lut)
    except OcmError as exc:  # a file that does not load: say so against the flag
        raise click.BadParameter(str(exc), param_hint="--robot") from None
    n = 3 * robot.K
    P = floats(pressures, "--pressures", n) if pressures else [robot.p_min] * n
    if pressures:
        try:
            robot.check_pressures(P)
        except Exception as exc:
            raise click.BadParameter(str(exc), param_hint="--pressures") from None
    if payload is not None and not payload >= 0:
        raise click.BadParameter(f"{payload} kg: must be >= 0", param_hint="--payload")
    if live_port is not None:
        from ocm.viewer import live

        if export_file or log_dir:
            raise click.UsageError("--live-port shows a running loop: it cannot go with --export or --log")
        hub = live.Hub(robot, live_port)
        data = scene.pose_page(robot, P, payload, "live", f"ocm view: live, {robot.config.name}")
        return _serve(server.Viewer(robot, data, live=hub), host, port, duration)
    if log_dir is not None:
        data = replay.replay_page(robot, log_dir, f"ocm view: replay of {log_dir}")
    else:
        data = scene.pose_page(robot, P, payload, "pose" if export_file else "interactive")
    if with_workspace:
        data["workspace"] = scene.workspace_cloud(robot, payload)
    if export_file:
        return _export(export_file, still_file, data)
    _serve(server.Viewer(robot, data), host, port, duration)


def _ocm(design_src, export_file, still_file, host, port, duration):
    from ocm.design import load_design
    from ocm.viewer import ocm_scene, server

    oc = ocm_scene.OCMScene(load_design(design_src))
    data = oc.page("ocm_pose" if export_file else "ocm")
    if export_file:
        return _export(export_file, still_file, data)
    _serve(server.Viewer(None, data, ocm=oc), host, port, duration)


def _export(export_file, still_file, data):
    from ocm.viewer import page

    out = page.export(export_file, data)
    click.echo(f"wrote {out} (self-contained: open it in a browser, no server needed)")
    if still_file:
        click.echo(f"wrote {page.still(out, still_file)}")


def _serve(viewer, host, port, duration):
    from ocm.viewer import server

    httpd = server.serve(viewer, host, port)
    click.echo(f"ocm view: {server.url(httpd)} (Ctrl-C to stop)")
    try:
        if duration is None:
            while True:
                time.sleep(3600)
        time.sleep(duration)
    except KeyboardInterrupt:
        pass
    finally:
        httpd.shutdown()
        httpd.server_close()
