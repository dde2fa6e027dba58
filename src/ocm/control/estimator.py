"""State estimation from the sensors a Plant reports: Hall lengths and the IMU (eq. 26).

Hall voltages -> column lengths through each sensor's calibration (:mod:`ocm.calibration.hall`)
-> configuration ``(S, ux, uy)`` of the segment (eq. 26, linear in the lengths) -> tip pose by
the constant-curvature transform. The IMU gives the tip orientation in the base frame; in a
constant-curvature segment that orientation is ``exp([w]x)`` with ``w = (-uy, ux, 0)``, so it
measures the bending vector ``u`` directly (its rotation about the tip axis, which the model
has none of, is dropped). The two measurements of ``u`` are fused with a fixed weight
``imu_weight`` (0: Hall only, 1: IMU only); ``S`` comes from the Hall sensors alone (the paper:
"the IMU and the Hall-effect sensors ... the orientation of {S} and the length of the backbone").

Everything here is scalar pure Python on floats: one estimate is a few microseconds, fit for
the control loop. The kinematics (eq. 26, scalar): :mod:`ocm.robot.segment`; frames and
conventions: :mod:`ocm.robot.kinematics`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.calibration.hall import HallCalibration
from ocm.errors import DataError, DesignError
from ocm.robot.segment import Geometry, bending_from_quaternion, lengths_to_su, su_to_quaternion, tool_position


def hall_lengths(volts: list[float], coefs, vranges) -> list[float]:
    """Column lengths (m) from Hall voltages (V, floats): each calibration's polynomial (``coefs``,
    Horner order) on floats; DataError for a voltage outside its ``vranges`` (lo, hi) V (or NaN):
    the sensor or its wiring has failed."""
    out = []
    for i, (v, coef, (lo, hi)) in enumerate(zip(volts, coefs, vranges)):
        if not lo <= v <= hi:  # also catches NaN
            raise DataError(f"Hall sensor {i + 1} reads {v!r} V, outside its calibrated range "
                            f"{lo:.3f}..{hi:.3f} V: sensor fault")
        acc = 0.0
        for c in coef:
            acc = acc * v + c
        out.append(acc)
    return out


@dataclass(frozen=True)
class Estimate:
    """One state estimate (SI): column lengths (m), configuration ``su = (S, ux, uy)`` (m, rad, rad),
    tool-point position in the world (m), tip orientation in the base frame (w, x, y, z)."""

    t: float
    seq: int
    lengths: tuple
    su: tuple
    position: tuple
    quat_base: tuple


class Estimator:
    """Hall + IMU state estimator of a one-segment robot (see the module docstring).

    ``calibrations``: one :class:`HallCalibration` per column (voltage -> column length).
    ``imu_weight`` in [0, 1]: weight of the IMU's bending vector against the Hall one's.
    """

    def __init__(self, calibrations, geometry: Geometry, imu_weight: float = 0.3):
        cals = list(calibrations)
        if len(cals) != 3 or not all(isinstance(c, HallCalibration) for c in cals):
            raise DesignError(f"estimator: need 3 HallCalibration objects (one per column), got {len(cals)}")
        if not (0.0 <= imu_weight <= 1.0):
            raise DesignError(f"estimator: imu_weight = {imu_weight!r} must be in [0, 1]")
        self.geometry = geometry
        self.imu_weight = float(imu_weight)
        self._coef = [tuple(reversed(c.coefficients)) for c in cals]  # Horner order
        margin = [0.05 * (c.v_range[1] - c.v_range[0]) for c in cals]
        self._vrange = [(c.v_range[0] - m, c.v_range[1] + m) for c, m in zip(cals, margin)]
        self._dirs = geometry.directions

    def lengths(self, hall_V) -> tuple[float, float, float]:
        """Column lengths (m) from the three Hall voltages (V, array (3,)); DataError if a voltage
        is NaN or beyond the calibrated range (plus 5 %): the sensor or its wiring has failed."""
        out = hall_lengths(hall_V.tolist(), self._coef, self._vrange)
        return out[0], out[1], out[2]

    def update(self, m) -> Estimate:
        """Estimate from one :class:`ocm.plant.Measurement` (hall_V required, quat_wxyz optional)."""
        if m.hall_V is None:
            raise DataError("measurement has no Hall voltages: the estimator needs them")
        l = self.lengths(np.asarray(m.hall_V, dtype=float))
        S, ux, uy = lengths_to_su(l, self._dirs, self.geometry.d)
        if m.quat_wxyz is not None and self.imu_weight > 0:
            q = np.asarray(m.quat_wxyz, dtype=float).reshape(-1)[:4].tolist()
            n2 = sum(x * x for x in q)
            if not 0.5 < n2 < 2.0:  # also catches NaN and inf
                raise DataError(f"IMU quaternion {q} is not a finite unit quaternion: sensor fault")
            vx, vy = bending_from_quaternion(q)
            a = self.imu_weight
            ux, uy = (1.0 - a) * ux + a * vx, (1.0 - a) * uy + a * vy
        su = (S, ux, uy)
        return Estimate(t=float(m.t), seq=int(m.seq), lengths=l, su=su,
                        position=tool_position(su, self.geometry), quat_base=su_to_quaternion(su))
