"""The viewer in a real headless browser: Debian's chromium, driven by playwright (one browser per module).

`make test` installs chromium (`make browser`); without it these tests fail and say so.
The pixel probe: the tool is drawn as an unlit magenta sphere on top of everything; the centroid of
the magenta pixels of a screenshot must be where the Python FK's tool point projects with the page's
own camera matrices (read from the page), within a few pixels.
"""

from __future__ import annotations

import io
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from ocm.errors import RangeError
from ocm.lut import default_lut
from ocm.robot import kinematics as kin
from ocm.robot.model import Robot
from ocm.viewer import page, replay, scene, server

CHROMIUM = "/usr/bin/chromium"
PROBE_PX = 3.0  # allowed distance (px) between the magenta centroid and the projected FK tool point
ARGS = list(page.CHROMIUM_FLAGS)


@pytest.fixture(scope="module")
def browser():
    path = shutil.which("chromium") or (CHROMIUM if Path(CHROMIUM).exists() else None)
    assert path, "Debian's chromium is missing: run `make browser` (apt-get install chromium) as root"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def robot():
    return Robot("paper_fit", lut=default_lut)


def _magenta(img):
    """The pixels of the tool (unlit magenta) in an RGB image (H, W, 3)."""
    return (img[..., 0] > 200) & (img[..., 1] < 60) & (img[..., 2] > 200)


class Page:
    """One page with its console errors and page errors collected."""

    def __init__(self, browser, url, size=(800, 520)):
        self.page = browser.new_page(viewport={"width": size[0], "height": size[1]}, device_scale_factor=1)
        self.errors, self.requests = [], []
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url)
        self.page.wait_for_selector("body[data-ready='1']", timeout=20_000)

    def settle(self):
        self.page.wait_for_function("!window.ocmViewer.busy()", timeout=20_000)
        self.page.evaluate("window.ocmViewer.render()")

    def probe(self):
        """(centroid of the magenta pixels, FK tool point projected by the page's camera), in px."""
        from PIL import Image

        cam = self.page.evaluate("window.ocmViewer.camera()")
        shot = self.page.locator("#scene").screenshot()
        img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB")).astype(int)
        mask = _magenta(img)
        assert mask.sum() > 20, "no magenta tool in the screenshot"
        ys, xs = np.nonzero(mask)
        return np.array([xs.mean() + 0.5, ys.mean() + 0.5]), cam, img

    def close(self):
        self.page.close()


def project(cam, x):
    """Pixel (x right, y down) of world point x (m) by the camera's projection and view matrices
    (three.js column-major elements) on a canvas of cam['width'] x cam['height'] px."""
    P = np.array(cam["projection"]).reshape(4, 4).T
    V = np.array(cam["view"]).reshape(4, 4).T
    clip = P @ V @ np.append(x, 1.0)
    ndc = clip[:3] / clip[3]
    return np.array([(ndc[0] + 1) / 2 * cam["width"], (1 - ndc[1]) / 2 * cam["height"]])


def _pose_data(robot, P, payload=0.0):
    return scene.pose_page(robot, P, payload, title="t")


def test_exported_pose_loads_offline_with_its_meshes_and_the_tool_where_fk_puts_it(browser, robot, tmp_path):
    """Two poses exported to self-contained files, opened from disk with the network blocked."""
    for P, payload in (([0.0, 0.0, 0.0], 0.0), ([30e3, 5e3, 0.0], 0.25)):
        f = page.export(tmp_path / "pose.html", _pose_data(robot, P, payload))
        text = f.read_text()
        assert "http://" not in text.split("<script>")[0] and 'src="' not in text
        pg = Page(browser, f.as_uri())
        pg.settle()
        assert pg.errors == []
        assert pg.requests == [f.as_uri()]  # the file itself and nothing else: no network
        assert pg.page.evaluate("window.ocmViewer.meshCount()") == scene.mesh_count(robot, payload)
        got, cam, _ = pg.probe()
        want = project(cam, robot.fk(np.array(P), payload_kg=payload, saturate=True).position)
        assert np.linalg.norm(got - want) < PROBE_PX, (got, want)
        pg.close()


