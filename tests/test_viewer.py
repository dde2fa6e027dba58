"""The viewer without a browser: scene geometry against the model, replay input checks, the server's
refusals (only its own assets; no path from a request reaches the file system), the CLI's errors."""

from __future__ import annotations

import json
import math
import urllib.error
import urllib.request

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.cli import cli
from ocm.errors import DataError, RangeError
from ocm.lut import default_lut
from ocm.robot import kinematics as kin
from ocm.robot.model import Robot
from ocm.viewer import page, replay, scene, server


@pytest.fixture(scope="module")
def robot():
    return Robot("paper_fit", lut=default_lut)


@pytest.fixture(scope="module")
def served(robot):
    data = scene.pose_page(robot, [0.0] * 3, mode="interactive")
    httpd = server.serve(server.Viewer(robot, data))
    yield server.url(httpd)
    httpd.shutdown()
    httpd.server_close()


def get(url):
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


@pytest.fixture(scope="module")
def two():
    return Robot("two_segment_gripper", lut=default_lut)


def test_geometry_puts_the_tool_where_fk_does_and_columns_at_d_on_every_plate(robot, two):
    for rob, P in ((robot, [25e3, 3e3, 10e3]), (Robot(lut=default_lut), [10e3, 20e3, 0.0]), (two, [20e3, 0, 0, 0, 0, 15e3])):
        fk = rob.fk(np.array(P), saturate=True)
        g = scene.geometry(rob, fk.su)
        assert np.allclose(g["tool"], fk.position, atol=2e-6)
        plates = np.array(g["plates"])  # (1 + sum F, 4, 4)
        n = 0
        for k, seg in enumerate(rob.segments):
            for i in range(3):
                for j in range(seg.floors):
                    col = np.array(g["columns"][n])
                    n += 1
                    for end, plate in ((col[0], plates[1 + sum(s.floors for s in rob.segments[:k]) + j - 1]),
                                       (col[-1], plates[1 + sum(s.floors for s in rob.segments[:k]) + j])):
                        local = np.linalg.solve(plate, np.append(end, 1.0))[:3]  # in the plate's frame
                        assert abs(local[2]) < 2e-6  # in the plate's plane
                        g_i = seg.gamma1 + i * 2 * math.pi / 3
                        assert np.allclose(local[:2], [seg.d * math.cos(g_i), seg.d * math.sin(g_i)], atol=2e-6)
        assert n == len(g["columns"]) == len(scene.pose(rob, P)["strains"])


def test_ik_refuses_an_unreachable_target_and_reaches_a_reachable_one(robot):
    reach = robot.fk(np.array([12e3, 20e3, 4e3])).position
    ok = scene.ik(robot, reach)
    assert ok["reachable"] and ok["reason"] == "" and ok["distance_m"] < 1e-6
    far = scene.ik(robot, reach + [0.0, 0.0, 0.5])
    assert not far["reachable"] and far["reason"] and far["distance_m"] > 0.3
    with pytest.raises(RangeError, match="finite"):
        scene.ik(robot, [0.0, math.nan, 0.0])


def test_the_server_sends_its_assets_and_nothing_else(served):
    status, body = get(served + "assets/viewer.js")
    assert status == 200 and body == page.asset("viewer.js")
    for path in ("assets/../page.py", "assets/%2e%2e/page.py", "assets/..%2fpage.py", "../../../etc/passwd",
                 "assets/viewer.html", "assets/", "assets//etc/passwd", "%2e%2e/%2e%2e/etc/passwd", "page.py",
                 "static/viewer.js", "assets/three.LICENSE"):
        status, body = get(served + path)
        assert status == 404, path
        assert b"root:" not in body and b"import" not in body
    assert served.startswith("http://127.0.0.1:")


def test_an_exported_page_packs_the_data_and_three_js_and_names_no_url(robot, tmp_path):
    """The exported page's packed blocks unpack (gzip, base64) to the page's JSON data and to three.js
    itself; no src/href in it (the browser tests load such pages and draw them)."""
    import base64
    import gzip
    import json
    import re

    data = scene.pose_page(robot, [20e3, 0.0, 10e3], title="a </script> title")
    text = page.export(tmp_path / "a.html", data).read_text()
    blocks = dict(re.findall(r'<script id="(ocm-\w+)" type="[^"]+">(.*?)</script>', text, re.S))
    unpack = lambda b: gzip.decompress(base64.b64decode(b)).decode()  # noqa: E731
    assert json.loads(unpack(blocks["ocm-data"])) == json.loads(json.dumps(data))  # ("<\\/" reads as "</")
    assert unpack(blocks["ocm-three"]) == page.asset("three.min.js").decode()
    assert blocks["ocm-viewer"] == page.asset("viewer.js").decode()
    assert not re.search(r"\b(src|href)=", text.replace('href="data:,"', ""))
    assert len(text) < 0.5 * len(page.asset("three.min.js"))  # three.js alone was larger


def test_the_server_answers_fk_and_reports_bad_queries(served, robot):
    status, body = get(served + "api/fk?p_kPa=20,0,5&payload_g=100")
    assert status == 200
    got = json.loads(body)
    assert np.allclose(got["tool"], robot.fk(np.array([20e3, 0, 5e3]), payload_kg=0.1, saturate=True).position,
                       atol=1e-6)
    status, body = get(served + "api/fk?p_kPa=20,0")
    assert status == 400 and "p_kPa: expected 3" in json.loads(body)["error"]
    status, body = get(served + "api/fk?p_kPa=999,0,0")
    assert status == 400 and "regulator range" in json.loads(body)["error"]


