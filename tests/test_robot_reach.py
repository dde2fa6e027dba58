"""IK on the whole reachable set: every workspace row solves, least pressures at a stop, the reach
tolerance, and the nearest reachable point of a refused target against brute force.

Three robots cover both regimes: the built-in ``paper`` (one segment) and ``two_segment_gripper``
(99 % of their 16^3 workspace at a strain stop), and the paper robot on OCMs with k_b and k_h six
times stiffer (``stiff``: almost no row at a stop), each with and without a 250 g payload. LUTs are
coarse (built in about a second): the checks are identities of the robot model on whatever tables
it is given (FK of the IK's pressures reaches the target), not of the tables' accuracy.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from ocm.design import PAPER, design_to_toml
from ocm.errors import RangeError
from ocm.lut import LUTGrid, build_lut
from ocm.robot import inverse as inv
from ocm.robot.config import BUILTIN
from ocm.robot.model import Robot
from ocm.robot.workspace import pressure_grid

GRID = LUTGrid(n_strain=33, pressure_step_Pa=10e3, n_force=33, n_bend_strain=9, n_bend_angle=9,
               bend_pressure_step_Pa=20e3, n_bend_moment=9)
STIFF = PAPER.replace(k_b_N_per_m=6 * PAPER.k_b_N_per_m, k_h_N=6 * PAPER.k_h_N, name="stiff6")


def _lut(design):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the coarse grid trips the accuracy self-check
        return build_lut(design, GRID, progress=False)


@pytest.fixture(scope="module")
def robots(tmp_path_factory):
    """name -> Robot: paper, two_segment_gripper, stiff (paper robot, OCMs 6x stiffer), stiff_two."""
    path = tmp_path_factory.mktemp("design") / "stiff6.toml"
    path.write_text(design_to_toml(STIFF))
    soft, stiff = _lut(PAPER), _lut(STIFF)
    out = {}
    for name, base in (("paper", "paper"), ("two_segment_gripper", "two_segment_gripper"),
                       ("stiff", "paper"), ("stiff_two", "two_segment_gripper")):
        cfg = BUILTIN[base]
        if name.startswith("stiff"):
            cfg = cfg.replace(segments=[dict(s.model_dump(), design=str(path)) for s in cfg.segments], name=name)
        out[name] = Robot(cfg, lut=stiff if name.startswith("stiff") else soft)
    return out


def _rows(robot, payload):
    """The workspace sweep's pressures and tool points, the points rounded as workspace.csv writes them."""
    grid = pressure_grid(robot.K)
    fk = robot.fk(grid, payload_kg=payload, saturate=True)
    return grid, np.array([[float(f"{v:.9g}") for v in x] for x in fk.position]), fk.saturated


@pytest.mark.parametrize("payload", [0.0, 0.25])
@pytest.mark.parametrize("name", ["paper", "two_segment_gripper", "stiff", "stiff_two"])
def test_every_workspace_row_solves(robots, name, payload):
    robot = robots[name]
    grid, x, saturated = _rows(robot, payload)
    if name.startswith("stiff"):
        assert saturated.mean() < 0.05  # the unsaturated regime
    else:
        assert saturated.mean() > 0.95  # the saturated regime
    ik = robot.ik(x, payload_kg=payload, strict=False)
    assert ik.reachable.all(), ik.reason[~ik.reachable][:3]
    back = robot.fk(ik.pressures, payload_kg=payload, saturate=True)
    assert np.linalg.norm(back.position - x, axis=-1).max() < 1e-6
    assert np.all((ik.pressures >= robot.p_min) & (ik.pressures <= robot.p_max))
    if robot.K == 1:  # unique configuration: the least pressures, equal to the grid's where no floor is at a stop
        assert np.all(ik.pressures <= grid + 1e-3)
        free = ~saturated
        assert np.abs(ik.pressures[free] - grid[free]).max() < 1e-3


