"""What every experiment shares: the setup (model, plant factory, calibrations, controller
settings), running open and closed loop on fresh plants, evaluation against the twin's ground
truth or the sensors' estimate, and the CSV / JSON outputs.

An experiment talks to its plants only through :class:`ocm.plant.Plant`. A plant factory
``make_plant(load)`` returns a ready plant for one run; ``load`` (:class:`LoadSchedule`) is
what the experiment puts on the tool: the twin simulates it, a rig's factory tells the
operator (or ignores it). Evaluation uses ground truth only through a plant's explicit
``truth`` channel (the twin has one, a rig does not); without it, metrics use the sensors'
estimate and say so (``position_source``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ocm.calibration.hall import fit_hall
from ocm.control.estimator import Estimator
from ocm.control.inverse import Box, InverseTable
from ocm.control.loop import RunResult, SafetyParams, run
from ocm.control.openloop import OpenLoopController
from ocm.control.pd import Gains, PDController
from ocm.control.reference import Reference, configuration_reference
from ocm.plant import PressureLimits
from ocm.robot.segment import RobotModel
from ocm.twin.mechanics import LoadSchedule

#: Control rate of every experiment (Hz), the paper's sensor rate.
RATE_HZ = 100.0
#: Default feed-forward lead (s): the nominal lag of regulators (tau 0.08 s), mechanics
#: (2 zeta / omega_n = 0.07 s), latency and sampling; see docs/model.md section 8.
LEAD_S = 0.2
#: Default closed-loop gains (docs/model.md section 8, "Settings").
GAINS = Gains()


@dataclass
class Setup:
    """Everything an experiment needs besides its own parameters.

    ``model``: the controller's :class:`RobotModel`; ``make_plant(load)``: a fresh plant per run;
    ``calibrations``: one Hall calibration per column; ``limits``: the plants' pressure limits;
    ``source``: a label for reports ("digital twin (quasi-static truth, seed 0)", "rig").
    """

    model: RobotModel
    make_plant: Callable
    calibrations: list
    limits: PressureLimits
    source: str = "plant"
    gains: Gains = GAINS
    lead_s: float = LEAD_S
    imu_weight: float = 0.3
    safety: SafetyParams = field(default_factory=SafetyParams)
    rate_Hz: float = RATE_HZ

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_Hz

    def estimator(self) -> Estimator:
        return Estimator(self.calibrations, self.model.geometry, self.imu_weight)


def twin_setup(robot="paper_fit", seed: int = 0, config=None, **settings) -> Setup:
    """A :class:`Setup` on digital twins of ``robot`` (default the calibrated ``paper_fit``) with ``seed``:
    the twin's Hall sensors are calibrated on the bench first
    (:meth:`DigitalTwin.hall_calibration_data` -> ``fit_hall``), as on the rig. ``settings``: Setup
    fields (gains, lead_s, imu_weight, safety)."""
    from ocm.twin.plant import DigitalTwin, TwinConfig

    cfg = config or TwinConfig()
    bench = DigitalTwin(robot, cfg, seed)
    V, L = bench.hall_calibration_data()
    cals = [fit_hall(V[i], L[i]) for i in range(3)]
    return Setup(model=RobotModel(robot), make_plant=lambda load: DigitalTwin(robot, cfg, seed, load),
                 calibrations=cals, limits=cfg.limits, source=f"digital twin ({cfg.plant} truth, seed {seed})",
                 **settings)


# ----------------------------------------------------------------------------- references

def rest_su(model, payload_kg: float = 0.0, tool_force_N: float = 0.0) -> np.ndarray:
    """Configuration (3,) of the vented robot under the load (the model's FK at zero pressure)."""
    f = tool_force_N * model.down if tool_force_N else None
    return model.equilibrium(np.zeros(3), payload_kg, f).su


def with_approach(t_main, su_main, su_start, ramp_s: float = 2.0, hold_s: float = 1.0, dt: float = 0.01):
    """Prefix a reference with a move from ``su_start`` to its first sample (linear over ``ramp_s``,
    a step if 0, then held for ``hold_s``). Returns (t (N,), su (N, 3), index of the first main sample)."""
    n_pre = int(round((ramp_s + hold_s) / dt))
    tp = np.arange(n_pre) * dt
    a = (np.clip(tp / ramp_s, 0.0, 1.0) if ramp_s > 0 else np.ones_like(tp))[:, None]
    pre = su_start[None, :] + a * (su_main[0] - su_start)[None, :]
    t = np.concatenate([tp, n_pre * dt + np.asarray(t_main, float) - float(t_main[0])])
    return t, np.concatenate([pre, su_main]), n_pre


def build_reference(setup: Setup, t, su, payload_kg=0.0, tool_force_N=None, what="reference") -> Reference:
    """The checked reference (RangeError before running if any sample is unreachable)."""
    return configuration_reference(setup.model, t, su, payload_kg, tool_force_N, setup.lead_s, setup.limits, what)


def inverse_table(setup: Setup, ref: Reference, w0_N: float = 0.0) -> InverseTable:
    """The controller's inverse table over the reference's configurations plus the PD's reach."""
    g = setup.gains
    reach = np.asarray(g.max_correction) + np.array([0.005, 0.05, 0.05])
    lo = np.minimum(ref.su.min(0), ref.su_ff.min(0)) - reach
    hi = np.maximum(ref.su.max(0), ref.su_ff.max(0)) + reach
    return InverseTable(setup.model, Box(tuple(lo), tuple(hi)), ref.payload_kg, w0_N)


# ----------------------------------------------------------------------------- runs

@dataclass
class Run:
    """One controller's run: the loop result, the plant's ground truth at the ticks (or None)."""

    result: RunResult
    truth: dict | None

    @property
    def log(self) -> dict:
        return self.result.log

    @property
    def position(self) -> np.ndarray:
        """Tool positions (N, 3) to evaluate: ground truth if the plant had it, else the estimate."""
        return self.truth["position"] if self.truth is not None else self.log["position_est"]

    @property
    def quat(self) -> np.ndarray:
        return self.truth["quat_base"] if self.truth is not None else self.log["quat_est"]


def run_controllers(setup: Setup, ref: Reference, load: LoadSchedule, which=("open_loop", "closed_loop"),
                    force_estimator=None, gains: Gains | None = None, table: InverseTable | None = None) -> dict:
    """Run each controller of ``which`` along ``ref`` on a fresh plant; returns {name: Run}."""
    out = {}
    for name in which:
        plant = setup.make_plant(load)
        try:
            ctrl: OpenLoopController | PDController
            if name == "open_loop":
                ctrl = OpenLoopController(setup.limits, setup.dt, setup.estimator())
            else:
                tab = table if table is not None else inverse_table(setup, ref)
                ctrl = PDController(setup.estimator(), tab, gains or setup.gains, setup.limits, setup.dt,
                                    force_estimator)
            res = run(plant, ctrl, ref, setup.safety)
            truth = plant.truth.at(res.log["t"]) if hasattr(plant, "truth") and res.log["t"].size else None
        finally:
            plant.close()
        out[name] = Run(res, truth)
    return out


def position_source(runs: dict) -> str:
    return "ground truth (twin)" if all(r.truth is not None for r in runs.values()) else \
        "sensor estimate (no ground truth on this plant)"


def position_rmse(run_: Run, ref: Reference, start: int) -> float:
    """RMSE (m) between the evaluated tool positions and the reference from tick ``start`` on."""
    n = run_.log["t"].size
    if not run_.result.completed or n <= start:
        return math.nan
    e = run_.position[start:n] - ref.position[start:n]
    return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))


