"""`ocm sweep`: runs on a real dask LocalCluster (2 worker processes; 1 worker in-process for the
comparison), the Parquet schema and metadata, resume, failure rows, determinism across worker
counts, Ctrl-C by a signal in a subprocess, the spec's errors, the plot and its Pareto front."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from ocm.cli import cli
from ocm.errors import DataError, DesignError, OcmError, RangeError
from ocm.sweep import runner, sweep_from_dict
from ocm.sweep.plot import display, pareto_front

# the paper robot at two column radii, with no tool and with a 2 kg tool (beyond what it holds:
# the workspace item fails on those points, the payload item reports 0 kg)
SPEC = {
    "name": "test",
    "compute": ["actuator", "workspace", "payload"],
    "axes": {"tool_mass_kg": [0.0, 2.0], "d_m": [0.05, 0.06]},
    "workspace": {"step_Pa": 15000.0},
    "payload": {"max_kg": 4.0, "resolution_kg": 0.01},
}


def _rows(table):
    """The rows without the one column that is not a result (wall time)."""
    return [{k: v for k, v in r.items() if k != "elapsed_s"} for r in table.to_pylist()]


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "r.parquet"
    summary = runner.run(sweep_from_dict(SPEC), out, workers=2, processes=True, progress=False)
    return out, summary


def test_schema_and_metadata(two_workers):
    out, summary = two_workers
    assert (summary.total, summary.done, summary.ran, summary.failed, summary.status) == (4, 4, 4, 2, "complete")
    table, meta = runner.read_results(out)
    sch = table.schema
    assert sch.names[:3] == ["point", "tool_mass_kg", "d_m"] and sch.names[-2:] == ["error", "elapsed_s"]
    assert {"h_max_m", "blocked_force_30kPa_N", "l_max_m", "saturated_fraction", "payload_capacity_kg"} <= set(sch.names)
    assert sch.field("point").type == pa.int64() and sch.field("error").type == pa.string()
    assert all(sch.field(n).type == pa.float64() for n in ("d_m", "extent_z_m", "payload_capacity_kg"))
    assert table.column("point").to_pylist() == [0, 1, 2, 3]
    # product order, the last axis fastest
    assert table.column("tool_mass_kg").to_pylist() == [0.0, 0.0, 2.0, 2.0]
    assert table.column("d_m").to_pylist() == [0.05, 0.06, 0.05, 0.06]
    import ocm

    assert meta["spec"]["axes"] == SPEC["axes"] and meta["spec"]["compute"] == SPEC["compute"]
    assert meta["spec"]["workspace"]["step_Pa"] == 15000.0  # the validated spec, defaults filled in
    assert meta["versions"]["ocm"] == ocm.__version__ and meta["versions"]["ocm_model"] == ocm.MODEL_VERSION
    assert meta["versions"]["pyarrow"] == pa.__version__ and meta["versions"]["dask"]
    assert meta["host"] and meta["started_utc"] <= meta["written_utc"] and meta["workers"] == 2
    assert (meta["status"], meta["points_total"], meta["points_done"], meta["points_failed"]) == ("complete", 4, 4, 2)
    # the file is plain Parquet for any reader
    assert pq.read_metadata(out).num_rows == 4


def test_paper_row_equals_ocm_actuator_info(two_workers):
    out, _ = two_workers
    info = json.loads(CliRunner().invoke(cli, ["actuator", "info", "--json"]).output)
    table, _ = runner.read_results(out)
    for row in table.to_pylist():  # no axis changes the design: every row is the paper design
        assert row["h_max_m"] == info["h_max_m"] and row["eps_star"] == info["eps_star"]
        assert row["rest_volume_m3"] == info["rest_volume_m3"] and row["effective_area_m2"] == info["effective_area_m2"]
        assert row["axial_stiffness_at_rest_N_per_m"] == info["axial_stiffness_at_rest_N_per_m"]
        assert [row[f"blocked_force_{p}kPa_N"] for p in (10, 20, 30)] == \
               [info["blocked_force_N"][str(p * 1000)] for p in (10, 20, 30)]


def test_workspace_row_equals_ocm_robot_workspace(two_workers, tmp_path):
    out, _ = two_workers
    r = CliRunner().invoke(cli, ["robot", "workspace", "--out", str(tmp_path), "--step", "15000", "--no-plot"])
    assert r.exit_code == 0, r.output
    rom = json.loads((tmp_path / "rom.json").read_text())
    row = runner.read_results(out)[0].to_pylist()[1]  # d_m = 0.06, no tool: the built-in paper robot
    assert (row["d_m"], row["tool_mass_kg"]) == (0.06, 0.0)
    assert [row["extent_x_m"], row["extent_y_m"], row["extent_z_m"]] == rom["extent_m"]
    assert (row["l_max_m"], row["theta_max_rad"], row["saturated_fraction"]) == \
           (rom["l_max_m"], rom["theta_max_rad"], rom["saturated_fraction"])
    # a smaller column radius bends further (theta ~ dl / d)
    assert runner.read_results(out)[0].to_pylist()[0]["theta_max_rad"] > row["theta_max_rad"]


def test_failing_points_record_their_error_and_the_sweep_goes_on(two_workers):
    out, _ = two_workers
    rows = runner.read_results(out)[0].to_pylist()
    for r in rows[:2]:
        assert r["error"] is None and r["l_max_m"] > 0 and r["payload_capacity_kg"] > 0
    for r in rows[2:]:  # the 2 kg tool: the workspace raised, its columns are null; the payload item ran
        assert r["error"].startswith("workspace: RangeError: payload 0 kg is beyond what robot")
        assert r["l_max_m"] is None and r["extent_x_m"] is None
        assert r["payload_capacity_kg"] == 0.0 and r["h_max_m"] is not None


def test_payload_capacity_is_the_hold_limit(two_workers):
    """At the capacity the straight robot holds; one resolution step (0.01 kg) above it, it does not."""
    from ocm.lut import default_lut
    from ocm.robot.model import Robot

    cap = runner.read_results(two_workers[0])[0].to_pylist()[1]["payload_capacity_kg"]
    robot = Robot("paper", lut=default_lut)
    robot.check_hold(cap)
    with pytest.raises(RangeError, match="beyond what robot"):
        robot.check_hold(cap + 0.01)
    assert 0.5 < cap < 4.0


def test_one_worker_gives_the_same_rows_and_resume_skips_done_points(two_workers, tmp_path):
    out2, _ = two_workers
    full, meta = runner.read_results(out2)
    # a file holding the first two points only (as an interrupted run leaves it)
    part = tmp_path / "r.parquet"
    pq.write_table(full.slice(0, 2), part)
    s = runner.run(sweep_from_dict(SPEC), part, workers=1, processes=False, progress=False)
    assert (s.ran, s.done, s.total) == (2, 4, 4)
    resumed, meta1 = runner.read_results(part)
    assert _rows(resumed) == _rows(full)  # 1 worker (in-process) for points 2-3 == 2 worker processes
    assert meta1["workers"] == 1 and meta1["status"] == "complete"
    # the complete file: nothing to run (no cluster started)
    again = runner.run(sweep_from_dict(SPEC), part, workers=1, processes=False, progress=False)
    assert (again.ran, again.done) == (0, 4)
    # another spec does not resume into it
    other = {**SPEC, "axes": {"tool_mass_kg": [0.0], "d_m": [0.05, 0.06]}}
    with pytest.raises(DataError, match="holds the results of another spec"):
        runner.run(sweep_from_dict(other), part, workers=1, processes=False, progress=False)


CTRL_C = textwrap.dedent("""
    import signal, sys, threading, time
    from pathlib import Path
    from ocm.sweep import runner, sweep_from_dict
    from ocm.sweep.menu import run_point

    out, release = Path(sys.argv[1]), Path(sys.argv[2])  # a module (not __main__): tasks refer to point by name
    lock, started = threading.Lock(), [0]

    def point(sweep, p):  # the first two points run; the others wait until the test releases them
        with lock:
            started[0] += 1
            mine = started[0]
        while mine > 2 and not release.exists():
            time.sleep(0.01)
        return run_point(sweep, p)

    def main():
        # Ctrl-C raises KeyboardInterrupt even if this process was started with SIGINT ignored
        # (a background job of a non-interactive shell)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        spec = {"name": "ctrl-c", "compute": ["actuator"],
                "axes": {"d_m": [0.05, 0.051, 0.052, 0.053, 0.054, 0.055]}}
        try:
            runner.run(sweep_from_dict(spec), out, workers=2, processes=False, progress=False, checkpoint_s=0.0,
                       point_fn=point)
        except KeyboardInterrupt:
            sys.exit(130)