def test_exported_two_segment_pose_has_its_meshes(browser, tmp_path):
    two = Robot("two_segment_gripper", lut=default_lut)
    P = [10e3, 0.0, 0.0, 0.0, 10e3, 0.0]
    pg = Page(browser, page.export(tmp_path / "two.html", _pose_data(two, P)).as_uri())
    pg.settle()
    assert pg.errors == []
    assert pg.page.evaluate("window.ocmViewer.meshCount()") == scene.mesh_count(two, 0.0)
    got, cam, _ = pg.probe()
    assert np.linalg.norm(got - project(cam, two.fk(np.array(P), saturate=True).position)) < PROBE_PX
    pg.close()


def _log(robot, path, n=60, dt=0.05):
    """A run log in `ocm experiment`'s format: a bending sweep; the estimate, reference and truth from
    eq. 26 by the kinematics (not by the viewer's geometry), the estimate offset from the reference."""
    t = np.arange(n) * dt
    S = np.full(n, robot.rest_su[0, 0] * 0.97)
    su_ref = np.column_stack([S, 0.15 * np.cos(t), 0.15 * np.sin(t)])
    su_est = su_ref + [0.0, 0.01, 0.0]

    def tool(su):
        return np.array([(robot.base @ kin.segment_transform(*s) @ robot.tool)[:3, 3] for s in su])

    cols = {"t_s": t}
    for pre, su in (("ref", su_ref), ("est", su_est)):
        for j, a in enumerate("xyz"):
            cols[f"{pre}_{a}_world_m"] = tool(su)[:, j]
        for j, a in enumerate(("S_m", "ux_rad", "uy_rad")):
            cols[f"{pre}_{a}"] = su[:, j]
    for j, a in enumerate("xyz"):
        cols[f"true_{a}_world_m"] = tool(su_ref)[:, j] + 0.002
    for j in range(3):
        cols[f"p{j + 1}_cmd_Pa"] = 10e3 + 5e3 * np.sin(t + j)
        cols[f"p{j + 1}_meas_Pa"] = 10e3 + 5e3 * np.sin(t + j - 0.1)
    path.mkdir(parents=True, exist_ok=True)
    names = list(cols)
    np.savetxt(path / "circle_closed_loop.csv", np.column_stack([cols[k] for k in names]), delimiter=",",
               header=",".join(names), comments="", fmt="%.9g")
    return tool(su_est)


def test_exported_replay_seeks_plays_and_draws_the_estimated_tool(browser, robot, tmp_path):
    est = _log(robot, tmp_path / "run")
    data = replay.replay_page(robot, tmp_path / "run", "replay")
    pg = Page(browser, page.export(tmp_path / "replay.html", data).as_uri())
    pg.settle()
    assert pg.errors == []
    assert pg.page.evaluate("window.ocmViewer.meshCount()") == scene.mesh_count(robot, robot.config.payload_kg)
    frame_t = data["replay"]["runs"][0]["frame_t"]
    for frame in (5, 40):
        pg.page.fill("#timeline", str(frame))
        pg.page.dispatch_event("#timeline", "input")
        pg.settle()
        i = int(round(frame_t[frame] / 0.05))
        got, cam, _ = pg.probe()
        assert np.linalg.norm(got - project(cam, est[i])) < PROBE_PX, (frame, got)
    assert "t = 2.00 s" in pg.page.inner_text("#time")
    pg.page.fill("#timeline", "0")
    pg.page.dispatch_event("#timeline", "input")
    pg.page.click("#play")
    pg.page.wait_for_function("window.ocmViewer.state.frame > 3", timeout=20_000)  # the timeline moves
    toggle = """() => { const was = ocmViewer.state.playing; document.getElementById('play').click();
                        return [was, ocmViewer.state.playing, document.getElementById('play').textContent]; }"""
    was, now, label = pg.page.evaluate(toggle)  # one JS turn: no race with the animation
    assert now == (not was) and label == ("pause" if now else "play")
    if now:
        pg.page.evaluate(toggle)
    # the linked plots: a click on the error plot seeks the timeline to that time
    box = pg.page.locator("#plot-error").bounding_box()
    pg.page.mouse.click(box["x"] + box["width"] - 9, box["y"] + box["height"] / 2)
    assert pg.page.evaluate("window.ocmViewer.state.frame") >= len(frame_t) - 2
    pg.page.screenshot(path=str(tmp_path / "replay.png"))
    pg.close()


