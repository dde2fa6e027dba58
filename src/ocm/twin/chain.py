"""A quasi-static twin of a chain of segments with a gripper channel (two-segment robot, Fig. 8B).

Truth model (not the controller's): the robot's geometry with every column radius off by the
mismatch's ``d_scale``, OCMs of the perturbed design (``k_b``, ``k_h`` scaled,
:func:`ocm.twin.mismatch.true_design`, its own LUT :func:`ocm.twin.plant.twin_lut`), a pressure
gain per column (the area spread, drawn from the seed), first-order regulators (time constant
``tau_s``) behind the command limiter, and the static equilibrium of that robot (its FK) under
its tool, the payload from the grasp on, and a tool force in any direction (world frame). The
sensors are the twin's models (:mod:`ocm.twin.sensors`): one Hall-and-IMU suite per trunk.
Channels: 3K column pressures and one gripper pressure (the last); the gripper channel is
regulated the same way and reported, the gripper itself is :class:`ocm.gripper.grasp.Gripper`.
docs/model.md section 13, "Pick-and-place".
"""

from __future__ import annotations

import math

import numpy as np

from ocm.errors import SafetyError
from ocm.lut import default_lut
from ocm.plant import Limiter, Measurement, PressureLimits
from ocm.robot.config import RobotConfig, load_robot
from ocm.robot.model import Robot
from ocm.robot.segment import quaternion_product, su_to_quaternion
from ocm.twin.mismatch import MismatchParams, true_design, true_robot
from ocm.twin.plant import twin_lut
from ocm.twin.sensors import HallParams, ImuParams, SensorBank, SensorFaults, SensorSuite, hall_calibration_data

_TRUTHS: dict = {}  # truth robots by (config, mismatch): they do not depend on the seed
#: Newton tolerance of the truth's equilibrium per tick (m of column length, ``Robot.fk``'s ``tol``),
#: warm-started from the previous tick's state. Over a pick-and-place run (2 s steps, open and closed
#: loop) it moves the tool by at most 0.8 nm and the configuration by 2.4e-9 against 1e-9 m, and takes
#: 1.8 Newton iterations per tick instead of 2.6 (docs/model.md section 13, "Pick-and-place").
FK_TOL_M = 1e-7


def truth_robot(nominal: RobotConfig, mismatch: MismatchParams) -> Robot:
    """The twin's robot: radius scaled, OCMs of the perturbed design with their own LUT (cached)."""
    key = (nominal.model_dump_json(), mismatch)
    if key not in _TRUTHS:
        cfg = true_robot(nominal, mismatch)
        design = true_design(cfg.designs[0], mismatch)
        lut = default_lut if design is cfg.designs[0] else (lambda _d: twin_lut(design))
        _TRUTHS[key] = Robot(cfg, lut=lut)
    return _TRUTHS[key]


