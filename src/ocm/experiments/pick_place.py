"""Pick-and-place with the two-segment robot and the gripper (paper Fig. 8D-F), on the chain twin.

Task (docs/model.md section 13, "Pick-and-place"): an object (sphere, 30 mm, 50 g by default) at
a predefined position ``X_obj`` below the hanging robot. Five steps, each ``step_s`` long, tool
position set points: 1 beside and above the object, 2 above it, 3 around it (the gripper open:
the fingertips clear it by the open gap), then the grasp (the gripper channel ramps to the
pressure the gripper model needs for the mass, :meth:`Gripper.grasp`; from then on the mass is
the payload of both the twin and the controller's model), 4 lift, 5 place (beside, at the
object's height; the object stays held). Open loop: model IK pressures only; closed loop: the
:class:`ChainPD` on the :class:`ChainEstimator`'s configuration.

Truth: :class:`ocm.twin.chain.ChainTwin` (mismatched OCM stiffness, column radius and pressure
gains, regulator lag), never the controller's model. Per step: position error of the true tool
point at the step's end, orientation error of the true tip against the model's at the set point,
and at the grasp: success (the true tool within the gripper's capture tolerance of the object
and the commanded gripper pressure holding its mass) and slip (none while held; a failed grasp
drops it).
"""

from __future__ import annotations

import contextlib
import functools
import time

import numpy as np

from ocm.calibration.hall import fit_hall
from ocm.control.chain_estimator import ChainEstimator
from ocm.control.chain_pd import ChainGains, ChainPD
from ocm.errors import DataError, RangeError, SafetyError
from ocm.gripper.grasp import Gripper
from ocm.lut import default_lut
from ocm.robot.kinematics import quaternion_angle_error
from ocm.robot.model import Robot
from ocm.twin.chain import ChainTwin

#: the object's predefined position: the model's tool point at these pressures (Pa; reachable by
#: construction), base segment first
OBJECT_PRESSURES = (18e3, 12e3, 15e3, 12e3, 16e3, 9e3)
#: set-point offsets from the object (m): beside-above, above, around it, lifted, placed
OFFSETS = ((-0.03, 0.0, 0.03), (0.0, 0.0, 0.025), (0.0, 0.0, 0.0), (0.0, 0.0, 0.025), (0.025, 0.025, 0.0))
STEP_NAMES = ("approach", "above", "around", "lift", "place")
CAPTURE_Z_M = 0.005  # vertical tolerance of a grasp (m)
GRASP_SAFETY = 1.5  # the gripper is commanded the pressure that holds this multiple of the mass


def plan(model: Robot, object_position=None):
    """The object's position and the five tool set points (m), world frame; RangeError for the
    predefined position on a robot that is not two-segment."""
    if object_position is None and 3 * model.K != len(OBJECT_PRESSURES):
        raise RangeError(f"robot {model.config.name!r} has {model.K} segment(s): the predefined object position "
                         "is for a two-segment robot; give the object's position")
    X = (np.asarray(model.fk(np.array(OBJECT_PRESSURES)).position, float) if object_position is None
         else np.asarray(object_position, float))
    return X, [X + np.array(o) for o in OFFSETS]


_SET_POINTS: dict = {}  # the model's set points (IK + sensitivity) by (config, limit, target, payload)


@functools.lru_cache(maxsize=1)
def grasp_span() -> tuple[float, float]:
    """(smallest, largest) sphere diameter (m) the task's gripper can grasp (:meth:`Gripper.span`)."""
    return Gripper().span()


@functools.lru_cache(maxsize=8)
def _gripper(diameter, mass, mu):
    """(Gripper, its grasp of the sphere for GRASP_SAFETY x ``mass``, the open fingertip radius (m));
    RangeError naming the object if the gripper cannot hold it."""
    gripper = Gripper()
    try:
        grasp = gripper.grasp("sphere", diameter, GRASP_SAFETY * mass, mu)
    except RangeError as exc:
        raise RangeError(f"the grasp of the {mass:g} kg, {diameter * 1e3:.4g} mm sphere (planned for "
                         f"{GRASP_SAFETY:g} x its mass): {exc.message}") from None
    return gripper, grasp, gripper.span()[1] / 2