@pytest.fixture(scope="module")
def served(robot):
    data = scene.pose_page(robot, [0.0] * 3, 0.0, "interactive", "served")
    httpd = server.serve(server.Viewer(robot, data))
    yield server.url(httpd)
    httpd.shutdown()
    httpd.server_close()


def _slide(pg, sel, value):
    pg.page.fill(sel, str(value))
    pg.page.dispatch_event(sel, "input")
    pg.settle()


def test_served_sliders_run_fk_and_the_dragged_ik_target_is_refused_off_the_workspace(browser, robot, served):
    pg = Page(browser, served)
    pg.settle()
    assert pg.page.evaluate("window.ocmViewer.meshCount()") == scene.mesh_count(robot, 0.0, ik_target=True)
    start, cam, _ = pg.probe()
    _slide(pg, "#p1", 30)  # kPa
    _slide(pg, "#payload", 200)  # g: the payload box appears
    got, cam, _ = pg.probe()
    want = project(cam, robot.fk(np.array([30e3, 0, 0]), payload_kg=0.2, saturate=True).position)
    assert np.linalg.norm(got - want) < PROBE_PX and np.linalg.norm(got - start) > 20
    assert pg.page.evaluate("window.ocmViewer.meshCount()") == scene.mesh_count(robot, 0.2, ik_target=True)
    # drag the target from where it is drawn to 150 px higher on the screen: above the base, unreachable
    t0 = np.array(pg.page.evaluate("window.ocmViewer.target()"))
    rect = cam["rect"]
    x, y = project(cam, t0) + [rect["x"], rect["y"]]
    pg.page.mouse.move(x, y)
    pg.page.mouse.down()
    pg.page.mouse.move(x, y - 75, steps=4)
    pg.page.mouse.move(x, y - 150, steps=4)
    pg.page.mouse.up()
    pg.settle()
    t1 = np.array(pg.page.evaluate("window.ocmViewer.target()"))
    assert t1[2] > t0[2] + 0.05  # the target moved up the world z
    assert "refused" in pg.page.get_attribute("#refusal", "class")
    assert "target refused" in pg.page.inner_text("#refusal")
    # a reachable target typed in: the tool goes there and the refusal is cleared
    goal = robot.fk(np.array([5e3, 20e3, 12e3]), payload_kg=0.2).position
    for a, v in zip(("#tx", "#ty", "#tz"), goal):
        pg.page.fill(a, f"{v * 1e3:.1f}")
    pg.page.click("#solve")
    pg.settle()
    assert pg.page.inner_text("#refusal") == ""
    got, cam, _ = pg.probe()
    assert np.linalg.norm(got - project(cam, np.round(goal, 4))) < PROBE_PX
    pg.page.click("#workspace")
    pg.page.wait_for_function("window.ocmViewer.cloudPoints() > 0", timeout=60_000)
    assert pg.page.evaluate("window.ocmViewer.cloudPoints()") == 6 ** 3
    assert pg.errors == []
    pg.close()


def test_served_ocm_view_shows_both_models_and_the_strain_slider_moves_them(browser):
    from ocm.design import PAPER
    from ocm.viewer.ocm_scene import OCMScene

    oc = OCMScene(PAPER)
    data = oc.page("ocm")
    httpd = server.serve(server.Viewer(None, data, ocm=oc))
    try:
        pg = Page(browser, server.url(httpd))
        pg.settle()
        assert pg.page.evaluate("window.ocmViewer.meshCount()") == 2  # the full model and the per-layer model
        _slide(pg, "#strain", -0.3)
        _slide(pg, "#bend", 5)
        got = pg.page.evaluate("window.ocmViewer.state.ocm")
        want = oc.state(-0.3, 20e3, np.radians(5))
        assert got["strain"] == pytest.approx(-0.3) and got["full"]["force_N"] == pytest.approx(want["full"]["force_N"])
        assert got["layer"]["moment_Nm"] == pytest.approx(want["layer"]["moment_Nm"]) and want["layer"]["moment_Nm"] > 0
        assert "fold margin" in pg.page.inner_text("#readout")
        assert pg.errors == []
        pg.close()
    finally:
        httpd.shutdown()
        httpd.server_close()