@pytest.mark.parametrize("name", ["stiff_two", "two_segment_gripper"])
def test_ik_of_fk_with_every_channel_pressurised_on_two_segments(robots, name):
    """Tool points of random pressures on all six channels (not only the base sweep's): IK finds
    every one, on the stiff robot and on the literal one (almost every column at a stop, where the
    pressures have no slope: the last stage descends on the column lengths), with least pressures:
    lowering any pressure by 5 Pa moves the point."""
    robot = robots[name]
    P = np.random.default_rng(0).uniform(robot.p_min, robot.p_max, (60, 6))
    P[0] = [5e3, 0.0, 0.0, 0.0, 0.0, 5e3]  # a target the viewer's user dragged to, once refused
    fk = robot.fk(P, saturate=True)
    x = fk.position
    if name == "two_segment_gripper":
        assert fk.saturated.mean() > 0.9
    ik = robot.ik(x, strict=False)
    assert ik.reachable.all(), ik.reason[~ik.reachable][:3]
    assert np.linalg.norm(robot.fk(ik.pressures, saturate=True).position - x, axis=-1).max() < 1e-6
    for i in range(6):
        lower = ik.pressures.copy()
        movable = lower[:, i] > robot.p_min + 5.0
        lower[:, i] -= 5.0
        moved = np.linalg.norm(robot.fk(lower[movable], saturate=True).position - x[movable], axis=-1)
        assert np.all(moved > 1e-7), (i, moved.min())


@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_pressures_at_a_stop_are_the_least(robots, name):
    """Lowering any column's pressure by 5 Pa (where above pressure_min) moves the tool point: none
    of the IK's pressures lies inside the flat part of a stop."""
    robot = robots[name]
    grid, x, saturated = _rows(robot, 0.0)
    rows = np.flatnonzero(saturated)[::40]
    ik = robot.ik(x[rows], strict=False)
    assert ik.reachable.all()
    for i in range(3 * robot.K):
        lower = ik.pressures.copy()
        movable = lower[:, i] > robot.p_min + 5.0
        lower[:, i] -= 5.0
        moved = np.linalg.norm(robot.fk(lower[movable], saturate=True).position - x[rows][movable], axis=-1)
        assert np.all(moved > 1e-7), (i, moved.min())
    if robot.K == 1:  # and the grid's own pressures are at least as high at every column
        assert np.all(ik.pressures <= grid[rows] + 1e-3)
        assert (ik.pressures < grid[rows] - 100.0).any()  # at a stop the grid pressure was more than needed


def test_ik_of_fk_at_a_pressure_minimum(robots):
    robot = robots["paper"]
    for P in ([0.0, 2000.0, 4000.0], [0.0, 0.0, 0.0], [0.0, 0.0, 30000.0]):
        x = robot.fk(P, saturate=True).position
        ik = robot.ik(x)
        assert ik.reachable and np.linalg.norm(robot.fk(ik.pressures, saturate=True).position - x) < 1e-6
        assert ik.pressures[0] == robot.p_min


def test_reach_tolerance_at_a_stop(robots):
    """A target beyond the stop by less than REACH_TOL is reachable; by 0.1 mm it is refused, and the
    refusal names a nearest point at a printed distance that is not 0.00 mm."""
    robot = robots["paper"]
    P = np.array([0.0, 30000.0, 30000.0])  # two columns at the +0.6 stop
    fk = robot.fk(P, saturate=True)
    assert fk.saturated
    down = fk.position - robot.fk([0.0, 0.0, 0.0], saturate=True).position
    out = down / np.linalg.norm(down)  # away from the rest point: out of the workspace here
    near = fk.position + 0.5 * inv.REACH_TOL * out
    ik = robot.ik(near)
    assert ik.reachable and np.linalg.norm(robot.fk(ik.pressures, saturate=True).position - near) <= inv.REACH_TOL
    # flagged as clamped, and to what: the reached point is the FK of the pressures returned
    assert ik.clamped and 0.1 * inv.REACH_TOL < ik.clamp_distance <= inv.REACH_TOL
    assert np.allclose(ik.position, robot.fk(ik.pressures, saturate=True).position, atol=1e-12)
    assert not robot.ik(fk.position).clamped
    far = fk.position + 1e-4 * out
    assert not robot.ik(far, strict=False).reachable
    with pytest.raises(RangeError, match="nearest reachable point") as exc:
        robot.ik(far)
    text = str(exc.value)
    assert "(0.00 mm away)" not in text and " mm away" in text
    dist_mm = float(text.split("m (")[1].split(" mm away")[0])
    assert 0.0 < dist_mm <= 0.1 + 1e-6


