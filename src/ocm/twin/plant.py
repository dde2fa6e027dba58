"""The digital twin: a simulated manipulator behind the :class:`ocm.plant.Plant` interface.

Per simulation step (``dt_s``, a fraction of the sensor period): the set-point that the host
sent ``latency_s`` ago enters the regulators (:mod:`ocm.twin.regulator`), the regulator
pressures times each column's pressure gain (area spread) give the static equilibrium of the
twin's own model under the tool load of the :class:`LoadSchedule` (:mod:`ocm.twin.equilibrium`),
plus the rest-length spread, through the hysteresis play (:mod:`ocm.twin.mismatch`); the
column lengths relax toward it (:mod:`ocm.twin.mechanics`): the ``quasi-static`` truth. With
``plant = "dynamic"`` the regulator pressures instead feed the tubes and chambers of the dynamic
model (:mod:`ocm.dynamics`) built on the same perturbed OCMs and geometry, integrated at its own
1 kHz rate (no hysteresis play there). At every sensor instant the Hall sensors and the IMU
sample the true state (:mod:`ocm.twin.sensors`).

What a controller sees is only :meth:`read`. Ground truth (lengths, configuration, tool
position, orientation, pressures, load) is logged separately, at the sensor instants, and
offered through :attr:`truth` for evaluation: a rig has no such channel. Everything is
reproducible from ``seed``.
"""

from __future__ import annotations

import bisect
import json
import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from ocm.dynamics.model import DynamicModel, DynamicsParams
from ocm.dynamics.pneumatics import PneumaticParams
from ocm.errors import DesignError
from ocm.plant import Limiter, Measurement, PressureLimits
from ocm.records import Records
from ocm.robot.segment import lengths_to_su, su_to_quaternion, tool_position
from ocm.twin.equilibrium import EquilibriumTable, saturation_pressure
from ocm.twin.mechanics import LoadSchedule, MechanicsParams, relax_step
from ocm.twin.mismatch import MismatchParams, draw, play_step, true_design, true_robot
from ocm.twin.regulator import RegulatorParams, quantise, regulator_step
from ocm.twin.sensors import HallParams, ImuParams, SensorFaults, SensorSuite, hall_calibration_data

#: Coarse LUT grid for the twin's perturbed OCMs (its own force maps; see twin_lut).
TWIN_LUT_GRID = dict(n_strain=65, pressure_step_Pa=2500.0, n_force=65, n_bend_strain=9, n_bend_angle=9,
                     bend_pressure_step_Pa=20000.0, n_bend_moment=17)


#: the twin's truth models: the relaxation toward the static equilibrium (``stack``: of OCM tables
#: from the N-layer model), the dynamic model
PLANTS = ("quasi-static", "dynamic", "stack")


@dataclass(frozen=True)
class TwinConfig:
    """Everything that defines a twin besides its robot and seed (SI)."""

    # the paper's 0-30 kPa workspace plus room for the closed loop's corrections
    limits: PressureLimits = field(default_factory=lambda: PressureLimits(max_Pa=35e3))
    regulator: RegulatorParams = field(default_factory=RegulatorParams)
    mechanics: MechanicsParams = field(default_factory=MechanicsParams)
    mismatch: MismatchParams = field(default_factory=MismatchParams)
    hall: HallParams = field(default_factory=HallParams)
    imu: ImuParams = field(default_factory=ImuParams)
    faults: SensorFaults = field(default_factory=SensorFaults)
    substeps: int = 2
    latency_s: float = 0.005
    table_step_Pa: float = 1000.0
    monitor_noise_Pa: float = 50.0
    monitor_quantum_Pa: float = 0.5e6 / 4096
    plant: str = "quasi-static"
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    pneumatics: PneumaticParams = field(default_factory=PneumaticParams)

    def __post_init__(self):
        if self.plant not in PLANTS:
            raise DesignError(f"twin: plant = {self.plant!r} is not a truth model: choose one of {', '.join(PLANTS)}")
        if not 1 <= self.substeps <= 100:
            raise DesignError(f"twin: substeps = {self.substeps!r} must be in 1..100")
        if not (0 <= self.latency_s < 1.0):
            raise DesignError(f"twin: latency_s = {self.latency_s!r} must be in [0, 1) s")
        if self.limits.hardware_max_Pa > self.regulator.max_Pa:
            raise DesignError(f"twin: limits.hardware_max_Pa = {self.limits.hardware_max_Pa:g} Pa exceeds the "
                              f"regulator range {self.regulator.max_Pa:g} Pa")

    def with_(self, **changes) -> "TwinConfig":
        return replace(self, **changes)