def test_replay_refuses_what_is_not_a_run_log(tmp_path):
    with pytest.raises(DataError, match="not a directory"):
        replay.find_logs(tmp_path / "none")
    (tmp_path / "rom.csv").write_text("x_m,y_m\n1,2\n")
    with pytest.raises(DataError, match="no run log found.*circle_closed_loop.csv"):
        replay.find_logs(tmp_path)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,ref_x_world_m\n0,1\n")
    with pytest.raises(DataError, match="lacks ref_y_world_m"):
        replay.read_log(bad)


def test_cli_errors_name_the_flag(tmp_path):
    r = CliRunner().invoke(cli, ["view", "--robot", str(tmp_path / "no.toml"), "--export", str(tmp_path / "a.html")])
    assert r.exit_code == 2 and "--robot" in r.output and "no.toml" in r.output and "neither a built-in" in r.output
    (tmp_path / "rom.csv").write_text("x_world_m,y_world_m\n1,2\n")  # a CSV, but no run log
    r = CliRunner().invoke(cli, ["view", "--pressures", "1,2", "--export", str(tmp_path / "a.html")])
    assert r.exit_code != 0 and "--pressures" in r.output and "expected 3" in r.output
    r = CliRunner().invoke(cli, ["view", "--log", str(tmp_path), "--export", str(tmp_path / "a.html")])
    assert r.exit_code != 0 and "--log" in str(r.exception) and "no run log found" in str(r.exception)
    assert "ref_x_world_m" in str(r.exception)  # what was expected
    r = CliRunner().invoke(cli, ["view", "--export", str(tmp_path / "a.png")])
    assert r.exit_code != 0 and "--export" in str(r.exception) and ".html" in str(r.exception)


def test_quaternion_helper_is_what_the_page_is_built_on(robot):
    """The plates are the frames of eq. 26 at the floor fractions: the top plate is the tip frame."""
    fk = robot.fk(np.array([5e3, 25e3, 0.0]), saturate=True)
    g = scene.geometry(robot, fk.su)
    S, ux, uy = fk.su[0]
    assert np.allclose(g["plates"][-1], robot.base @ kin.segment_transform(S, ux, uy), atol=2e-6)


def test_ocm_scene_full_model_has_the_asked_length_and_the_per_layer_force():
    from ocm.design import PAPER
    from ocm.viewer.ocm_scene import OCMScene

    oc = OCMScene(PAPER)
    s = oc.state(-0.25, 15e3, 0.0)
    z = np.array(s["full"]["points"])[:, 2]
    assert abs((z.max() - z.min()) - PAPER.l0_m * 0.75) < 2e-6  # plates at both ends, length control
    assert abs(sum(np.array(s["full"]["layer_strain"]) + 1) * PAPER.l0_m / PAPER.N - PAPER.l0_m * 0.75) < 1e-7  # rounded to 1e-6
    assert s["layer"]["force_N"] == pytest.approx(float(oc.actuator.force(-0.25, 15e3)), rel=1e-12)
    assert len(s["full"]["facet_strain"]) == len(s["full"]["facets"])
    assert np.ptp(s["full"]["layer_strain"]) > 1e-3  # the end layers differ: the full model is not uniform
    bent = oc.state(-0.25, 15e3, 0.1)
    assert bent["full"]["moment_Nm"] > 0 and bent["layer"]["moment_Nm"] > 0
    with pytest.raises(RangeError, match="strain 0.9 is outside"):
        oc.state(0.9, 0.0)


def test_two_segment_robot_through_the_viewer_endpoints(two):
    v = server.Viewer(two, {})
    got = v.fk({"p_kPa": ["10,0,0,0,5,20"], "payload_g": ["50"]})
    assert np.allclose(got["tool"], two.fk(np.array([10e3, 0, 0, 0, 5e3, 20e3]), payload_kg=0.05,
                                           saturate=True).position, atol=1e-6)
    assert len(got["columns"]) == 3 * sum(s.floors for s in two.segments)
    with pytest.raises(RangeError, match="p_kPa: expected 6"):
        v.fk({"p_kPa": ["10,0,0"]})
    goal = two.fk(np.full(6, 20e3), saturate=True).position
    res = v.ik({"x_mm": [str(goal[0] * 1e3)], "y_mm": [str(goal[1] * 1e3)], "z_mm": [str(goal[2] * 1e3)]})
    assert res["reachable"] and res["distance_m"] < 1e-6


def test_a_robot_file_that_does_not_load_is_named(tmp_path):
    bad = tmp_path / "robot.toml"
    bad.write_text("[robot]\nsegments = 3\nfloors = 2\n")
    r = CliRunner().invoke(cli, ["view", "--robot", str(bad), "--export", str(tmp_path / "a.html")])
    assert r.exit_code == 2 and "Invalid value for --robot" in r.output
    assert "segments" in r.output and "floors" in r.output  # what is wrong, and the unknown key
    bad.write_text("[robot\n")
    r = CliRunner().invoke(cli, ["view", "--robot", str(bad), "--export", str(tmp_path / "a.html")])
    assert r.exit_code == 2 and "--robot" in r.output and "not valid TOML" in r.output

