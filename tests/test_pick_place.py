"""Two-segment pick-and-place on the chain twin (truth: mismatched twin, not the controller's model)."""

from __future__ import annotations

import numpy as np
import pytest

from ocm.errors import RangeError
from ocm.experiments.pick_place import STEP_NAMES, run_experiment_pick_place, run_pick_place


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("pick_place")
    return run_experiment_pick_place(out, step_s=1.0, rate_Hz=50.0), out


def test_closed_loop_succeeds_and_beats_open_loop_at_every_step(runs):
    m, _ = runs
    o, c = m["open_loop"], m["closed_loop"]
    assert [s["name"] for s in c["steps"]] == list(STEP_NAMES)
    assert c["grasp_success"] and c["slip_m"] == 0.0
    for a, b in zip(o["steps"], c["steps"]):
        assert b["position_error_m"] < a["position_error_m"]
    # 3.4 against 5.9 mm on these 1 s steps (seed 0); below half only while two of the twin's Hall sensors read
    # at the ADC rail and their biased calibrations happened to offset the chain's own estimate error
    assert c["mean_position_error_m"] < 0.65 * o["mean_position_error_m"]
    assert m["closed_beats_open_every_step"]
    # the truth is not the model: open loop on the model's own pressures misses by millimetres
    assert o["mean_position_error_m"] > 2e-3