class ChainTwin:
    """Quasi-static truth of a K-segment robot plus a gripper channel (module doc), behind the
    :class:`ocm.plant.Plant` interface (3K + 1 channels, K IMUs); ``step`` advances one period."""

    def __init__(self, robot: RobotConfig | str = "two_segment_gripper_fit", seed: int = 0,
                 mismatch: MismatchParams | None = None, limits: PressureLimits | None = None,
                 tau_s: float = 0.08, dt_s: float = 0.01, gripper_max_Pa: float = 40e3,
                 faults: SensorFaults | None = None):
        self.nominal = robot if isinstance(robot, RobotConfig) else load_robot(robot)
        self.mismatch = MismatchParams() if mismatch is None else mismatch
        self.truth_robot = truth_robot(self.nominal, self.mismatch)
        cfg = self.truth_robot.config
        self.K = cfg.n_segments
        self.n = self.n_channels = 3 * self.K + 1
        self.limits = limits or PressureLimits(max_Pa=35e3)
        self.gripper_max = float(gripper_max_Pa)
        self.faults = faults or SensorFaults()
        self.tau, self.dt = float(tau_s), float(dt_s)
        rng = np.random.default_rng(seed)
        self.gain = 1.0 + self.mismatch.spread_area * rng.standard_normal(3 * self.K)
        self.sensors = [SensorSuite(3, HallParams(), ImuParams(), rng) for _ in range(self.K)]
        self._bank = SensorBank(self.sensors)  # all trunks sampled in one call
        self._a = 1.0 - math.exp(-self.dt / self.tau)  # regulator step per period
        self.t, self.seq = 0.0, 0
        self.command = np.zeros(self.n)
        self.pressure = np.zeros(self.n)
        self.payload_kg = 0.0
        self.f_ext = np.zeros(3)
        self._fe = None  # the tool force for the FK: None while it is zero
        self.vented = False
        self._limiter = Limiter(self.limits, 3 * self.K)
        self._z = None
        self._solved = None  # (pressures, payload, tool force) of the equilibrium held in the state
        self._state()

    # --- the plant side ---------------------------------------------------------------
    def send_pressures(self, p) -> np.ndarray:
        """Command 3K column pressures and the gripper pressure (Pa); columns through the limiter."""
        if self.vented:
            raise SafetyError("chain twin: vented; no command after venting")
        p = np.asarray(p, dtype=float).reshape(-1)
        if p.size != self.n:
            raise SafetyError(f"pressure command has {p.size} channels, the plant has {self.n}")
        *cols, g = p.tolist()
        cols, _ = self._limiter.step(cols, self.dt)
        g = g if g == g else float(self.command[-1])
        self.command = np.array((*cols, min(max(g, 0.0), self.gripper_max)))
        return self.command.copy()

    def vent(self) -> None:
        """Zero gauge pressure on every channel now; no command is taken afterwards."""
        self.command = np.zeros(self.n)
        self.vented = True

    def close(self) -> None:
        self.vent()

    def time(self) -> float:
        return self.t

    def wait_until(self, t: float) -> None:
        """Simulate whole periods until plant time ``t`` (s)."""
        while self.t < t - 1e-9 * self.dt:
            self.step()

    def step(self) -> None:
        """Advance one period: regulators, equilibrium, sample the sensors."""
        self.pressure = self.pressure + self._a * (self.command - self.pressure)
        self.t += self.dt
        self.seq += 1
        self._state()

    def read(self) -> Measurement:
        return self._meas

    def set_load(self, payload_kg: float = None, f_ext=None) -> None:
        """The grasped object's mass (kg) and a tool force (N, world), from now on."""
        if payload_kg is not None:
            self.payload_kg = float(payload_kg)
        if f_ext is not None:
            self.f_ext = np.asarray(f_ext, dtype=float).reshape(3)
            self._fe = self.f_ext if np.any(self.f_ext) else None

    def hall_calibration(self, n_points: int = 12):
        """Bench calibration pairs of every trunk's Hall sensors: list of (V (3, n), L (3, n))."""
        out = []
        for k, s in enumerate(self.sensors):
            seg, d = self.nominal.segments[k], self.nominal.designs[k]
            L = np.linspace(seg.floors * (d.l0_m * (1 + d.strain_min) + seg.spacer_m),
                            seg.floors * (d.l0_m * (1 + d.strain_max) + seg.spacer_m), n_points)
            out.append(hall_calibration_data(s, L))
        return out

    # --- truth ------------------------------------------------------------------------
    def _state(self) -> None:
        """The equilibrium at the regulated pressures and loads (solved again only when one of them
        changed: the same inputs give the same state), then one sensor sample."""
        P = self.pressure[:-1] * self.gain
        key = (P.tobytes(), self.payload_kg, None if self._fe is None else self._fe.tobytes())
        if key != self._solved:
            fk = self.truth_robot.fk(P, payload_kg=self.payload_kg, f_ext=self._fe, saturate=True, z0=self._z,
                                     tol=FK_TOL_M)
            # the FK's arrays are fresh per call: kept without copies
            self._z = self.su = fk.su
            self.position, self.quaternion = fk.position, fk.quaternion
            q, tips = (1.0, 0.0, 0.0, 0.0), []
            for k, su in enumerate(fk.su.tolist()):
                qk = su_to_quaternion(tuple(su))
                q = qk if k == 0 else quaternion_product(q, qk)  # tip plate k in the base frame
                tips.append(q)
            self.tip_quats, self._tips = q, tips
            self._lengths = fk.lengths.reshape(-1).tolist()  # (K, 3) truth column lengths
            self._solved = key
        hall, quats = self._bank.sample(self._lengths, self._tips)
        if self.faults.nan_from_s is not None and self.t >= self.faults.nan_from_s:
            hall = np.full_like(hall, np.nan)
        self._meas = Measurement(t=self.t, seq=self.seq, hall_V=hall, quat_wxyz=np.array(quats),
                                 pressure_Pa=self.pressure)
