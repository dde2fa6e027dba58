"""The twin's truth model choice (TwinConfig.plant) and the dynamic truth."""

import numpy as np
import pytest

from ocm.errors import DesignError
from ocm.twin.mismatch import MismatchParams
from ocm.twin.plant import DigitalTwin, TwinConfig
from test_cli_messages import ocm  # runs `ocm ARGS` in this process: (exit code, output)


def test_an_unknown_truth_model_is_refused_with_the_choices():
    with pytest.raises(DesignError, match="quasi-static, dynamic, stack"):
        TwinConfig(plant="rigid")


@pytest.fixture(scope="module")
def twin():
    return DigitalTwin("paper_fit", TwinConfig(plant="dynamic"), seed=1)


def test_the_dynamic_truth_settles_at_its_static_pose_with_the_chambers_at_the_regulator_pressure(twin):
    twin.reset()
    p = np.array([14e3, 6e3, 1e3])
    for k in range(1, 301):
        twin.send_pressures(p)
        twin.wait_until(0.01 * k)
    reg = np.array(twin.p)
    assert np.abs(reg - p).max() < 50.0  # the regulator's 50 Pa quantum
    assert np.abs(twin.chamber - reg).max() < 1.0
    l_static = twin.dynamic_model.static(reg, l0=np.array(twin.l))
    assert np.abs(np.array(twin.l) - l_static).max() < 1e-6
    assert np.abs(twin.truth.lengths[-1] - l_static).max() < 1e-6
    # the chambers lag the regulators: 30 ms after the first command the columns have not arrived
    t = twin.truth.t
    k = int(np.searchsorted(t, 0.03))
    travel = np.abs(twin.truth.lengths[-1] - twin.truth.lengths[0]).max()
    assert np.abs(twin.truth.lengths[k] - twin.truth.lengths[0]).max() < 0.5 * travel


def test_the_dynamic_truth_is_built_on_the_twins_own_ocms():
    """Without mismatch the dynamic truth rests where the controller's model's dynamics rest; the
    default mismatch (stiffness, area, geometry) moves it by millimetres."""
    from ocm.dynamics import DynamicModel
    from ocm.robot.segment import RobotModel

    nominal = DigitalTwin("paper_fit", TwinConfig(plant="dynamic", mismatch=MismatchParams.none()), seed=0)
    ctrl = DynamicModel(RobotModel("paper_fit"), maps=nominal.dynamic_model.maps)
    p = np.array([12e3, 0.0, 4e3])
    l_ctrl = ctrl.static(p)
    assert np.abs(nominal.dynamic_model.static(p) - l_ctrl).max() < 1e-9
    perturbed = DigitalTwin("paper_fit", TwinConfig(plant="dynamic"), seed=0)
    assert np.abs(perturbed.dynamic_model.static(p) - l_ctrl).max() > 1e-3


def test_on_the_dynamic_truth_default_gains_track_and_unstable_gains_vent():
    import dataclasses

    from ocm.control.loop import run
    from ocm.control.pd import PDController
    from ocm.control.reference import positions_to_su
    from ocm.experiments import common
    from ocm.experiments.trajectories import circle
    from ocm.twin.mechanics import LoadSchedule

    setup = common.twin_setup("paper_fit", 0, TwinConfig(plant="dynamic"))
    assert "dynamic truth" in setup.source
    dt = setup.dt
    t_main = np.arange(int(1.0 / dt)) * dt
    su = positions_to_su(setup.model, t_main, circle(t_main))
    t, su, _ = common.with_approach(t_main, su, common.rest_su(setup.model), ramp_s=0.8, hold_s=0.4, dt=dt)
    ref = common.build_reference(setup, t, su)
    table = common.inverse_table(setup, ref)
    errors = {}
    for name, gains in (("default", setup.gains),
                        ("unstable", dataclasses.replace(setup.gains, kp=(6.0,) * 3, ki=(30.0,) * 3, kd=(0.0,) * 3))):
        plant = setup.make_plant(LoadSchedule.constant())
        res = run(plant, PDController(setup.estimator(), table, gains, setup.limits, dt), ref, setup.safety)
        errors[name] = (res, plant)
    res, plant = errors["default"]
    assert res.status == "completed"
    truth = plant.truth.at(ref.t[-1])["position"]
    target = circle(np.array([t_main[-1]]))[0]
    assert np.linalg.norm(truth - target) < 3e-3
    res, plant = errors["unstable"]
    assert res.status == "tripped" and res.kind == "instability" and "vented" in res.message
    assert plant.setpoint == [0.0, 0.0, 0.0]