def twin_lut(design, model: str = "layer"):
    """LUT of the twin's (perturbed) OCM design on :data:`TWIN_LUT_GRID` from the per-layer or the
    N-layer ``stack`` model, memoised and cached on disk with the other LUTs (:func:`ocm.lut.cached_lut`)."""
    from ocm.lut import LUTGrid, cached_lut

    return cached_lut(design, LUTGrid(**TWIN_LUT_GRID), progress=False, selfcheck=0, quiet=True, model=model)


_MODELS: dict = {}
_TABLES: dict = {}  # equilibrium tables shared by twins of one model (they do not depend on the seed)


def twin_model(robot, mismatch: MismatchParams, lut_model: str = "layer"):
    """The twin's manipulator model: the robot's masses, its geometry with the column radius
    off by ``d_scale``, and the twin's OCM force maps (``k_b``, ``k_h`` scaled), tabulated from
    the per-layer model or (``lut_model = "stack"``) the N-layer stack model. Cached."""
    from ocm.robot.config import RobotConfig, load_robot
    from ocm.robot.segment import RobotModel

    config = true_robot(robot if isinstance(robot, RobotConfig) else load_robot(robot), mismatch)
    design = true_design(config.designs[0], mismatch)
    key = (json.dumps(config.model_dump(), sort_keys=True), design.digest, lut_model)
    if key not in _MODELS:
        own = design is config.designs[0] and lut_model == "layer"
        lut = None if own else (lambda _: twin_lut(design, lut_model))
        _MODELS[key] = RobotModel(config, lut=lut)
    return _MODELS[key]


class TruthLog:
    """Ground truth at the sensor instants (arrays, SI): ``t``, ``lengths`` (N, 3), ``su`` (N, 3),
    ``position`` (N, 3) world, ``quat_base`` (N, 4), ``pressure`` (N, 3) regulator outputs,
    ``setpoint`` (N, 3) as the regulators took them, ``tool_load_N`` (N,) along gravity.

    ``window``: keep only the latest that many records in memory (None: all); ``path``: also
    stream every record to this CSV file, in batches (:class:`ocm.records.Records`).
    """

    FIELDS = {"t": 0, "lengths": 3, "su": 3, "position": 3, "quat_base": 4, "pressure": 3, "setpoint": 3,
              "tool_load_N": 0}

    def __init__(self, window: int | None = None, path=None):
        self._records = Records(self.FIELDS, window, path)

    def append(self, row) -> None:
        """One record: the flat values of :attr:`FIELDS` in order (20 floats)."""
        self._records.append(row)

    def __len__(self) -> int:
        return len(self._records)

    def __getattr__(self, name):
        if name in TruthLog.FIELDS:
            return self.__dict__["_records"].arrays()[name]
        raise AttributeError(name)

    def close(self) -> None:
        self._records.close()

    def at(self, t) -> dict:
        """Truth linearly interpolated at times ``t`` (s): dict of arrays."""
        rec = self._records.arrays()
        tt = rec["t"]
        t = np.asarray(t, dtype=float)
        out = {}
        for k in list(self.FIELDS)[1:]:
            a = rec[k]
            a2 = a.reshape(len(tt), -1)
            cols = [np.interp(t, tt, a2[:, c]) for c in range(a2.shape[1])]
            out[k] = np.stack(cols, -1).reshape(t.shape + a.shape[1:])
        return out


