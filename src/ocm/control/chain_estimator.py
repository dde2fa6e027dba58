"""Configuration of a chain of segments from its Hall sensors and one IMU per trunk (Fig. 8C).

The two-segment robot has six Hall sensors (three columns per trunk, each calibrated
voltage -> column length) and two IMUs, each on a trunk's tip plate, reporting that plate's
orientation in the robot base frame. Per segment k (base first):

* Hall: the three column lengths -> ``(S_k, ux_k, uy_k)`` (eq. 26, the one-segment estimator's
  :func:`ocm.robot.segment.lengths_to_su`; columns at the segment's own ``gamma1``).
* IMU: the orientation of tip plate k relative to tip plate k-1 (the base for k = 0) is
  ``q_{k-1}^-1 q_k``; for a constant-curvature segment it measures ``u_k`` directly
  (:func:`ocm.robot.segment.bending_from_quaternion`; each segment's base frame is the previous
  tip frame, as in :func:`ocm.robot.kinematics.chain_transform`).
* Fused with a fixed weight ``imu_weight`` as in :class:`ocm.control.estimator.Estimator`; S
  from the Hall sensors alone.

Using both IMUs for the second trunk means the noise of IMU 1 enters ``u_2`` too (the relative
rotation), which is the honest use of two absolute sensors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocm.calibration.hall import HallCalibration
from ocm.control.estimator import hall_lengths
from ocm.errors import DataError, DesignError
from ocm.robot.segment import bending_from_quaternion, lengths_to_su, quaternion_product


@dataclass(frozen=True)
class ChainEstimate:
    """One estimate (SI): column lengths (K, 3) (m) and configurations ``su`` (K, 3) = (S, ux, uy)."""

    t: float
    seq: int
    lengths: np.ndarray
    su: np.ndarray


def _unit(q, i):
    """Quaternion ``q`` (4 floats) normalised; DataError unless its norm is near 1."""
    w, x, y, z = q
    n2 = w * w + x * x + y * y + z * z
    if not 0.5 < n2 < 2.0:  # also NaN, inf
        raise DataError(f"IMU {i + 1} quaternion {list(q)} is not a finite unit quaternion: sensor fault")
    n = math.sqrt(n2)
    return w / n, x / n, y / n, z / n


class ChainEstimator:
    """Hall + IMU estimator of a K-segment robot: ``calibrations`` 3K :class:`HallCalibration`
    (base segment's columns first), ``segments`` the robot's :class:`SegmentConfig` list."""

    def __init__(self, calibrations, segments, imu_weight: float = 0.3):
        cals = list(calibrations)
        K = len(segments)
        if len(cals) != 3 * K or not all(isinstance(c, HallCalibration) for c in cals):
            raise DesignError(f"chain estimator: need {3 * K} HallCalibration objects (3 per segment), got {len(cals)}")
        if not (0.0 <= imu_weight <= 1.0):
            raise DesignError(f"chain estimator: imu_weight = {imu_weight!r} must be in [0, 1]")
        self.K, self.cals, self.imu_weight = K, cals, float(imu_weight)
        self._coef = [tuple(reversed([float(v) for v in c.coefficients])) for c in cals]  # Horner order
        self._vrange = [(c.v_range[0] - 0.05 * (c.v_range[1] - c.v_range[0]),
                         c.v_range[1] + 0.05 * (c.v_range[1] - c.v_range[0])) for c in cals]
        self.d = [s.d_m for s in segments]
        self.dirs = [tuple((math.cos(s.gamma1_rad + i * 2 * math.pi / 3), math.sin(s.gamma1_rad + i * 2 * math.pi / 3))
                           for i in range(3)) for s in segments]

    def lengths(self, hall_V) -> list[tuple[float, float, float]]:
        """Column lengths per segment (m) from 3K voltages (the calibrations' polynomials, Horner
        on floats); DataError for a voltage outside a calibration's range plus 5 % (or NaN)."""
        v = np.asarray(hall_V, dtype=float).reshape(-1).tolist()
        if len(v) != 3 * self.K:
            raise DataError(f"{len(v)} Hall voltages for {3 * self.K} columns")
        out = hall_lengths(v, self._coef, self._vrange)
        return [tuple(out[3 * k:3 * k + 3]) for k in range(self.K)]

    def update(self, t: float, seq: int, hall_V, quats=None) -> ChainEstimate:
        """Estimate from 3K Hall voltages and, optionally, K IMU quaternions (K, 4) (w, x, y, z),
        each a tip plate's orientation in the base frame."""
        L = self.lengths(hall_V)
        su = [list(lengths_to_su(L[k], self.dirs[k], self.d[k])) for k in range(self.K)]
        if quats is not None and self.imu_weight > 0:
            Q = np.asarray(quats, dtype=float).reshape(-1, 4).tolist()
            if len(Q) != self.K:
                raise DataError(f"{len(Q)} IMU quaternions for {self.K} trunks")
            prev = (1.0, 0.0, 0.0, 0.0)
            a = self.imu_weight
            for k in range(self.K):
                q = _unit(Q[k], k)
                vx, vy = bending_from_quaternion(quaternion_product((prev[0], -prev[1], -prev[2], -prev[3]), q))
                su[k][1] = (1.0 - a) * su[k][1] + a * vx
                su[k][2] = (1.0 - a) * su[k][2] + a * vy
                prev = q
        return ChainEstimate(t=float(t), seq=int(seq), lengths=np.array(L), su=np.array(su))