def test_the_stack_truth_uses_tables_of_the_n_layer_model_and_the_controller_keeps_its_own(monkeypatch):
    import ocm.twin.plant as tp
    from ocm.robot.segment import RobotModel
    from ocm.stack import stack_axial_force

    # a coarse grid keeps the N-layer tabulation short; the twin's own grid is TWIN_LUT_GRID
    monkeypatch.setattr(tp, "TWIN_LUT_GRID", dict(n_strain=9, pressure_step_Pa=20000.0, n_force=9, n_bend_strain=5,
                                                  n_bend_angle=5, bend_pressure_step_Pa=40000.0, n_bend_moment=9))
    monkeypatch.setattr(tp, "_MODELS", {})
    truth = tp.twin_model("paper_fit", MismatchParams.none(), "stack")  # what TwinConfig(plant="stack") uses
    lut = truth.lut
    assert lut.meta["model"] == "stack"
    lo, step, n, _ = lut.hermite_tables()["axial_force"]
    eps, P = lo[0] + 6 * step[0], lo[1] + 1 * step[1]  # a node of the table: its value is the model's
    stack = float(np.asarray(stack_axial_force(lut.design, [eps], [P]))[0, 0])
    assert float(truth.ocm_force(np.array([eps]), P)[0]) == pytest.approx(stack, rel=1e-9, abs=1e-9)
    ctrl = RobotModel("paper_fit")
    assert ctrl.lut.meta["model"] == "layer"
    layer = float(ctrl.ocm_force(np.array([eps]), P)[0])
    assert abs(stack - layer) > 0.01  # N: the truth's OCMs differ from the controller's by physics


@pytest.mark.parametrize("args", [["experiment", "all", "--plant", "rigid"], ["emulate", "--plant", "rigid"]])
def test_a_bad_plant_on_the_command_line_names_the_flag_and_the_choices(monkeypatch, capsys, args):
    code, text = ocm(monkeypatch, capsys, *args)
    assert code == 2
    assert "--plant" in text and all(c in text for c in ("quasi-static", "dynamic", "stack")), text


def test_experiment_all_and_the_emulator_pass_the_truth_on(monkeypatch, capsys, tmp_path):
    """`ocm experiment all --plant` reaches the twins of every experiment; `ocm emulate --plant` the
    twin behind the terminals, and a truth with the first-order model is refused naming both flags."""
    import ocm.experiments as ex
    from ocm.hardware import devices

    seen = {}
    monkeypatch.setattr(ex, "run_all_experiments", lambda out, seed, quick, **kw: seen.update(kw) or {"runtime_s": 0.0})
    code, text = ocm(monkeypatch, capsys, "experiment", "all", "--plant", "stack", "--out", str(tmp_path))
    assert code == 0 and seen["plant"] == "stack", text
    monkeypatch.setattr(ex, "twin_setup", lambda robot, seed, config: seen.update(config=config))
    monkeypatch.setattr(ex, "run_experiment", lambda *a: {})
    ex.run_in_worker("points", "paper_fit", 0, True, tmp_path, "dynamic")
    assert seen["config"].plant == "dynamic"

    def fake(seed, robot, config):
        seen.update(emulated=config.plant)
        raise DesignError("stop here")

    monkeypatch.setattr(devices, "twin_device_model", fake)
    code, text = ocm(monkeypatch, capsys, "emulate", "--model", "twin", "--plant", "dynamic")
    assert code == 2 and seen["emulated"] == "dynamic", text
    code, text = ocm(monkeypatch, capsys, "emulate", "--model", "first-order", "--plant", "dynamic")
    assert code == 2 and "--plant dynamic" in text and "--model first-order" in text, text


def test_without_mismatch_the_dynamic_truth_settles_at_the_fk_pose_of_its_robot():
    """No area or rest-length spread: the dynamic truth comes to rest at its own robot's eq. 35
    equilibrium (RobotModel.equilibrium) at the regulator pressures, within 1e-6 m."""
    tw = DigitalTwin("paper_fit", TwinConfig(plant="dynamic", mismatch=MismatchParams.none()), seed=2)
    p = np.array([6e3, 16e3, 9e3])
    for k in range(1, 301):
        tw.send_pressures(p)
        tw.wait_until(0.01 * k)
    fk = tw.model.equilibrium(np.array(tw.p))
    assert np.abs(np.array(tw.l) - fk.lengths).max() < 1e-6
    assert np.abs(tw.truth.position[-1] - fk.position).max() < 1e-6


COARSE_STACK_GRID = dict(n_strain=9, pressure_step_Pa=20000.0, n_force=9, n_bend_strain=5, n_bend_angle=5,
                         bend_pressure_step_Pa=40000.0, n_bend_moment=9)