# ----------------------------------------------------------------------------- outputs

def write_log(path: Path, run_: Run, ref: Reference, extra: dict | None = None) -> None:
    """CSV of one run (SI units in the column names; positions ``*_world_m`` in the world frame,
    tip orientations ``*_q{w,x,y,z}_base`` in the base frame, as ``workspace.csv``). ``skipped``
    is 1 on a tick the loop's catch-up policy skipped (no read, no command: the row holds the
    last command and estimate; :mod:`ocm.control.loop`), so a reader can leave those rows out."""
    log, n = run_.log, run_.log["t"].size
    cols = {"t_s": log["t"]}
    for j, a in enumerate("xyz"):
        cols[f"ref_{a}_world_m"] = ref.position[:n, j]
    for j, a in enumerate(("S_m", "ux_rad", "uy_rad")):
        cols[f"ref_{a}"] = ref.su[:n, j]
    for j, a in enumerate("xyz"):
        cols[f"est_{a}_world_m"] = log["position_est"][:, j]
    for j, a in enumerate(("S_m", "ux_rad", "uy_rad")):
        cols[f"est_{a}"] = log["su_est"][:, j]
    for j, a in enumerate("wxyz"):
        cols[f"est_q{a}_base"] = log["quat_est"][:, j]
    if run_.truth is not None:
        for j, a in enumerate("xyz"):
            cols[f"true_{a}_world_m"] = run_.truth["position"][:, j]
        for j, a in enumerate("wxyz"):
            cols[f"true_q{a}_base"] = run_.truth["quat_base"][:, j]
        cols["true_tool_load_N"] = run_.truth["tool_load_N"]
    for j in range(3):
        cols[f"p{j + 1}_cmd_Pa"] = log["p_cmd"][:, j]
        cols[f"p{j + 1}_meas_Pa"] = log["p_meas"][:, j]
    cols["saturated"] = log["saturated"]
    cols["compute_s"] = log["compute_s"]
    cols["skipped"] = log["skipped"]
    for k, v in (extra or {}).items():
        cols[k] = np.asarray(v)[:n]
    write_csv(path, cols)


def write_csv(path: Path, cols: dict) -> None:
    names = list(cols)
    data = np.column_stack([np.asarray(cols[k], dtype=float) for k in names]) if names else np.zeros((0, 0))
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")


def write_metrics(path: Path, metrics: dict) -> None:
    path.write_text(json.dumps(jsonable(metrics), indent=2, sort_keys=True) + "\n")


def jsonable(x):
    """``x`` with numpy values as plain Python, non-finite floats as None (JSON has no NaN)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def status_of(runs: dict) -> dict:
    """{controller: "completed" | message} of the runs."""
    return {k: ("completed" if r.result.completed else r.result.message) for k, r in runs.items()}
