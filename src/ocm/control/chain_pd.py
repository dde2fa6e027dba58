"""PID on the configuration of a chain of segments, with model feed-forward (6 channels + gripper).

Per set point (a tool position): the controller's model (:class:`ocm.robot.model.Robot`, the
nominal robot) gives the feed-forward pressures ``P_ff`` (IK, eq. 36: least pressures) and the
configuration ``z_ref`` (K x (S, ux, uy)) it expects there, and the configuration's pressure
sensitivity ``J = dz/dP`` at ``P_ff`` (central differences of its FK). Per tick the estimate
``z`` (:class:`ocm.control.chain_estimator.ChainEstimator`) gives the error ``e = z_ref - z`` and

    P = P_ff + J^+ (kp e + ki int e dt - kd dz/dt)                (clamped to the limits)

(the paper's PD on the configuration, Fig. 4C, with an integral term as the one-segment loop
has). The integral stops while a channel sits at a limit (anti-windup). The gripper channel
is passed through from the task. Open loop is the same with the correction off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.errors import DesignError, RangeError

FD_PA = 200.0  # Pa, central-difference step of dz/dP


@dataclass(frozen=True)
class ChainGains:
    kp: float = 0.6
    ki: float = 5.0
    kd: float = 0.02

    def __post_init__(self):
        for k in ("kp", "ki", "kd"):
            v = getattr(self, k)
            if not (v == v and 0 <= v < 1e3):
                raise DesignError(f"chain gains: {k} = {v!r} must be in [0, 1000)")


@dataclass
class SetPoint:
    target: np.ndarray  # tool position (3,) world (m)
    pressures: np.ndarray  # feed-forward (3K,) Pa
    z: np.ndarray  # (K, 3) expected configuration
    J_pinv: np.ndarray  # (3K, 3K) Pa per (m, rad, rad)


class ChainPD:
    def __init__(self, model, p_max: float, dt_s: float, gains: ChainGains | None = None, closed: bool = True):
        self.model, self.p_max, self.dt = model, float(p_max), float(dt_s)
        self.gains = gains or ChainGains()
        self.closed = closed
        self.sp: SetPoint | None = None
        self._int = [0.0] * (3 * model.K)  # the integral of e (m s, rad s), floats
        self._prev = None

    def set_point(self, target, payload_kg: float = 0.0) -> SetPoint:
        """Feed-forward and reference configuration for a tool position (m); RangeError if the
        model cannot reach it."""
        m = self.model
        target = np.asarray(target, dtype=float)
        cfg = m.config
        reach = sum(s.floors * (d.l0_m * (1 + d.strain_max) + s.spacer_m) for s, d in zip(cfg.segments, cfg.designs))
        reach += float(np.linalg.norm(cfg.tool_offset_m))
        dist = float(np.linalg.norm(target - m.base[:3, 3]))
        if not dist <= reach:  # also NaN
            raise RangeError(f"step target ({', '.join(f'{v * 1e3:.1f}' for v in target)}) mm is not reachable: "
                             f"{dist * 1e3:.1f} mm from the base, beyond the robot's {reach * 1e3:.1f} mm")
        ik = m.ik(target, payload_kg=payload_kg, strict=False)
        if not bool(ik.reachable):
            raise RangeError(f"step target ({', '.join(f'{v * 1e3:.1f}' for v in target)}) mm is not reachable "
                             f"by the model: {ik.reason}")
        P = np.asarray(ik.pressures, dtype=float)
        if np.any(P > self.p_max):
            raise RangeError(f"step target ({', '.join(f'{v * 1e3:.1f}' for v in target)}) mm needs "
                             f"{P.max():.0f} Pa, above the {self.p_max:.0f} Pa limit")
        n = P.size
        J = np.empty((n, n))
        for j in range(n):
            h = np.zeros(n)
            h[j] = FD_PA
            lo = np.maximum(P - h, 0.0)
            hi = P + h
            J[:, j] = (m.fk(hi, payload_kg=payload_kg, saturate=True).su.reshape(-1)
                       - m.fk(lo, payload_kg=payload_kg, saturate=True).su.reshape(-1)) / (hi[j] - lo[j])
        z = m.fk(P, payload_kg=payload_kg, saturate=True).su.copy()
        return SetPoint(target, P, z, np.linalg.pinv(J, rcond=1e-6))

    def start(self, sp: SetPoint, keep_integral: bool = True) -> None:
        """Switch to a new set point; the integral carries over (the mismatch it has learnt stays)."""
        self.sp = sp
        if not keep_integral:
            self._int = [0.0] * len(self._int)

    def step(self, z_meas) -> np.ndarray:
        """Column pressures (3K,) Pa for the estimated configuration (K, 3). The element-wise
        terms on floats (the same operations as on arrays, so the same numbers), J^+ times the
        correction on an array."""
        sp = self.sp
        if not self.closed:
            return np.minimum(np.maximum(sp.pressures, 0.0), self.p_max)
        z = np.asarray(z_meas, dtype=float).reshape(-1).tolist()
        e = [r - v for r, v in zip(sp.z.reshape(-1).tolist(), z)]
        dt, prev = self.dt, self._prev
        dz = [0.0] * len(z) if prev is None else [(v - w) / dt for v, w in zip(z, prev)]
        self._prev = z
        g = self.gains
        trial = [i + x * dt for i, x in zip(self._int, e)]
        u = [g.kp * x + g.ki * t - g.kd * d for x, t, d in zip(e, trial, dz)]
        p = sp.pressures + sp.J_pinv @ np.array(u)
        out = np.minimum(np.maximum(p, 0.0), self.p_max)  # np.clip's values, without its dispatch
        if (out == p).all():
            self._int = trial
        return out
