"""The exported views that go with a report: one self-contained replay page per experiment (its run
logs, open and closed loop, selectable in the page), a pose of the robot with its workspace cloud, and
the OCM (full N-layer model beside the per-layer model), each an `ocm view --export` file; and a still
image (PNG, headless chromium) of one page of each kind.

One still per kind, not per page: each still is one chromium start (about 2 s of processor time),
and the replays all look alike. The replay's still is taken halfway through its first run (the
page's ``#t=`` address). Without chromium the pages are still written and the result says why there
are no stills; a still that chromium fails on is reported, not raised.

The two parts are separate so that `ocm demo` can make the pose and the OCM (:func:`export_static`)
in a worker while the experiments run, and only the replays (:func:`export_replays`) after them.
"""

from __future__ import annotations

import os
import re
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from ocm.errors import OcmError
from ocm.viewer import page, replay, scene

#: the pose shown (Pa, one segment; the first three channels of a longer robot): bent towards channel 1
POSE_PRESSURES_PA = (20e3, 0.0, 10e3)
RUN_SUFFIX = re.compile(r"_(open|closed)_loop$")
REPLAY_FPS = 10.0  # replay frames per second of log time in a report's view (the file size: ~0.5 MB per 10 s run)
STILL_SIZE = (960, 600)  # px


def experiment_of(log: Path) -> str:
    """The experiment a run log belongs to: its file stem without ``_open_loop``/``_closed_loop``."""
    return RUN_SUFFIX.sub("", log.stem)


def _clock() -> tuple[float, float]:
    """(wall s, processor s of this process and its finished children: chromium)."""
    t = os.times()
    return time.perf_counter(), t.user + t.system + t.children_user + t.children_system


def _robot(robot):
    from ocm.lut import default_lut
    from ocm.robot.model import Robot

    return robot if not isinstance(robot, (str, Path)) else Robot(robot, lut=default_lut)


def _take_stills(views: list[dict], stills: bool) -> str | None:
    """A still of the first view of each kind, side by side (one chromium each); sets ``png``; returns
    why some or all are missing (None: all made)."""
    for v in views:
        v["png"] = None
    if not stills:
        return "stills were not asked for"
    if page.find_chromium() is None:
        return "chromium was not found, so no still images were made (`make browser` installs Debian's chromium)"
    firsts = [v for i, v in enumerate(views) if v["kind"] not in [w["kind"] for w in views[:i]]]

    def one(v):
        try:
            v["png"] = page.still(v["html"], v["html"].with_suffix(".png"), size=STILL_SIZE,
                                  fragment=v.get("fragment", ""))
            return None
        except (OcmError, OSError) as exc:
            return f"{v['html'].name}: {exc}"

    with ThreadPoolExecutor(max(1, len(firsts))) as pool:
        failed = [f for f in pool.map(one, firsts) if f]
    return "chromium failed on " + "; ".join(failed) if failed else None


def _result(views, note, t0, t1, extra=None) -> dict:
    t2 = _clock()
    out = {"views": views, "stills_note": note, "replay_note": None,
           "seconds": {"export": t1[0] - t0[0], "stills": t2[0] - t1[0], "cpu": t2[1] - t0[1]}}
    out.update(extra or {})
    return out