def test_live_page_draws_the_streamed_frames(browser, robot):
    from ocm.viewer import live

    hub = live.Hub(robot)
    data = scene.pose_page(robot, [0.0] * 3, mode="live", title="live")
    httpd = server.serve(server.Viewer(robot, data, live=hub))
    stream = live.Stream(hub.port, start=False)
    try:
        pg = Page(browser, server.url(httpd))
        for n, P in enumerate(([10e3, 0.0, 0.0], [25e3, 25e3, 0.0]), start=1):
            stream.offer(0.5 * n, P, None)
            assert stream.send_now()
            pg.page.wait_for_function(f"window.ocmViewer.state.liveFrames >= {n}", timeout=30_000)
        pg.settle()
        got, cam, _ = pg.probe()
        assert np.linalg.norm(got - project(cam, robot.fk(np.array([25e3, 25e3, 0.0]), saturate=True).position)) \
            < PROBE_PX
        assert "t = 1.00 s" in pg.page.inner_text("#time")
        assert pg.errors == []
        pg.close()
    finally:
        stream.close()
        hub.close()
        httpd.shutdown()
        httpd.server_close()


def test_report_links_self_contained_views_and_the_pose_still_shows_the_tool_where_fk_puts_it(browser, robot,
                                                                                               tmp_path, monkeypatch):
    """The report's views: every link resolves, every page loads from disk asking for nothing but itself,
    and the pose's still (chromium from the command line) has the tool where the page's camera projects
    the FK tool point. Without chromium: pages, no stills, and the report says why."""
    from PIL import Image

    from ocm.experiments.report import add_views, views_section
    from ocm.viewer import views

    exp = tmp_path / "exp"
    _log(robot, exp)
    shutil.copy(exp / "circle_closed_loop.csv", exp / "circle_open_loop.csv")  # two runs of one experiment
    report = tmp_path / "report.md"
    report.write_text("# report\n")
    v = views.add_to_report(report, exp, tmp_path / "views", robot=robot)
    text = report.read_text()
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert {ln for ln in links if ln.endswith(".html")} == {"views/circle.html", "views/robot_pose.html",
                                                            "views/ocm.html"}
    assert {ln for ln in links if ln.endswith(".png")} == {"views/circle.png", "views/robot_pose.png",
                                                           "views/ocm.png"}
    assert all((tmp_path / ln).is_file() for ln in links) and v["stills_note"] is None
    cams = {}
    for name in ("circle", "robot_pose", "ocm"):
        f = tmp_path / "views" / f"{name}.html"
        pg = Page(browser, f.as_uri(), size=views.STILL_SIZE)
        pg.settle()
        assert pg.errors == [] and pg.requests == [f.as_uri()], name  # itself and nothing else: no network
        cams[name] = pg.page.evaluate("window.ocmViewer.camera()")
        if name == "circle":  # one page per experiment, its runs to choose from
            runs = pg.page.eval_on_selector_all("#run option", "os => os.map((o) => o.textContent)")
            assert runs == ["circle_closed_loop", "circle_open_loop"]
        pg.close()
    img = np.asarray(Image.open(tmp_path / "views" / "robot_pose.png").convert("RGB")).astype(int)
    assert img.shape == (views.STILL_SIZE[1], views.STILL_SIZE[0], 3)
    ys, xs = np.nonzero(_magenta(img))
    assert len(xs) > 20, "no magenta tool in the still"
    cam = cams["robot_pose"]
    want = project(cam, robot.fk(np.array(views.POSE_PRESSURES_PA), saturate=True).position)
    want += [cam["rect"]["x"], cam["rect"]["y"]]  # the canvas in the page
    assert np.linalg.norm(np.array([xs.mean() + 0.5, ys.mean() + 0.5]) - want) < PROBE_PX
    # no chromium: the replay page is written, no still, and the report's section says why
    monkeypatch.setattr(shutil, "which", lambda name: None)
    bare = views.export_replays(exp, tmp_path / "bare", robot)
    assert bare["views"][0]["html"].is_file() and bare["views"][0]["png"] is None
    section = "\n".join(views_section(bare, tmp_path))
    assert "**No still images:** chromium was not found" in section and ".png" not in section
    add_views(report, bare)
    assert report.read_text().count("## 3-D views") == 2
    with pytest.raises(RangeError, match=r"\.png"):
        page.still(tmp_path / "views" / "ocm.html", tmp_path / "ocm.jpg", chromium="/usr/bin/chromium")