def _direct(robot, seed, dt, faults):
    """The chain twin as the plant: (plant, truth, Hall calibrations, lock, close)."""
    twin = ChainTwin(robot, seed=seed, dt_s=dt, faults=faults)
    cals = [fit_hall(V[i], L[i]) for V, L in twin.hall_calibration() for i in range(3)]
    return twin, twin, cals, contextlib.nullcontext(), lambda: None


def _serial(robot, seed, rate_Hz, faults):
    """The chain twin behind an in-process emulator (board and IMUs on pseudo-terminals) and a
    :class:`SerialRig` to it with a test rig's limits: (rig, the emulated twin, the rig's Hall
    calibrations, the emulator's lock, close)."""
    from ocm.hardware.devices import chain_twin_device_model
    from ocm.hardware.emulator import Emulator
    from ocm.hardware.rig import SerialRig, load_rig
    from ocm.hardware.testrig import EMULATED_WATCHDOG_S, emulated_rig_config

    model, cals = chain_twin_device_model(seed, robot, faults=faults)
    # 7 pressures + 6 Hall voltages at 100 Hz need more than 115200 baud (the rig config's link budget)
    em = Emulator(model, sample_rate_Hz=rate_Hz, board_baud=230400, watchdog_s=EMULATED_WATCHDOG_S).start()
    try:
        rig = SerialRig(load_rig(emulated_rig_config(em, hall_calibrations=cals)))
    except BaseException:
        em.stop()
        raise

    def close():
        try:
            rig.close()
        finally:
            em.stop()

    return rig, model.twin, list(rig.hall_calibrations), em.lock, close


def run_pick_place(robot="two_segment_gripper_fit", seed=0, closed=True, step_s=5.0, rate_Hz=100.0,
                   diameter=0.03, mass=0.05, mu=0.5, gains: ChainGains | None = None, object_position=None,
                   faults=None, grasp_s=1.0, serial=False) -> dict:
    """One run; returns per-step metrics and the time series (SI). ``faults``: a
    :class:`ocm.twin.sensors.SensorFaults` for the twin (a sensor fault vents the run).
    ``serial``: the same controller through the emulator and a :class:`SerialRig` over
    pseudo-terminals, in real time (the truth is the emulated twin's); else the twin directly,
    in simulated time."""
    t_wall = time.perf_counter()
    dt = 1.0 / rate_Hz
    plant, truth, cals, lock, close = (_serial(robot, seed, rate_Hz, faults) if serial
                                       else _direct(robot, seed, dt, faults))
    try:
        r = _run(plant, truth, cals, lock, seed, closed, step_s, rate_Hz, diameter, mass, mu, gains,
                 object_position, grasp_s, t_wall)
    finally:
        close()
    r["plant"] = ("SerialRig through the emulator over pseudo-terminals, real time" if serial
                  else "the chain twin directly, simulated time")
    return r