class DigitalTwin:
    """Simulated manipulator implementing :class:`ocm.plant.Plant` (module docstring).

    ``robot``: robot config or built-in name (default ``paper``); ``config``: :class:`TwinConfig`;
    ``seed``: every random draw (mismatch, sensors, noise) follows from it; ``load``: the tool
    load against time (:class:`LoadSchedule`; loads along gravity only). ``truth_window``,
    ``truth_path``: of the :class:`TruthLog` (bounded memory and a CSV record for long runs).
    """

    def __init__(self, robot="paper", config: TwinConfig | None = None, seed: int = 0,
                 load: LoadSchedule | None = None, truth_window: int | None = None, truth_path=None):
        self.config = cfg = config or TwinConfig()
        self.truth_window, self.truth_path = truth_window, truth_path
        self._truth = None
        self.load = load or LoadSchedule.constant()
        self.model = twin_model(robot, cfg.mismatch, "stack" if cfg.plant == "stack" else "layer")
        m = self.model
        self.n_channels = 3
        self.limits = cfg.limits
        rng_draw, rng_sensors, self._rng_noise = (np.random.default_rng(s) for s in
                                                  np.random.SeedSequence(seed).spawn(3))
        seg = m.segment
        self.drawn = draw(cfg.mismatch, seg.floors, rng_draw)
        self.sensors = SensorSuite(3, cfg.hall, cfg.imu, rng_sensors)
        self._gain = self.drawn.pressure_gain.tolist()
        self._dl0 = ((self.drawn.l0_scale - 1.0).sum(axis=1) * seg.l0).tolist()
        self._seg = (seg.floors, seg.l0, seg.spacer)
        self._geometry = m.geometry
        self._dirs = self._geometry.directions
        self.hysteresis_half_width_m, self.hysteresis_travel_m = self._hysteresis()
        d = m.design
        self._stops = [(seg.floors * (seg.l0 * (1 + d.strain_min) + seg.spacer) + dl * (1 + d.strain_min),
                        seg.floors * (seg.l0 * (1 + d.strain_max) + seg.spacer) + dl * (1 + d.strain_max))
                       for dl in self._dl0]
        self._tw, self._w = self.load.along_gravity(m.gravity)
        self.table = self._table()
        self.period = 1.0 / cfg.imu.rate_Hz
        self.dt = self.period / cfg.substeps
        self.phi = cfg.mechanics.transition(self.dt)
        self.dynamic_model = self._build_dynamic_model() if cfg.plant == "dynamic" else None
        self._pending: deque = deque()
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _hysteresis(self) -> tuple[float, float]:
        """(half-width, travel) in m of a column's length play (:mod:`ocm.twin.mismatch`)."""
        m, mis = self.model, self.config.mismatch
        seg, d = m.segment, m.design
        k_ocm = -float(m.ocm_force(np.array([0.01]), 0.0)[0] - m.ocm_force(np.array([-0.01]), 0.0)[0]) / (0.02 * seg.l0)
        span = float(abs(m.ocm_force(np.array([d.strain_min]), 0.0)[0] - m.ocm_force(np.array([d.strain_max]), 0.0)[0]))
        stroke = seg.floors * seg.l0 * (d.strain_max - d.strain_min)
        return 0.5 * seg.floors * mis.hysteresis * span / k_ocm, mis.hysteresis_travel * stroke

    def _build_dynamic_model(self) -> DynamicModel:
        """The dynamic truth on the twin's OCMs and geometry, with the drawn spread: each column's
        pressure-area gain and its floors' rest lengths (mean scale ``1 + dl0/(F l0)``)."""
        cfg, seg = self.config, self.model.segment
        n = self.dt / cfg.dynamics.dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise DesignError(f"twin: the step {self.dt:g} s is not a whole number of dynamics steps "
                              f"of {cfg.dynamics.dt_s:g} s")
        self._n_dyn = int(round(n))
        scale = [1.0 + dl / (seg.floors * seg.l0) for dl in self._dl0]
        dyn = DynamicModel(self.model, cfg.dynamics, area_gain=self._gain, l0_scale=scale)
        self._load_dir_base = dyn.tool_force(self.model.down)  # a unit tool load, base frame
        return dyn

    def _tool_force_base(self, t: float) -> np.ndarray:
        """The schedule's tool load (along gravity) as a force in the base frame (N)."""
        return self._load_dir_base * self._tool_load(t)

    def _table(self) -> EquilibriumTable:
        cfg, m = self.config, self.model
        w_lo, w_hi = min(self._w), max(self._w)
        step = cfg.table_step_Pa
        p_cap = min(cfg.limits.max_Pa * max(self._gain), m.p_max)
        p_top = min(p_cap, saturation_pressure(m, w_lo, p_cap, step) + step)
        n_w = 1 if w_hi - w_lo < 1e-9 else max(2, int(math.ceil((w_hi - w_lo) / 0.5)) + 1)
        key = (id(m), p_top, step, w_lo, w_hi, n_w)
        if key not in _TABLES:
            _TABLES[key] = EquilibriumTable(m, p_top, step, np.linspace(w_lo, w_hi, n_w))
        return _TABLES[key]

    def reset(self) -> None:
        """Back to t = 0, vented and at rest (the draws of mismatch and sensor imperfections stay)."""
        self.t, self._n = 0.0, 0
        self.seq = 0
        self.p = [0.0, 0.0, 0.0]
        self.setpoint = [0.0, 0.0, 0.0]
        self._pending.clear()
        self._limiter = Limiter(self.limits, 3, t0=self.t)
        w = self._tool_load(0.0)
        self._x_eq = self._mean_equilibrium(self.p, w)
        self.z = [0.0, 0.0, 0.0]
        self.l = list(self._x_eq)
        self.v = [0.0, 0.0, 0.0]
        if self.dynamic_model is not None:
            self._l = self.dynamic_model.static(np.zeros(3), f_base=self._tool_force_base(0.0))
            self._v = np.zeros(3)
            self._c = self.dynamic_model.content(self._l, np.zeros(3))
            self.chamber = np.zeros(3)
            self.l = self._l.tolist()
        if self._truth is not None:
            self._truth.close()
        self._truth = TruthLog(self.truth_window, self.truth_path)
        self._frozen = None
        self._sample()

    def _tool_load(self, t: float) -> float:
        """Tool load along gravity (N) at time ``t``: the schedule, piecewise linear."""
        ts, w = self._tw, self._w
        if t <= ts[0]:
            return w[0]
        if t >= ts[-1]:
            return w[-1]
        k = bisect.bisect_right(ts, t) - 1
        return w[k] + (w[k + 1] - w[k]) * (t - ts[k]) / (ts[k + 1] - ts[k])

    def _mean_equilibrium(self, p, w) -> list:
        """Equilibrium lengths on the mean force curves: table at the column-gain pressures, plus
        the rest-length spread scaled by each column's stretch."""
        F, l0, spacer = self._seg
        l = self.table([g * x for g, x in zip(self._gain, p)], w)
        return [x + d * (x / F - spacer) / l0 for x, d in zip(l, self._dl0)]

    # ------------------------------------------------------------------ Plant interface
    def time(self) -> float:
        return self.t

    def send_pressures(self, p_Pa) -> np.ndarray:
        applied = self._limiter(p_Pa, self.t)
        self._pending.append((self.t + self.config.latency_s, applied.tolist()))
        return applied

    def read(self) -> Measurement:
        return self._measurement if self._frozen is None else self._frozen

    def wait_until(self, t: float) -> None:
        while self.t + 0.5 * self.dt <= t:
            self._substep()

    def vent(self) -> None:
        self._limiter.reset([0.0, 0.0, 0.0], self.t)
        self._pending.clear()
        self.setpoint = [0.0, 0.0, 0.0]
        self._pending.append((self.t, [0.0, 0.0, 0.0]))

    def close(self) -> None:
        self.vent()
        self._truth.close()

    def settle(self, duration_s: float) -> None:
        """Quasi-static shortcut (twin only): let ``duration_s`` pass with the regulators at their
        set-points and the robot at rest in its equilibrium (hysteresis state updated), then take
        one sensor sample. For sweeps that would otherwise wait for every point to settle."""
        n = max(1, int(round(duration_s / self.period)))
        while self._pending:
            self.setpoint = self._pending.popleft()[1]
        reg = self.config.regulator
        self.p = [quantise(sp, reg) for sp in self.setpoint]
        if self.dynamic_model is not None:
            self._settle_dynamic(n)
            return
        x = self._mean_equilibrium(self.p, self._tool_load(self.t + n * self.period))
        h, travel = self.hysteresis_half_width_m, self.hysteresis_travel_m
        self.z = [play_step(z, xn - xo, h, travel) for z, xn, xo in zip(self.z, x, self._x_eq)]
        self._x_eq = x
        self.l = [min(max(xi - zi, lo), hi) for xi, zi, (lo, hi) in zip(x, self.z, self._stops)]
        self.v = [0.0, 0.0, 0.0]
        self._n += n * self.config.substeps
        self.t = self._n * self.dt
        self._sample()

    def _settle_dynamic(self, n: int) -> None:
        """:meth:`settle` on the dynamic truth: at rest in its static equilibrium at the regulator
        pressures, the chambers at those pressures."""
        p = np.array(self.p)
        self._l = self.dynamic_model.static(p, f_base=self._tool_force_base(self.t + n * self.period), l0=self._l)
        self._v = np.zeros(3)
        self._c = self.dynamic_model.content(self._l, p)
        self.chamber = p
        self.l = self._l.tolist()
        self._n += n * self.config.substeps
        self.t = self._n * self.dt
        self._sample()

    # ------------------------------------------------------------------ evaluation channel
    @property
    def truth(self) -> TruthLog:
        """Ground truth, for evaluation only (a rig has no such attribute)."""
        return self._truth

    def hall_calibration_data(self, n_points: int = 12):
        """Bench calibration of the Hall sensors: (voltages (3, K), reference lengths (3, K)) over
        each column's length range (strain limits of its OCMs)."""
        F, l0, spacer = self._seg
        d = self.model.design
        lengths = np.linspace(F * (l0 * (1 + d.strain_min) + spacer), F * (l0 * (1 + d.strain_max) + spacer), n_points)
        return hall_calibration_data(self.sensors, lengths)

    # ------------------------------------------------------------------ simulation
    def _substep(self) -> None:
        cfg, dt = self.config, self.dt
        self._n += 1
        t_end = self._n * dt
        while self._pending and self._pending[0][0] <= t_end - 1e-12:
            self.setpoint = self._pending.popleft()[1]
        reg = cfg.regulator
        p_prev = self.p
        self.p = [regulator_step(p, sp, dt, reg) for p, sp in zip(self.p, self.setpoint)]
        if self.dynamic_model is not None:
            self.chamber = self.dynamic_model.advance(self._l, self._v, self._c, p_prev, self.p, self._n_dyn,
                                             self._tool_force_base(t_end), cfg.pneumatics)
            self.l = self._l.tolist()
            self.t = t_end
            if self._n % cfg.substeps == 0:
                self._sample()
            return
        x = self._mean_equilibrium(self.p, self._tool_load(t_end))
        h, travel = self.hysteresis_half_width_m, self.hysteresis_travel_m
        self.z = [play_step(z, xn - xo, h, travel) for z, xn, xo in zip(self.z, x, self._x_eq)]
        self._x_eq = x
        for i, (lo, hi) in enumerate(self._stops):
            l, v = relax_step(self.l[i], self.v[i], x[i] - self.z[i], self.phi)
            if l > hi or l < lo:  # the OCMs' strain limits are hard stops: no overshoot past them
                l, v = (hi, min(v, 0.0)) if l > hi else (lo, max(v, 0.0))
            self.l[i], self.v[i] = l, v
        self.t = t_end
        if self._n % cfg.substeps == 0:
            self._sample()

    def _sample(self) -> None:
        cfg, g = self.config, self._geometry
        su = lengths_to_su(self.l, self._dirs, g.d)
        q = su_to_quaternion(su)
        pos = tool_position(su, g)
        self._truth.append([self.t, *self.l, *su, *pos, *q, *self.p, *self.setpoint, self._tool_load(self.t)])
        hall, quat = self.sensors.sample(self.l, q)
        qm = cfg.monitor_quantum_Pa
        noise = (cfg.monitor_noise_Pa * self._rng_noise.standard_normal(3)).tolist()
        p_meas = np.array([max(0.0, qm * round((p + n) / qm)) for p, n in zip(self.p, noise)])
        f = cfg.faults
        if f.nan_from_s is not None and self.t >= f.nan_from_s - 1e-12:
            hall = np.full(3, np.nan)
        self.seq += 1
        self._measurement = Measurement(t=self.t, seq=self.seq, hall_V=hall, quat_wxyz=quat[None, :],
                                        pressure_Pa=p_meas)
        if f.freeze_from_s is not None and self.t >= f.freeze_from_s - 1e-12 and self._frozen is None:
            self._frozen = self._measurement