def _brute_force_points(robot, levels):
    """Tool points (M, 3) of the FK of every point of a pressure grid with ``levels`` per channel."""
    axis = np.linspace(robot.p_min, robot.p_max, levels)
    grid = np.stack(np.meshgrid(*([axis] * (3 * robot.K)), indexing="ij"), -1).reshape(-1, 3 * robot.K)
    return robot.fk(grid, saturate=True).position


@pytest.mark.parametrize("name", ["paper", "stiff", "two_segment_gripper"])
def test_nearest_point_against_brute_force(robots, name):
    """Refused targets around the workspace: the nearest point named is reachable (the FK of the
    pressures named) and no farther than the best of a fine pressure grid's FK plus 0.5 mm."""
    robot = robots[name]
    rng = np.random.default_rng(11)
    rest = robot.fk(np.zeros(3 * robot.K), saturate=True).position
    targets = rest + rng.normal(size=(12, 3)) * [0.1, 0.1, 0.06]
    refused = ~robot.ik(targets, strict=False).reachable
    assert refused.sum() >= 4
    grid_points = _brute_force_points(robot, 61 if robot.K == 1 else 7)
    for t in targets[refused][:4]:
        P, pt = robot.nearest_reachable(t)
        assert np.linalg.norm(robot.fk(P, saturate=True).position - pt) < 1e-9
        d, d_bf = float(np.linalg.norm(pt - t)), float(np.linalg.norm(grid_points - t, axis=-1).min())
        assert inv.REACH_TOL < d <= d_bf + 0.5e-3, (t, d, d_bf)


@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_batch_cli_on_the_workspace_output(robots, name, tmp_path, monkeypatch):
    """As a user would: `ocm robot workspace`, then its workspace.csv fed to `ocm robot ik --targets`
    and `ocm robot fk --pressures-file`: every row ok, the FK of the IK's pressures at the row's point,
    and the batch FK reproduces the workspace's poses."""
    import csv

    from click.testing import CliRunner

    import ocm.lut
    from ocm.cli import cli

    lut = robots[name].luts[0]
    monkeypatch.setattr(ocm.lut, "default_lut", lambda design: lut)
    run = CliRunner().invoke
    res = run(cli, ["robot", "workspace", "--robot", name, "--out", str(tmp_path), "--no-plot"])
    assert res.exit_code == 0, res.output
    ws = list(csv.DictReader((tmp_path / "workspace.csv").open()))
    assert len(ws) == 4096
    res = run(cli, ["robot", "ik", "--robot", name, "--targets", str(tmp_path / "workspace.csv"),
                    "--out", str(tmp_path / "ik.csv")])
    assert res.exit_code == 0, res.output
    ik = list(csv.DictReader((tmp_path / "ik.csv").open()))
    assert len(ik) == 4096 and all(r["ok"] == "1" and r["error"] == "" for r in ik)
    K = robots[name].K
    P = np.array([[float(r[f"p{i + 1}_Pa"]) for i in range(3 * K)] for r in ik])
    x = np.array([[float(r[c]) for c in ("x_world_m", "y_world_m", "z_world_m")] for r in ws])
    back = robots[name].fk(P, saturate=True).position
    assert np.linalg.norm(back - x, axis=-1).max() < 1e-6
    res = run(cli, ["robot", "fk", "--robot", name, "--pressures-file", str(tmp_path / "workspace.csv"),
                    "--out", str(tmp_path / "fk.csv"), "--saturate"])
    assert res.exit_code == 0, res.output
    fk = list(csv.DictReader((tmp_path / "fk.csv").open()))
    assert all(r["ok"] == "1" for r in fk)
    for col in ("x_world_m", "z_world_m", "qw_world", "tilt_base_rad", "saturated"):
        assert np.allclose([float(r[col]) for r in fk], [float(r[col]) for r in ws], atol=1e-8)
    # without --saturate the rows at a stop are errors that say which flag to use
    res = run(cli, ["robot", "fk", "--robot", name, "--pressures-file", str(tmp_path / "workspace.csv"),
                    "--out", str(tmp_path / "fk2.csv")])
    rows = list(csv.DictReader((tmp_path / "fk2.csv").open()))
    sat = [r for r, w in zip(rows, ws) if w["saturated"] == "1"]
    assert sat and all(r["ok"] == "0" and "--saturate" in r["error"] for r in sat)