def _run(plant, truth, cals, lock, seed, closed, step_s, rate_Hz, diameter, mass, mu, gains, object_position,
         grasp_s, t_wall) -> dict:
    """The task on ``plant``; ``truth`` (the chain twin, read under ``lock``) for the metrics."""
    dt = 1.0 / rate_Hz
    model = Robot(truth.nominal, lut=default_lut)
    est = ChainEstimator(cals, truth.nominal.segments)
    ctl = ChainPD(model, plant.limits.max_Pa, dt, gains, closed)
    gripper, grasp, open_radius = _gripper(diameter, mass, mu)
    X_obj, targets = plan(model, object_position)
    sps = []
    for i, X in enumerate(targets):
        key = (truth.nominal.model_dump_json(), ctl.p_max, tuple(X.tolist()), mass if i >= 3 else 0.0)
        if key not in _SET_POINTS:
            try:
                _SET_POINTS[key] = ctl.set_point(X, payload_kg=key[-1])
            except RangeError as exc:
                load = f" with the {mass:g} kg object held" if i >= 3 else ""
                # the message alone: its remedy (saturate) is no argument of this experiment
                raise RangeError(f"step {i + 1} ({STEP_NAMES[i]}){load}: {exc.message}") from None
        sps.append(_SET_POINTS[key])
    n_step = int(round(step_s * rate_Hz))
    rows, steps, state = [], [], {"held": False, "g": 0.0, "status": "completed", "tick": 0}
    t_start = plant.time()

    cmd = np.zeros(3 * model.K + 1)  # the command buffer: columns, then the gripper (the plants copy it)

    def ticks(n, sp):
        target = sp.target.tolist()
        for _ in range(n):
            m = plant.read()
            e = est.update(m.t, m.seq, m.hall_V, m.quat_wxyz)
            cmd[:-1] = ctl.step(e.su)
            cmd[-1] = state["g"]
            plant.send_pressures(cmd)
            state["tick"] += 1
            plant.wait_until(t_start + state["tick"] * dt)
            imu1 = plant.read().quat_wxyz[0].tolist()
            with lock:
                rows.append([plant.time() - t_start, *truth.position.tolist(), *target, *truth.quaternion.tolist(),
                             *imu1, *truth.pressure.tolist()])

    def now():
        with lock:
            return truth.position.copy(), truth.quaternion.copy(), float(truth.pressure[-1])

    try:
        for i, sp in enumerate(sps):
            ctl.start(sp)
            ticks(n_step, sp)
            x, q, _ = now()
            q_ref = model.fk(sp.pressures, payload_kg=mass if i >= 3 else 0.0).quaternion
            steps.append({"step": i + 1, "name": STEP_NAMES[i], "target_m": sp.target.tolist(),
                          "position_error_m": float(np.linalg.norm(x - sp.target)),
                          "orientation_error_rad": float(quaternion_angle_error(q, q_ref))})
            if i == 2:  # grasp: close the gripper at the grasp pressure for grasp_s
                off = x - X_obj
                lateral, vertical = float(np.hypot(off[0], off[1])), float(abs(off[2]))
                state["g"] = grasp["pressure_Pa"]
                ticks(int(round(grasp_s * rate_Hz)), sp)
                pg = now()[2]
                holds = gripper.holdable_mass(grasp["contact_angle_rad"], pg, mu) >= mass * (1 - 1e-9)
                held = bool(lateral < open_radius - diameter / 2 and vertical < CAPTURE_Z_M and holds)
                state["held"] = held
                steps[-1].update(grasp_lateral_error_m=lateral, grasp_vertical_error_m=vertical,
                                 gripper_pressure_Pa=pg, grasp_success=held)
                if held:  # the object hangs from the gripper from now on
                    with lock:
                        truth.set_load(payload_kg=mass)
    except (DataError, SafetyError) as exc:  # bad data or a lost device: vent, say so, stop
        state["status"] = f"vented at t = {plant.time() - t_start:.2f} s: {exc}"
        try:
            plant.vent()
        except SafetyError as vexc:
            state["status"] += f"; {vexc}"
    held = state["held"]
    data = np.array(rows)
    return {
        "closed_loop": closed, "seed": seed, "robot": truth.nominal.name,
        "truth": "ChainTwin (mismatched stiffness, radius, pressure gains; regulator lag), not the model",
        "object_m": X_obj.tolist(), "object_diameter_m": diameter, "object_mass_kg": mass,
        "grasp_pressure_Pa": grasp["pressure_Pa"], "grasp_success": held, "slip_m": 0.0 if held else None,
        "status": state["status"], "steps": steps, "ticks": state["tick"], "truth_payload_kg": truth.payload_kg,
        "mean_position_error_m": float(np.mean([s["position_error_m"] for s in steps])) if steps else None,
        "duration_s": float(data[-1, 0]), "runtime_s": time.perf_counter() - t_wall,
        "series": data,
    }