def test_outputs_are_written(runs):
    m, out = runs
    for name in ("pick_place.json", "pick_place_open_loop.csv", "pick_place_closed_loop.csv", "pick_place.png"):
        assert (out / name).stat().st_size > 1000
    data = np.loadtxt(out / "pick_place_closed_loop.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 15 + 7  # t, tool, set point, quaternion, IMU 1, 6 columns + gripper
    assert data[-1, 0] == pytest.approx(m["closed_loop"]["duration_s"])


def test_an_unreachable_step_is_refused_naming_it():
    """(A target the IK cannot reach gets the IK's nearest-distance message the same way; that
    path costs seconds of IK and is exercised by the CLI, not here.)"""
    with pytest.raises(RangeError, match=r"step 1 \(approach\): step target .* not reachable: .* beyond"):
        run_pick_place(object_position=[0.0, 0.0, -1.5], step_s=0.5)


def test_chain_twin_takes_a_tool_force_in_any_direction():
    from ocm.twin.chain import ChainTwin

    twin = ChainTwin(dt_s=0.01)
    twin.send_pressures(np.full(7, 5e3))
    for _ in range(50):
        twin.step()
    x0 = twin.position.copy()
    for f in ([0.5, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 0.5]):
        twin.set_load(f_ext=f)
        twin.step()
        moved = twin.position - x0
        assert moved @ np.array(f) > 1e-5  # the tool gives way along the force
    assert twin.read().hall_V.shape == (6,) and twin.read().quat_wxyz.shape == (2, 4)
    from ocm.plant import Plant

    assert isinstance(twin, Plant) and twin.n_channels == 7
    t0 = twin.time()
    twin.wait_until(t0 + 0.1)
    assert twin.time() == pytest.approx(t0 + 0.1) and twin.read().seq == round(twin.time() / 0.01)
    twin.vent()
    with pytest.raises(Exception, match="vented"):
        twin.send_pressures(np.zeros(7))


def test_a_sensor_fault_vents_the_run_and_says_so():
    from ocm.twin.sensors import SensorFaults

    r = run_pick_place(step_s=0.5, rate_Hz=50.0, faults=SensorFaults(nan_from_s=0.7))
    assert r["status"].startswith("vented at t = 0.7") and "Hall sensor 1" in r["status"]
    assert len(r["steps"]) == 1  # the first step (0.5 s) completed, the second did not
    assert r["series"][-1, 0] == pytest.approx(0.7)


def test_report_section_shows_the_figures_beside_the_papers_and_names_the_truth(runs):
    """The report's systems section, regenerated from the files: the per-step errors and Table 3's
    10 N as the JSON files hold them, each with its truth, and both figures linked."""
    from ocm.experiments.max_load import run_max_load
    from ocm.experiments.report import write_report

    m, out = runs
    ml = run_max_load("paper_fit", out, [-20e3, -40e3], masses_kg=[0.0, 4.0], check=False)
    text = write_report(out / "report", out).read_text()
    section = text[text.index("## The paper's other systems"):]
    c, o = m["closed_loop"], m["open_loop"]
    for a, b in zip(o["steps"], c["steps"]):
        assert (f"| {a['step']} {a['name']} | reached (no error given) | {a['position_error_m'] * 1e3:.2f} mm / "
                f"{a['orientation_error_rad']:.4f} rad | {b['position_error_m'] * 1e3:.2f} mm / ") in section
    assert f"| Grasp | grasped | {'held' if o['grasp_success'] else 'failed'} | held |" in section
    assert c["truth"] in section and ml["truth"] in section
    assert (f"| Largest load lifted at 40 kPa vacuum | 10 N | {ml['max_payload_at_deepest_N']:.1f} N "
            f"({ml['ratio_to_paper']:.1f} x the paper's) |") in section
    assert "![pick-place](../pick_place.png)" in section and "![max-load](../max_load.png)" in section


#: Bad input to the pick-and-place and vacuum commands: (arguments, words the message must hold).
BAD_INPUT = {
    "an unreachable step": (["experiment", "pick-place", "--object-at", "0,0,-1.5"],
                            ["step 1 (approach)", "not reachable", "--object-at"]),
    "an object larger than the open gripper": (["experiment", "pick-place", "--object", "sphere:0.06"],
                                               ["--object", "outside the gripper's span"]),
    "an object smaller than the closed gripper": (["experiment", "pick-place", "--object", "sphere:0.002"],
                                                  ["--object", "outside the gripper's span"]),
    "a mass the gripper cannot hold": (["experiment", "pick-place", "--mass", "20"],
                                       ["20 kg", "exceeds the holdable", "--mass", "--friction"]),
    "a one-segment robot without the object's position": (["experiment", "pick-place", "--robot", "paper_fit"],
                                                          ["1 segment(s)", "two-segment", "--robot", "--object-at"]),
    "a grasp outside the span": (["gripper", "grasp", "--object", "sphere:0.06", "--mass", "0.1"],
                                 ["span", "--object"]),
    "more vacuum than the regulator gives": (["experiment", "max-load", "--vacuum", "20000,50000"],
                                             ["--vacuum", "50000 Pa", "more than the regulator gives",
                                              "--regulator-min"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUT))
def test_bad_input_gets_a_message_naming_the_flag(case, monkeypatch, capsys, tmp_path):
    from test_cli_messages import LEAK, ocm

    args, words = BAD_INPUT[case]
    code, text = ocm(monkeypatch, capsys, *args, "--out", tmp_path)
    assert code == 2, text
    for w in words:
        assert w in text, (w, text)
    assert not LEAK.search(text) and len(text.strip().splitlines()) <= 4, text
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_chain_twin_state_is_the_equilibrium_at_its_pressures_and_loads():
    """Warm-started at FK_TOL_M, reused while the inputs stay bit-equal: the twin's tool point is
    the truth robot's equilibrium solved from rest to 1e-12 m, within 1e-9 m, through a command
    step, the regulators' settling (where the pressures stop changing) and a payload change."""
    from ocm.twin.chain import ChainTwin

    twin = ChainTwin(dt_s=0.01)
    R = twin.truth_robot

    def fresh():
        return R.fk(twin.pressure[:-1] * twin.gain, payload_kg=twin.payload_kg, saturate=True, tol=1e-12)

    twin.send_pressures(np.array([18e3, 12e3, 15e3, 12e3, 16e3, 9e3, 0.0]))
    for n in range(400):
        twin.step()
        if n in (0, 3, 30, 399):
            np.testing.assert_allclose(twin.position, fresh().position, rtol=0, atol=1e-9)
    settled = twin.pressure.copy()
    twin.step()
    assert np.array_equal(twin.pressure, settled)  # settled to the last bit: the state is reused
    x0 = twin.position.copy()
    twin.set_load(payload_kg=0.05)
    twin.step()
    np.testing.assert_allclose(twin.position, fresh().position, rtol=0, atol=1e-9)
    assert x0[2] - twin.position[2] > 1e-4  # the payload pulls the tool down: solved again


def test_ocm_report_reads_a_folder_of_pick_place_results(runs, monkeypatch, capsys, tmp_path):
    """`ocm experiment pick-place --out DIR` then `ocm report --out DIR`: the report has the section."""
    import shutil

    from test_cli_messages import ocm

    m, out = runs
    shutil.copy(out / "pick_place.json", tmp_path)
    code, text = ocm(monkeypatch, capsys, "report", "--out", tmp_path)
    assert code == 0 and f"reading pick_place.json from {tmp_path}" in text, text
    step1 = m["closed_loop"]["steps"][0]
    assert f"| {step1['position_error_m'] * 1e3:.2f} mm / " in (tmp_path / "report.md").read_text()