def test_batch_ik_reports_unreachable_rows_and_bad_files(robots, tmp_path, monkeypatch):
    from click.testing import CliRunner

    import ocm.lut
    from ocm.cli import cli

    lut = robots["paper"].luts[0]
    monkeypatch.setattr(ocm.lut, "default_lut", lambda design: lut)
    x = robots["paper"].fk([1000.0, 0.0, 2000.0]).position
    (tmp_path / "t.csv").write_text("x_m,y_m,z_m\n" + ",".join(repr(float(v)) for v in x) + "\n0.5,0,-0.1\n")
    res = CliRunner().invoke(cli, ["robot", "ik", "--targets", str(tmp_path / "t.csv"), "--out",
                                   str(tmp_path / "o.csv")])
    assert res.exit_code == 0 and "1 ok, 1 with an error" in res.output
    lines = (tmp_path / "o.csv").read_text().splitlines()
    assert lines[0] == "x_world_m,y_world_m,z_world_m,p1_Pa,p2_Pa,p3_Pa,ok,error,clamp_distance_m"
    assert [float(v) for v in lines[1].split(",")[3:6]] == pytest.approx([1000.0, 0.0, 2000.0], abs=1e-3)
    assert lines[2].split(",")[3:7] == ["", "", "", "0"] and "strain" in lines[2]
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    res = CliRunner().invoke(cli, ["robot", "ik", "--targets", str(tmp_path / "bad.csv"), "--out",
                                   str(tmp_path / "o.csv")])
    assert res.exit_code != 0 and "--targets" in res.output and "x_m or x_world_m" in res.output


def test_compiled_and_numpy_least_pressures_agree(robots):
    """The compiled column solve (fast_ik.least_pressure) and the numpy reference's
    (robot_oracle.least_pressures) on rows at a stop, at a pressure minimum and refused, with and
    without payload."""
    from robot_oracle import Reference

    fast_robot = robots["paper"]
    numpy_robot = Reference(fast_robot)
    grid, x, saturated = _rows(fast_robot, 0.25)
    pick = np.concatenate([np.flatnonzero(saturated)[::97], np.flatnonzero(~saturated)])
    targets = np.concatenate([x[pick], [[0.3, 0.0, -0.2], [0.0, 0.0, -0.35]]])
    a = fast_robot.ik(targets, payload_kg=0.25, strict=False)
    b = numpy_robot.ik(targets, payload_kg=0.25)
    assert a.reachable.tolist() == b.reachable.tolist() and a.reason.tolist() == b.reason.tolist()
    assert a.reachable[:-2].all() and not a.reachable[-2:].any()
    assert np.abs(a.pressures - b.pressures).max() < 1e-5
    assert np.abs(a.position - b.position).max() < 1e-9