def export_static(views_dir, robot="paper_fit", design="paper", stills: bool = True) -> dict:
    """The pose of ``robot`` (with its workspace cloud) and one OCM of ``design``, into ``views_dir``.
    Returns ``{"views": [{"kind", "title", "html", "png" (Path or None)}], "stills_note": why stills
    are missing (or None), "replay_note": None, "seconds": {"export", "stills" (wall), "cpu"
    (processor, chromium included)}}``."""
    from ocm.design import load_design
    from ocm.viewer.ocm_scene import FIRST_STATE, OCMScene

    t0 = _clock()
    rob, out = _robot(robot), Path(views_dir)
    P = list(POSE_PRESSURES_PA) + [0.0] * (3 * rob.K - 3)
    kpa = ", ".join(f"{p / 1e3:g}" for p in P)
    data = scene.pose_page(rob, P, title=f"ocm view: {rob.config.name} at {kpa} kPa")
    data["workspace"] = scene.workspace_cloud(rob)
    views: list[dict] = [{"kind": "pose", "title": f"robot `{rob.config.name}` at {kpa} kPa, with its workspace cloud",
                          "html": page.export(out / "robot_pose.html", data)}]
    oc = OCMScene(load_design(design))
    strain, p_Pa, _ = FIRST_STATE
    views.append({"kind": "ocm", "title": f"one OCM of design `{oc.design.name}` at strain {strain:g}, {p_Pa / 1e3:g} "
                  "kPa: the full N-layer model beside the per-layer model",
                  "html": page.export(out / "ocm.html", oc.page())})
    t1 = _clock()
    return _result(views, _take_stills(views, stills), t0, t1)


def export_replays(exp_dir, views_dir, robot="paper_fit", stills: bool = True) -> dict:
    """One replay page per experiment of the run logs in ``exp_dir``, into ``views_dir``; a directory
    without run logs gives none and says why (``replay_note``). Result as :func:`export_static`."""
    t0 = _clock()
    rob, out = _robot(robot), Path(views_dir)
    try:
        logs, note = replay.find_logs(exp_dir), None
    except OcmError as exc:
        logs, note = [], str(exc).removeprefix("--log ")
    groups: dict[str, list[Path]] = {}
    for log in logs:
        groups.setdefault(experiment_of(log), []).append(log)
    views = []
    for name, paths in groups.items():
        data = replay.replay_page(rob, exp_dir, f"ocm view: replay of {name} ({', '.join(p.stem for p in paths)})",
                                  REPLAY_FPS, paths)
        runs = data["replay"]["runs"]
        t_mid = 0.5 * (runs[0]["frame_t"][0] + runs[0]["frame_t"][-1])
        views.append({"kind": "replay", "fragment": f"t={t_mid:.2f}",
                      "title": f"{name.replace('_', ' ')}: replay of {', '.join(p.name for p in paths)}",
                      "html": page.export(out / f"{name}.html", data)})
    t1 = _clock()
    return _result(views, _take_stills(views, stills), t0, t1, {"replay_note": note})


def combine(*parts: dict) -> dict:
    """One result of several :func:`export_static` / :func:`export_replays` results."""
    notes = [p["stills_note"] for p in parts if p["stills_note"]]
    return {"views": [v for p in parts for v in p["views"]], "stills_note": "; ".join(dict.fromkeys(notes)) or None,
            "replay_note": next((p["replay_note"] for p in parts if p["replay_note"]), None),
            "seconds": {k: sum(p["seconds"][k] for p in parts) for k in ("export", "stills", "cpu")}}


def add_to_report(report_path, exp_dir, views_dir, static: dict | None = None, robot="paper_fit",
                  stills: bool = True) -> dict:
    """Every view of a report into ``views_dir``: :func:`export_replays` of ``exp_dir``, then
    :func:`export_static` (unless ``static``, its result, is given), joined by :func:`combine`; their section
    appended to the report at ``report_path`` (:func:`ocm.experiments.report.add_views`); returns the views."""
    from ocm.experiments.report import add_views

    rob = _robot(robot)
    replays = export_replays(exp_dir, views_dir, rob, stills)
    views = combine(replays, static if static is not None else export_static(views_dir, rob, stills=stills))
    add_views(report_path, views)
    return views


def summary(views: dict) -> str:
    """One line for the terminal: what was written, how long it took, and why stills are missing."""
    s, n = views["seconds"], sum(v["png"] is not None for v in views["views"])
    where = views["views"][0]["html"].parent if views["views"] else "-"
    return (f"{len(views['views'])} 3-D views in {where} ({s['export']:.1f} s), {n} stills ({s['stills']:.1f} s), "
            f"{s['cpu']:.1f} s of processor time" + (f"; {views['stills_note']}" if views["stills_note"] else ""))