SERIES = ["t_s", "x_m", "y_m", "z_m", "x_ref_m", "y_ref_m", "z_ref_m", "qw", "qx", "qy", "qz",
          "imu1_qw", "imu1_qx", "imu1_qy", "imu1_qz"]


def _rpy(q):
    """Roll, pitch, yaw (rad) of quaternions (n, 4) (w, x, y, z), R = Rz Ry Rx."""
    w, x, y, z = q.T
    return np.stack([np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                     np.arcsin(np.clip(2 * (w * y - z * x), -1, 1)),
                     np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))], axis=1)


def plot_pick_place(runs: dict, path) -> None:
    """Fig. 8E/F: tool position per axis with its five set points (open and closed loop), and the
    first trunk's orientation from its IMU."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True, constrained_layout=True)
    for n, (name, r) in enumerate(runs.items()):
        d = r["series"]
        ls = "-" if r["closed_loop"] else "--"
        for a in range(3):
            axes[a].plot(d[:, 0], d[:, 1 + a] * 1e3, ls, color=f"C{n}", lw=1.3, label=f"{name} (truth)")
        rpy = _rpy(d[:, 11:15])
        for a, lab in enumerate(("roll", "pitch", "yaw")):
            axes[3].plot(d[:, 0], np.degrees(rpy[:, a]), ls, color=f"C{a + 2}", lw=1.1, label=f"{lab}, {name}")
    d = next(iter(runs.values()))["series"]
    for a, lab in enumerate("xyz"):
        axes[a].step(d[:, 0], d[:, 4 + a] * 1e3, "k:", lw=1, where="post", label="set points (5 steps)")
        axes[a].set_ylabel(f"{lab} (mm, world)")
    axes[0].legend(fontsize=8, loc="best")
    axes[3].set_ylabel("trunk 1, IMU (deg)")
    axes[3].set_xlabel("time (s)")
    lo, hi = axes[3].get_ylim()
    axes[3].set_ylim(lo, hi + 0.45 * (hi - lo))  # headroom: the legend above the traces
    axes[3].legend(fontsize=7, ncol=3, loc="upper left")
    axes[0].set_title("pick-and-place: tool position (truth of the mismatched chain twin) and set points")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_experiment_pick_place(out_dir=None, robot="two_segment_gripper_fit", seed=0, step_s=5.0, **kw) -> dict:
    """Open and closed loop, metrics per step beside each other; writes pick_place.json, the
    series CSVs and pick_place.png to ``out_dir``."""
    import json
    from pathlib import Path

    runs = {"open loop": run_pick_place(robot, seed, False, step_s, **kw),
            "closed loop": run_pick_place(robot, seed, True, step_s, **kw)}
    metrics = {k.replace(" ", "_"): {m: v for m, v in r.items() if m != "series"} for k, r in runs.items()}
    o, c = metrics["open_loop"], metrics["closed_loop"]
    metrics["closed_beats_open_every_step"] = all(
        b["position_error_m"] < a["position_error_m"] for a, b in zip(o["steps"], c["steps"]))
    metrics["paper"] = "Fig. 8E-F: reached and grasped within 25 s (no error figures given)"
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "pick_place.json").write_text(json.dumps(metrics, indent=2) + "\n")
        for k, r in runs.items():
            cols = SERIES + [f"p{i + 1}_Pa" for i in range(r["series"].shape[1] - len(SERIES))]
            np.savetxt(out / f"pick_place_{k.replace(' ', '_')}.csv", r["series"], delimiter=",",
                       header=",".join(cols), comments="", fmt="%.9g")
        plot_pick_place(runs, out / "pick_place.png")
    return metrics