def test_cli_warns_when_a_command_is_clamped(robots, tmp_path, monkeypatch):
    from click.testing import CliRunner

    import ocm.lut
    from ocm.cli import cli

    robot = robots["paper"]
    monkeypatch.setattr(ocm.lut, "default_lut", lambda design: robot.luts[0])
    fk = robot.fk([0.0, 30000.0, 30000.0], saturate=True)
    out = fk.position - robot.fk([0.0, 0.0, 0.0]).position
    near = fk.position + 0.5e-6 * out / np.linalg.norm(out)
    res = CliRunner().invoke(cli, ["robot", "ik", "--target", ",".join(repr(float(v)) for v in near), "--json"])
    assert res.exit_code == 0, res.output
    assert "warning: --target is" in res.output and "clamped to (" in res.output
    data = json.loads(res.output[res.output.index("{"):])
    assert data["clamped"] is True and 1e-9 < data["clamp_distance_m"] <= 1e-6
    res = CliRunner().invoke(cli, ["robot", "workspace", "--out", str(tmp_path), "--no-plot", "--max-pressure",
                                   "50000", "--step", "20000"])
    assert res.exit_code == 0, res.output
    assert "--max-pressure 50000 Pa is above the robot's pressure_max_Pa = 40000 Pa: clamped" in res.output
    levels = {float(r.split(",")[0]) for r in (tmp_path / "workspace.csv").read_text().splitlines()[1:]}
    assert levels == {0.0, 20000.0, 40000.0}


def test_threaded_ik_equals_serial(robots):
    from ocm.robot import fast_ik

    robot = robots["paper"]
    _, x, _ = _rows(robot, 0.25)
    x = np.concatenate([x, [[0.3, 0.0, -0.2], [0.0, 0.0, 0.3]]])  # two refused: a pressure, no arc
    args = (x, np.array([0.25 + robot.config.tool_mass_kg]), np.zeros((1, 3)), np.zeros((1, 3)), robot._rest,
            robot._sg, robot._fr, *robot._tables, robot.base, robot._has_tool, 0.0, 40e3, 1e-12, inv.REACH_TOL, 100)
    serial, threaded = fast_ik.ik_batch(*args), fast_ik.ik_run(*args, parts=7)
    assert all(np.array_equal(a, b) for a, b in zip(serial, threaded)) and len(threaded) == 11
    assert serial[-1] == 2 and serial[7][-1, 4] == 1 and serial[7][-2, 0] != 0


def test_pressures_for_keeps_the_controllers_contract_at_a_stop(robots):
    """pressures_for refuses a configuration with an OCM at a stop unless at_stops=True (the IK's
    case); with it, the least pressures hold the configuration (their FK reproduces it)."""
    robot = robots["paper"]
    fk = robot.fk(np.array([[0.0, 30000.0, 30000.0], [1000.0, 500.0, 1500.0]]), saturate=True)
    assert fk.saturated.tolist() == [True, False]
    P, _, _, ok, reason = robot.pressures_for(fk.su)
    assert ok.tolist() == [False, True] and "strain stop" in reason[0] and "at_stops=True" in reason[0]
    P, _, _, ok, _ = robot.pressures_for(fk.su, at_stops=True)
    assert ok.all() and P[0, 1] < 30000.0 - 100.0
    assert np.abs(robot.fk(P, saturate=True).su - fk.su).max() < 1e-9


@pytest.mark.parametrize("name", ["paper", "two_segment_gripper"])
def test_per_target_payloads_and_a_refusal_among_them(robots, name):
    robot = robots[name]
    m = np.array([0.1, 0.2, 0.0])
    P = np.array([[1000.0, 0.0, 2000.0], [0.0, 500.0, 800.0], [300.0, 300.0, 300.0]])
    P = np.concatenate([P, np.zeros((3, 3 * robot.K - 3))], axis=1)
    x = robot.fk(P, payload_kg=m).position
    ik = robot.ik(x, payload_kg=m)
    assert ik.reachable.all() and np.abs(robot.fk(ik.pressures, payload_kg=m).position - x).max() < 1e-6
    x[1] += [0.3, 0.0, 0.0]
    with pytest.raises(RangeError, match=r"target \[.*nearest reachable point .* mm away\) at pressures"):
        robot.ik(x, payload_kg=m, f_ext=np.zeros((3, 3)))