""")


def test_ctrl_c_leaves_a_valid_partial_file_that_resumes(tmp_path):
    out, release = tmp_path / "c.parquet", tmp_path / "release"
    (tmp_path / "ctrl_c_sweep.py").write_text(CTRL_C)
    proc = subprocess.Popen([sys.executable, "-c", "import ctrl_c_sweep; ctrl_c_sweep.main()", str(out), str(release)],
                            stderr=subprocess.PIPE, text=True, cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"})
    try:
        deadline = time.monotonic() + 240  # a guard against a hang, not a verdict
        meta = {}
        while meta.get("points_done") != 2:
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.poll() else "hang"
            time.sleep(0.05)
            if out.exists():
                meta = runner.read_results(out)[1]
        proc.send_signal(signal.SIGINT)
        while meta.get("status") != "interrupted":  # written before the run lets go of its workers
            assert time.monotonic() < deadline
            time.sleep(0.05)
            meta = runner.read_results(out)[1]
        release.touch()
        assert proc.wait(timeout=120) == 130
    finally:
        proc.kill()
    table, meta = runner.read_results(out)
    assert (meta["points_done"], meta["points_total"], table.num_rows) == (2, 6, 2)
    assert all(r["error"] is None and r["h_max_m"] > 0 for r in table.to_pylist())
    spec = json.loads(pq.read_schema(out).metadata[b"ocm.sweep"])["spec"]
    s = runner.run(sweep_from_dict(spec), out, workers=1, processes=False, progress=False)
    assert (s.ran, s.done) == (4, 6)
    assert runner.read_results(out)[0].column("point").to_pylist() == list(range(6))


def test_squirm_item_brackets_the_loss_of_stability(tmp_path):
    """The paper design at l0: stable 100 Pa below the squirm pressure, unstable 100 Pa above it
    (docs/model.md: negative from 14.6 kPa at l0); a stiffer hinge squirms later."""
    from ocm.design import PAPER
    from ocm.stack import Stack

    spec = {"compute": ["squirm"], "axes": {"k_h_N": [0.1, 0.3]}, "squirm": {"resolution_Pa": 100.0}}
    s = runner.run(sweep_from_dict(spec), tmp_path / "s.parquet", workers=1, processes=False, progress=False)
    assert s.failed == 0
    rows = runner.read_results(tmp_path / "s.parquet")[0].to_pylist()
    p = rows[0]["squirm_pressure_Pa"]
    assert 14.0e3 < p < 15.0e3 and rows[1]["squirm_pressure_Pa"] > p
    st = Stack(PAPER)
    assert st.stability(st.solve(PAPER.l0_m, p - 100.0)) > 0 > st.stability(st.solve(PAPER.l0_m, p + 100.0))
    assert rows[0]["stack_eigenvalue_at_max_N_per_m"] < 0 < rows[0]["stack_fold_margin_at_max_rad"]


# ------------------------------------------------------------------ the spec's errors (no cluster)
@pytest.mark.parametrize("change, message", [
    ({"axes": {"L_mm": [0.03]}}, r"axes\.L_mm: unknown key; an axis is one of the design keys L_m, theta_d_rad"),
    ({"axis": {"L_m": [0.03]}}, r"axis: unknown key"),
    ({"axes": {"L_m": []}}, r"axes\.L_m = \[\]: an empty axis"),
    ({"axes": {"L_m": {"start": 0.02, "stop": 0.03, "num": 0}}}, r"axes\.L_m.*num = 0: an empty axis"),
    ({"axes": {"L_m": {"start": 0.03, "stop": 0.02, "step": 0.001}}}, r"axes\.L_m.*an empty axis"),
    ({"axes": {"N": [10, 10.5]}}, r"axes\.N: value 10\.5: N takes integers"),
    ({"axes": {"k_b_N_per_m": {"uniform": [1000.0, 1600.0]}}}, r"random draws: set samples"),
    ({"compute": ["actuator", "actuator"]}, r"compute lists actuator more than once"),
    ({"compute": ["actuator", "squirms"]}, r"compute = 'squirms': not on the menu \(allowed: actuator, lut"),
    ({"axes": {"L_m": [0.03, 0.005], "theta_d_rad": [0.39, 1.6]}},
     r"3 of 4 points are outside the valid range:\n"
     r"point 1 \(L_m = 0\.03, theta_d_rad = 1\.6\): design: theta_d_rad = 1\.6: Input should be less than"),
    ({"axes": {"d_m": [0.06, -0.01]}}, r"point 1 \(d_m = -0\.01\): robot: segments\.0\.d_m = -0\.01"),
])
def test_spec_errors_name_the_key(change, message):
    with pytest.raises(DesignError, match=message):
        sweep_from_dict({"compute": ["actuator"]} | change)


def test_out_of_range_point_is_named_with_the_design_check():
    with pytest.raises(DesignError) as exc:
        sweep_from_dict({"compute": ["actuator"], "axes": {"L_m": [0.03, 0.005]}})
    assert "point 1 (L_m = 0.005): design: " in str(exc.value) and "h_max = L tan(theta_d)" in str(exc.value)


def test_random_draws_come_from_the_seed_and_cross_the_grid():
    spec = {"compute": ["actuator"], "seed": 7, "samples": 3,
            "axes": {"N": [9, 10], "k_b_N_per_m": {"uniform": [1000.0, 1600.0]}, "n": {"integers": [4, 6]}}}
    sw = sweep_from_dict(spec)
    rng = np.random.default_rng(7)
    kb, n = rng.uniform(1000.0, 1600.0, 3), rng.integers(4, 6, 3, endpoint=True)
    assert [p.values["N"] for p in sw.points] == [9, 9, 9, 10, 10, 10]
    assert [p.values["k_b_N_per_m"] for p in sw.points] == kb.tolist() * 2
    assert [p.values["n"] for p in sw.points] == n.tolist() * 2
    assert sweep_from_dict(spec).digest == sw.digest != sweep_from_dict(spec | {"seed": 8}).digest
    assert [p.values for p in sweep_from_dict(spec | {"seed": 8}).points] != [p.values for p in sw.points]


def test_range_by_step_includes_both_ends():
    sw = sweep_from_dict({"compute": ["actuator"], "axes": {"N": {"start": 8, "stop": 12, "step": 2},
                                                            "L_m": {"start": 0.028, "stop": 0.032, "num": 3}}})
    assert [(p.values["N"], p.values["L_m"]) for p in sw.points][:4] == [(8, 0.028), (8, 0.03), (8, 0.032), (10, 0.028)]
    assert len(sw.points) == 9


def test_unreachable_scheduler_times_out_with_a_message():
    t0 = time.monotonic()
    with pytest.raises(OcmError, match=r"--scheduler tcp://127\.0\.0\.1:9: no dask scheduler answered within 1 s"):
        runner.connect("tcp://127.0.0.1:9", None, timeout_s=1.0)
    assert time.monotonic() - t0 < 60


def test_a_running_scheduler_is_used_by_its_address(tmp_path):
    client, cluster = runner.connect(None, 1, processes=False)  # "an existing cluster"
    try:
        spec = {"compute": ["actuator"], "axes": {"N": [9, 10]}}
        s = runner.run(sweep_from_dict(spec), tmp_path / "a.parquet", scheduler=cluster.scheduler_address,
                       progress=False)
        table, meta = runner.read_results(tmp_path / "a.parquet")
        assert (s.ran, s.failed, meta["scheduler"], meta["workers"]) == (2, 0, cluster.scheduler_address, 1)
        assert table.column("eps_star").to_pylist() == pytest.approx(  # eps* = N L tan(theta_d) / l0 - 1
            [9 * 0.03 * np.tan(np.pi / 8) / 0.04 - 1, 10 * 0.03 * np.tan(np.pi / 8) / 0.04 - 1], rel=1e-14)
        assert client.status == "running"  # the sweep's own client closed, the cluster's untouched
    finally:
        client.close()
        cluster.close()


def test_local_cluster_listens_on_localhost_only():
    client, cluster = runner.connect(None, 1, processes=False)
    try:
        servers = [cluster.scheduler, *cluster.workers.values()]
        addresses = {sock.getsockname()[0] for srv in servers for sock in srv.http_server._sockets.values()}
        assert addresses == {"127.0.0.1"}
    finally:
        client.close()
        cluster.close()


def test_cli_errors(tmp_path):
    r = CliRunner().invoke(cli, ["sweep", "nothing.toml", "--out", "x.parquet"])
    assert r.exit_code != 0 and "nothing.toml: file not found" in str(r.exception)
    spec = tmp_path / "s.toml"
    spec.write_text('compute = ["actuator"]\n[axes]\nN = [9, 10]\n')
    r = CliRunner().invoke(cli, ["sweep", str(spec), "--out", str(tmp_path / "s.parquet"), "--scheduler",
                                 "tcp://127.0.0.1:9", "--timeout", "1"])
    assert "--scheduler tcp://127.0.0.1:9: no dask scheduler answered within 1 s" in str(r.exception)
    assert not (tmp_path / "s.parquet").exists()
    r = CliRunner().invoke(cli, ["sweep", "nothing.toml", "--out", "x.parquet", "--workers", "2", "--scheduler",
                                 "tcp://127.0.0.1:9"])
    assert r.exit_code == 2 and "--workers sizes the LocalCluster" in r.output


# ------------------------------------------------------------------ plot
@pytest.mark.parametrize("sense", [("max", "max"), ("max", "min"), ("min", "max"), ("min", "min")])
def test_pareto_front_is_the_set_no_point_dominates(sense):
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=150), rng.normal(size=150)
    x[:5] = x[5:10]  # ties in x
    sx, sy = (1 if s == "max" else -1 for s in sense)
    a, b = sx * x, sy * y
    brute = [i for i in range(len(x))
             if not np.any((a >= a[i]) & (b >= b[i]) & ((a > a[i]) | (b > b[i])))]
    front = pareto_front(x, y, sense)
    assert sorted(front.tolist()) == brute and np.all(np.diff(x[front]) >= 0)


def test_display_units():
    assert display("l_max_m") == (1e3, "l_max (mm)")
    assert display("effective_area_m2") == (1e6, "effective_area (mm^2)")
    assert display("blocked_force_30kPa_N") == (1.0, "blocked_force_30kPa (N)")
    assert display("theta_max_rad")[1] == "theta_max (deg)" and display("eps_star") == (1.0, "eps_star")


def test_plot_command(two_workers, tmp_path):
    out, _ = two_workers
    png = tmp_path / "p.png"
    r = CliRunner().invoke(cli, ["sweep", "plot", str(out), "--x", "theta_max_rad", "--y", "extent_z_m",
                                 "--color", "d_m", "--pareto", "max,max", "--out", str(png)])
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > 5000 and "2 points, Pareto front of" in r.output
    r = CliRunner().invoke(cli, ["sweep", "plot", str(out), "--x", "l_max", "--y", "extent_z_m"])
    assert "--x 'l_max': no such column" in str(r.exception)
    r = CliRunner().invoke(cli, ["sweep", "plot", str(out), "--x", "l_max_m", "--y", "error"])
    assert "--y 'error': a string column, not numbers" in str(r.exception)


# ------------------------------------------------------------------ best
def test_best_writes_a_design_and_robot_the_other_commands_accept(two_workers, tmp_path):
    out, _ = two_workers
    best = tmp_path / "best.toml"
    r = CliRunner().invoke(cli, ["sweep", "best", str(out), "--where", "tool_mass_kg == 0 and l_max_m > 0",
                                 "--maximize", "theta_max_rad", "--out", str(best)])
    assert r.exit_code == 0, r.output
    assert r.output.startswith("point 0: tool_mass_kg = 0, d_m = 0.05; theta_max_rad = ")
    row = runner.read_results(out)[0].to_pylist()[0]
    assert '_point0"' in (tmp_path / "best_robot.toml").read_text().split("name = ", 1)[1].split("\n", 1)[0]
    # the robot file, fed back to `ocm robot workspace`, gives the row's figures
    r = CliRunner().invoke(cli, ["robot", "workspace", "--robot", str(tmp_path / "best_robot.toml"), "--out",
                                 str(tmp_path / "ws"), "--step", "15000", "--no-plot"])
    assert r.exit_code == 0, r.output
    rom = json.loads((tmp_path / "ws" / "rom.json").read_text())
    assert rom["theta_max_rad"] == row["theta_max_rad"] and rom["l_max_m"] == row["l_max_m"]
    info = json.loads(CliRunner().invoke(cli, ["actuator", "info", "--design", str(best), "--json"]).output)
    assert info["effective_area_m2"] == row["effective_area_m2"]
    r = CliRunner().invoke(cli, ["sweep", "best", str(out), "--where", "tool_mass_kg > 1", "--maximize", "l_max_m",
                                 "--out", str(best)])
    assert "no row without an error satisfies --where 'tool_mass_kg > 1'" in str(r.exception)


def test_where_expressions():
    from ocm.sweep.select import best, where

    table = pa.table({"point": [0, 1, 2, 3], "a": [1.0, 2.0, 3.0, None], "b": [5, 4, 3, 2],
                      "error": [None, None, "x: RangeError", None]})
    assert where(table, None).tolist() == [True, True, False, True]
    assert where(table, "a >= 2 or b == 5").tolist() == [True, True, False, False]
    assert where(table, "not (a < 2) and 1 < b * 2 <= 10").tolist() == [False, True, False, False]
    assert best(table, "b > 0", "a") == 1 and best(table, None, "b", maximize=False) == 3
    for bad, msg in (("a > 1; import os", "not an expression"), ("__import__('os')", "is not allowed"),
                     ("c > 1", "no column 'c'")):
        with pytest.raises(DataError, match=msg):
            where(table, bad)
    for maximize, flag in ((True, "--maximize"), (False, "--minimize")):  # the flag that named the column
        with pytest.raises(DataError, match=f"^{flag}: no column 'c'"):
            best(table, None, "c", maximize=maximize)