def _points_step(truth, gains, monkeypatch):
    """Seed 0's points targets 7 -> 8 (the step that rang the old gains into the oscillation check: column 3
    from 228 to 255 mm, its command peaking at the 35 kPa limit) with the 250 g payload, closed loop, on a
    twin of ``truth`` without hysteresis (the play's damping would hide an under-damped loop); the
    quasi-static truth without any mismatch (it is then the controller's own model: only the loop is judged).
    1.5 s on target 7, 2.5 s on target 8. Returns (RunResult, t of the step, pressure 3's command)."""
    import ocm.twin.plant as tp
    from ocm.experiments import common
    from ocm.experiments.points import PAYLOAD_KG, random_targets
    from ocm.twin.mechanics import LoadSchedule

    if truth == "stack":  # a coarse N-layer table keeps the test short; the loop's damping is the mechanics'
        monkeypatch.setattr(tp, "TWIN_LUT_GRID", COARSE_STACK_GRID)
        monkeypatch.setattr(tp, "_MODELS", {})
    mismatch = MismatchParams.none() if truth == "quasi-static" else MismatchParams(hysteresis=0.0)
    setup = common.twin_setup("paper_fit", 0, TwinConfig(plant=truth, mismatch=mismatch), gains=gains, lead_s=0.0)
    su_7, su_8 = random_targets(setup, 10, np.random.default_rng(0))[6:8]
    n1, n2 = int(1.5 / setup.dt), int(2.5 / setup.dt)
    su = np.concatenate([np.repeat(su_7[None], n1, 0), np.repeat(su_8[None], n2, 0)])
    ref = common.build_reference(setup, np.arange(n1 + n2) * setup.dt, su, PAYLOAD_KG)
    run = common.run_controllers(setup, ref, LoadSchedule.constant(PAYLOAD_KG), which=("closed_loop",))["closed_loop"]
    return run.result, n1 * setup.dt, run.log["t"], run.log["p_cmd"][:, 2]


@pytest.mark.parametrize("truth", ["quasi-static", "dynamic", "stack"])
def test_the_default_gains_settle_a_large_step_on_every_truth(truth, monkeypatch):
    """The default gains complete the step and its ring has died out 1.3 s after it: over the next
    second pressure 3's command scatters about its trend by less than 0.4 kPa RMS (0.30 kPa
    quasi-static, 0.16 stack, 0.06 dynamic). The old defaults (kp 0.8, kd 0.1 s: gain margin 1.7)
    rang at 2.7 Hz there and were vented by the oscillation check on the quasi-static and stack truths
    (checked here on the stack truth: the unstable-gain detection vents on it too)."""
    from ocm.control.pd import Gains

    res, t_step, t, p3 = _points_step(truth, Gains(), monkeypatch)
    assert res.status == "completed", res.message
    late = (t >= t_step + 1.3) & (t < t_step + 2.3)
    trend = np.polyval(np.polyfit(t[late], p3[late], 1), t[late])
    assert late.sum() == 100 and np.std(p3[late] - trend) < 400.0
    if truth == "stack":
        res, *_ = _points_step(truth, Gains(kp=(0.8,) * 3, ki=(6.0,) * 3, kd=(0.1,) * 3), monkeypatch)
        assert res.status == "tripped" and "oscillating" in res.message and "vented" in res.message
        assert res.kind == "instability"


def test_the_closed_loop_beats_the_open_loop_on_every_experiment_of_the_dynamic_truth(tmp_path):
    """Short runs of the paper's closed-loop experiments (one circle, two points, a short load ramp) on
    the dynamic truth with the default mismatch: the closed loop's error is below half the open loop's on
    each (full runs, docs/model.md section 11: 0.4-0.9 mm against 4.6-5.0 mm, 0.003 against 0.013 rad;
    the stack truth's mechanics are the quasi-static twin's, whose short runs test_experiments.py checks)."""
    from ocm.experiments import common, run_load_ramp, run_points, run_trajectory

    truth = "dynamic"
    setup = common.twin_setup("paper_fit", 0, TwinConfig(plant=truth))
    c = run_trajectory(setup, "circle", tmp_path, cycles=1)
    p = run_points(setup, tmp_path, n_targets=2, window_s=4.0)
    r = run_load_ramp(setup, tmp_path, settle_s=2.0, ramp_s=4.0, hold_s=1.0)
    for m in (c, p, r):
        assert set(m["status"].values()) == {"completed"} and f"{truth} truth" in m["source"]
    assert c["rmse_closed_loop_m"] < 0.5 * c["rmse_open_loop_m"]
    assert p["rmse_closed_loop_m"] < 0.5 * p["rmse_open_loop_m"]
    assert r["orientation_rmse_closed_loop_rad"] < 0.5 * r["orientation_rmse_open_loop_rad"]
