"""`ocm sweep`'s controller batches: the experiment twin's mismatch and noise settings as axes
(the point's TwinConfig, its errors named per point, a row equal to the experiment run directly)."""

import dataclasses
import json

import pytest

from ocm.errors import DesignError
from ocm.sweep import runner, sweep_from_dict
from ocm.sweep.spec import MISMATCH_KEYS
from ocm.twin.mismatch import MismatchParams
from ocm.twin.plant import TwinConfig

EXPERIMENT = {"compute": ["experiment"], "robot": "paper_fit", "experiment": {"name": "rom", "quick": True}}


def test_mismatch_keys_are_the_twins_fields():
    assert set(MISMATCH_KEYS) == {f.name for f in dataclasses.fields(MismatchParams)}
    assert {"k_b_scale", "spread_l0", "spread_area", "hysteresis"} <= set(MISMATCH_KEYS)


def test_axes_set_the_points_twin_and_nothing_else():
    sw = sweep_from_dict(EXPERIMENT | {"axes": {"hysteresis": [0.0, 0.02], "spread_area": [0.05],
                                                "hall_noise_V": [0.004], "imu_bias0_rad": [0.0]}})
    base = TwinConfig()
    assert len(sw.points) == 2
    for p, hyst in zip(sw.points, (0.0, 0.02)):
        cfg = sw.twin_config(p)
        assert cfg.mismatch == dataclasses.replace(base.mismatch, hysteresis=hyst, spread_area=0.05)
        assert cfg.hall == dataclasses.replace(base.hall, noise_V=0.004)
        assert cfg.imu == dataclasses.replace(base.imu, bias0_rad=0.0)
        assert dataclasses.replace(cfg, mismatch=base.mismatch, hall=base.hall, imu=base.imu) == base
    # a seed axis alone leaves the default twin
    assert sweep_from_dict(EXPERIMENT | {"axes": {"seed": [3]}}).twin_config(
        sweep_from_dict(EXPERIMENT | {"axes": {"seed": [3]}}).points[0]) == base


@pytest.mark.parametrize("axes, message", [
    ({"hysterisis": [0.01]}, r"axes\.hysterisis: unknown key; .*mismatch keys k_b_scale, k_h_scale, d_scale, "
                             r"spread_l0, spread_area, hysteresis, hysteresis_travel and noise keys hall_noise_V"),
    ({"hysteresis": []}, r"axes\.hysteresis = \[\]: an empty axis"),
    ({"seed": [0, 1], "hysteresis": [0.01, 1.2]},
     r"2 of 4 points are outside the valid range:\n"
     r"point 1 \(seed = 0, hysteresis = 1\.2\): twin: mismatch: hysteresis = 1\.2 must be in \[0, 1\)\n"
     r"point 3 \(seed = 1, hysteresis = 1\.2\): twin: mismatch"),
    ({"k_h_scale": {"start": -0.5, "stop": 1.0, "num": 2}},
     r"point 0 \(k_h_scale = -0\.5\): twin: mismatch: k_h_scale = -0\.5 must be a finite number > 0"),
    ({"hall_noise_V": [0.002, 0.0]}, r"point 1 \(hall_noise_V = 0\): twin: hall sensor: hall_noise_V = 0\.0 must be"),
    ({"imu_bias_walk_rad_per_sqrt_s": [-1e-4]}, r"point 0 .*twin: imu: imu_bias0_rad and imu_bias_walk_rad_per_sqrt_s"),
])
def test_twin_axis_errors_name_the_key_or_the_point(axes, message):
    with pytest.raises(DesignError, match=message):
        sweep_from_dict(EXPERIMENT | {"axes": axes})


def test_a_random_draw_out_of_range_is_named_per_point():
    spec = EXPERIMENT | {"seed": 2, "samples": 40, "axes": {"spread_l0": {"normal": [0.01, 0.02]}}}
    with pytest.raises(DesignError) as exc:
        sweep_from_dict(spec)
    import numpy as np

    draws = np.random.default_rng(2).normal(0.01, 0.02, 40)
    bad = np.flatnonzero(draws < 0)
    assert len(bad) > 0 and f"{len(bad)} of 40 points are outside the valid range" in str(exc.value)
    assert f"point {bad[0]} (spread_l0 = {draws[bad[0]]:.6g}): twin: mismatch: spread_l0 = " in str(exc.value)


def test_twin_axes_need_the_experiment_item():
    with pytest.raises(DesignError, match=r"axes hysteresis are settings of the experiment item's digital twin: "
                                          r"add \"experiment\" to compute"):
        sweep_from_dict({"compute": ["actuator"], "axes": {"hysteresis": [0.01]}})


def test_the_experiment_runs_on_the_points_twin(tmp_path, monkeypatch):
    """On a LocalCluster (in-process, so the experiment can be replaced by one that reports the
    plant it was given): each point's twin has the point's hysteresis band (the play's half-width is
    proportional to it) and Hall noise; the controller's model is the nominal robot's; no plot drawn."""
    import ocm.experiments

    def report(name, setup, out_dir, seed, quick, plot):
        assert plot is False  # the sweep keeps no plot: it asks for none
        plant = setup.make_plant(None)
        # the controller's model is paper_fit's; the twin's columns sit at the default d_scale = 1.02 x d
        nominal, twin = setup.model.robot.config, plant.model.robot.config
        assert nominal.name == "paper_fit" and twin.segments[0].d_m == 1.02 * nominal.segments[0].d_m
        return {"rmse_open_loop_m": plant.hysteresis_half_width_m, "rmse_closed_loop_m": plant.config.hall.noise_V,
                "name": name, "seed": seed, "quick": quick}

    monkeypatch.setattr(ocm.experiments, "run_experiment", report)
    spec = EXPERIMENT | {"seed": 4, "axes": {"hysteresis": [0.0235, 0.047], "hall_noise_V": [0.005]}}
    s = runner.run(sweep_from_dict(spec), tmp_path / "t.parquet", workers=1, processes=False, progress=False)
    rows = runner.read_results(tmp_path / "t.parquet")[0].to_pylist()
    assert s.failed == 0, [r["error"] for r in rows]
    band = [r["rmse_open_loop_m"] for r in rows]
    assert band[1] > 1e-4 and band[0] == pytest.approx(band[1] / 2, rel=1e-12)
    assert [r["rmse_closed_loop_m"] for r in rows] == [0.005] * 2
    assert [r["twin_seed"] for r in rows] == [4] * 2
    assert json.loads(rows[0]["experiment_metrics_json"]) == {"name": "rom", "seed": 4, "quick": True,
                                                              "rmse_open_loop_m": band[0], "rmse_closed_loop_m": 0.005}
