"""The paper's experiments on the twin: short runs with a fixed seed (acceptance checks)."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ocm.experiments import common, run_characterisation, run_load_ramp, run_points, run_rom, run_trajectory
from ocm.experiments.report import write_report


@pytest.fixture(scope="module")
def setup():
    return common.twin_setup("paper_fit", seed=0)


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("experiments")


@pytest.mark.parametrize("shape", ["triangle", "circle"])
def test_closed_loop_tracks_within_2_mm_and_beats_open_loop(setup, out, shape):
    m = run_trajectory(setup, shape, out, cycles=1)
    assert m["status"] == {"open_loop": "completed", "closed_loop": "completed"}
    assert m["rmse_closed_loop_m"] <= 2e-3
    assert m["rmse_closed_loop_m"] < 0.5 * m["rmse_open_loop_m"]
    saved = json.loads((out / f"{shape}_metrics.json").read_text())
    assert {"rmse_open_loop_m", "rmse_closed_loop_m"} <= saved.keys()
    for f in (f"{shape}_open_loop.csv", f"{shape}_closed_loop.csv", f"{shape}_xy.png", f"{shape}_z_pressures.png"):
        assert (out / f).stat().st_size > 0
    header = (out / f"{shape}_closed_loop.csv").read_text().splitlines()[0].split(",")
    # positions name the world frame, orientations the base frame (as workspace.csv)
    assert {"t_s", "ref_x_world_m", "true_x_world_m", "est_x_world_m", "est_qw_base", "true_qz_base",
            "p1_cmd_Pa"} <= set(header)


def test_points_closed_loop_beats_open_loop(setup, out):
    m = run_points(setup, out, n_targets=3, window_s=6.0)
    assert m["rmse_closed_loop_m"] < 0.5 * m["rmse_open_loop_m"]
    assert m["rmse_closed_loop_m"] <= 2e-3
    assert len(m["rise_time_closed_loop_s"]) == 3 and np.all(np.isfinite(m["rise_time_closed_loop_s"]))
    assert (out / "points.png").exists() and (out / "points_metrics.json").exists()


def test_load_ramp_holds_the_orientation_and_estimates_the_force(setup, out):
    m = run_load_ramp(setup, out, settle_s=3.0, ramp_s=6.0, hold_s=1.0)
    # paper_fit is stiff: at fixed pressures the extra 1.05 N tilts the tip by only ~0.01 rad (the model),
    # so the open loop stays close and the closed loop sits at its sensor floor (IMU bias 0.003 rad + noise)
    assert 0.003 < m["model_open_loop_drift_rad"] < 0.02
    assert m["orientation_rmse_open_loop_rad"] < 0.02
    assert m["orientation_rmse_closed_loop_rad"] < 0.01
    # the closed loop holds its estimate: its true error is bounded by the sensors' own error (eq. 42 between
    # the logged estimate and truth, recomputed from the CSV) plus a small tracking error of the estimate
    t = np.genfromtxt(out / "load_ramp_closed_loop.csv", delimiter=",", names=True)
    span = t["t_s"] >= m["ramp_s"][0]
    q_est, q_true = (np.stack([t[f"{w}_q{a}_base"][span] for a in "wxyz"], -1) for w in ("est", "true"))
    e_s = 2 * np.arccos(np.clip(np.abs(np.sum(q_est * q_true, axis=1)), 0.0, 1.0))
    assert np.sqrt(np.mean(e_s ** 2)) == pytest.approx(m["orientation_sensor_error_closed_loop_rad"], rel=1e-3)
    assert m["orientation_rmse_closed_loop_rad"] <= m["orientation_sensor_error_closed_loop_rad"] + 0.003
    # the tared estimate follows the ramp with a sensitivity error (the twin's hysteresis and area spread): at
    # the ramp's end it is 0.3-0.8 N high, more under a softer loop (closed loop 0.24 N RMS at kp = 0.8,
    # 0.40 N at the default 0.4; the open loop, which does not feed it back, 0.13 N)
    assert m["force_rmse_open_loop_N"] < 0.2
    assert m["force_rmse_closed_loop_N"] < 0.45
    assert {"rmse_open_loop_m", "rmse_closed_loop_m"} <= json.loads((out / "load_ramp_metrics.json").read_text()).keys()
    header = (out / "load_ramp_closed_loop.csv").read_text().splitlines()[0]
    assert "w_est_tared_N" in header and "true_tool_load_N" in header


def test_rom_sweep_compares_model_and_sensors(setup, out):
    m = run_rom(setup, out, n_levels=5)
    np.testing.assert_allclose(m["levels_Pa"], [0.0, 7500.0, 15000.0, 22500.0, 30000.0])  # the paper's 0-30 kPa
    assert m["n_points"] == 125 and m["l_max_m"] > 0.05
    assert 0.5e-3 < m["rmse_position_m"] < 0.02  # the model mismatch shows, within reason
    # the sensors see the truth to 2.6 mm over the whole 0-30 kPa cube, bends up to 0.8 rad (1.95 mm of it
    # without the twin's 2 % radius mismatch, which the estimator's eq. 26 does not know)
    assert m["rmse_sensors_vs_truth_m"] < 3e-3
    assert (out / "rom.png").exists()
    # rom.csv names the frames; its columns reproduce the metric (model vs measured, world frame)
    t = np.genfromtxt(out / "rom.csv", delimiter=",", names=True)
    assert {"model_x_world_m", "meas_z_world_m", "true_y_world_m", "model_qw_base", "meas_qz_base"} <= set(t.dtype.names)
    d = [t[f"model_{a}_world_m"] - t[f"meas_{a}_world_m"] for a in "xyz"]
    assert np.sqrt(np.mean(np.sum(np.square(d), axis=0))) == pytest.approx(m["rmse_position_m"], rel=1e-6)
    q_norm = np.sqrt(sum(t[f"meas_q{a}_base"] ** 2 for a in "wxyz"))
    np.testing.assert_allclose(q_norm, 1.0, atol=1e-6)


def test_characterisation_row_from_the_synthetic_example_data(out):
    m = run_characterisation(out)
    assert m["source"] == "synthetic example data"
    # the example data: the model with k_b = 1500 N/m, k_h = 0.13 N, 5 % hysteresis, 2 % noise
    assert m["axial"]["parameters"]["k_b_N_per_m"] == pytest.approx(1500.0, rel=0.03)
    assert m["hysteresis_axial_pct"] == pytest.approx(5.0, abs=0.6)
    assert m["force_error_pct"] < 3.0 and (out / "ocm_metrics.json").exists()


def test_report_has_the_table_and_figures(setup, tmp_path):
    """The report of a folder holding a triangle run and the characterisation (made here: the suite's
    workers do not share the module's folder)."""
    run_trajectory(setup, "triangle", tmp_path, cycles=1)
    run_characterisation(tmp_path)
    path = write_report(tmp_path / "report_here", tmp_path)
    text = path.read_text()
    assert "| Metric (Table 2) | Paper, open loop / model | Paper, closed loop (PD) |" in text
    assert "This work, closed loop (PID) |" in text  # ki = 6 by default: integral action
    assert "| Triangle tracking RMSE | 15.30 mm | 7.22 mm |" in text
    assert "| OCM force error after the fit (eq. 39) [synthetic example data] | 7.4 % (0.77 N) | - |" in text
    assert "`paper_fit` multiplies both stiffnesses" in text
    assert "triangle_xy.png" in text


def test_the_report_tables_the_truths_side_by_side(tmp_path):
    """`ocm report --compare`: one pair of columns per run, named by its plant, with the figures of its
    metrics beside the paper's; a run that tripped shows n/a and is named below the table."""
    from ocm.experiments import points, trajectories

    def run(truth, tri_cl, pts_cl, status="completed"):
        d = tmp_path / truth
        d.mkdir()
        src = f"digital twin ({truth} truth, seed 0)"
        (d / "triangle_metrics.json").write_text(json.dumps(
            {"source": src, "paper": trajectories.PAPER["triangle"], "rmse_open_loop_m": 5.2e-3,
             "rmse_closed_loop_m": tri_cl, "status": {"open_loop": "completed", "closed_loop": "completed"}}))
        (d / "points_metrics.json").write_text(json.dumps(
            {"source": src, "paper": points.PAPER, "rmse_open_loop_m": 4.3e-3, "rmse_closed_loop_m": pts_cl,
             "mean_rise_time_closed_loop_s": 0.25, "mean_settling_time_closed_loop_s": 0.75,
             "status": {"open_loop": "completed", "closed_loop": status}}))
        return d

    here = run("quasi-static", 0.62e-3, 0.92e-3)
    text = write_report(here, here, compare=[run("stack", 0.71e-3, None, "safe state (vented)")]).read_text()
    lines = text.splitlines()
    assert "## The truths side by side" in text
    assert next(x for x in lines if x.startswith("| Metric | Paper (open / closed loop) |")) == (
        "| Metric | Paper (open / closed loop) | digital twin (quasi-static truth, seed 0): open loop | digital twin "
        "(quasi-static truth, seed 0): closed loop | digital twin (stack truth, seed 0): open loop | digital twin "
        "(stack truth, seed 0): closed loop |")
    assert "| Triangle RMSE | 15.30 mm / 7.22 mm | 5.20 mm | 0.62 mm | 5.20 mm | 0.71 mm |" in lines
    assert "| 10 points, 250 g, RMSE | 14.29 mm / 5.86 mm | 4.30 mm | 0.92 mm | 4.30 mm | n/a |" in lines
    assert "| Points: mean rise / settling | - / 3.48 s, 7.32 s | n/a, n/a | 0.25 s, 0.75 s | n/a, n/a | " \
           "0.25 s, 0.75 s |" in lines
    assert "- digital twin (stack truth, seed 0), points: **Not completed:** closed_loop: safe state (vented)" in lines


def test_unreachable_experiment_is_refused_before_running(setup, out):
    from ocm.errors import RangeError

    with pytest.raises(RangeError, match="circle trajectory .*not reachable"):
        run_trajectory(setup, "circle", out, cycles=1, size_m=0.2)


def test_cli_experiment_and_report(tmp_path):
    from ocm.cli import cli

    runner = CliRunner()
    r = runner.invoke(cli, ["experiment", "circle", "--quick", "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output)["rmse_closed_loop_m"] < 2e-3
    from test_cli_messages import keys_without_units

    assert keys_without_units(json.loads(r.output)) == []
    r = runner.invoke(cli, ["report", "--out", str(tmp_path)])
    assert r.exit_code == 0 and (tmp_path / "report.md").exists()


def test_a_worker_process_gives_the_same_figures_as_this_one_and_a_run_without_plot(setup, tmp_path):
    from ocm.experiments import run_experiment, run_in_worker, worker_pool

    with worker_pool(1) as pool:  # a spawned process with its own twin setup, numba on one thread
        m_w = pool.submit(run_in_worker, "rom", "paper_fit", 0, True, tmp_path / "worker").result()
    m = run_experiment("rom", setup, tmp_path / "here", 0, True, plot=False)  # a sweep's run: no plot drawn
    assert m_w["n_points"] == 512 and m_w["runtime_s"] > 0
    assert (tmp_path / "worker" / "rom.png").is_file() and not (tmp_path / "here" / "rom.png").exists()
    for k in ("rmse_position_m", "rmse_quaternion_rad", "l_max_m", "theta_max_rad", "rmse_sensors_vs_truth_m"):
        assert m_w[k] == m[k], k
    assert (tmp_path / "worker" / "rom.csv").read_bytes() == (tmp_path / "here" / "rom.csv").read_bytes()
