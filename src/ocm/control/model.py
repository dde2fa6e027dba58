"""The manipulator model as the controllers and the twin use it: the one module that talks to
:mod:`ocm.robot.model` (eqs. 26-36), so that a change there is a change here only.

:class:`RobotModel` wraps a one-segment :class:`ocm.robot.model.Robot` and offers, in SI units:
static equilibrium from pressures and loads (FK, eq. 35, strain limits as hard stops), pressures that hold a configuration (IK, eq. 36), the closed-form
configuration of a tool position, the load-sharing column forces (eqs. 27-31) and the OCM
force map ``F_A(eps, P)`` (eq. 23). Loads are a payload mass at the tool point and an
external force there (world frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.control.estimator import Geometry
from ocm.errors import DesignError
from ocm.robot.config import RobotConfig, load_robot


@dataclass(frozen=True)
class Equilibrium:
    """FK result (batch ``B``): column lengths B + (3,) (m), configuration B + (3,), tool position
    B + (3,) (world, m), tip orientation B + (4,) in the base frame, ``saturated`` B (an OCM at a
    strain limit)."""

    lengths: np.ndarray
    su: np.ndarray
    position: np.ndarray
    quat_base: np.ndarray
    saturated: np.ndarray


class RobotModel:
    """A one-segment manipulator model (see the module docstring).

    ``robot``: a config, a built-in name or file (default ``paper``); ``lut``: as for
    :class:`ocm.robot.model.Robot` (default: the project's LUT of the segment's design).
    """

    def __init__(self, robot: RobotConfig | str | None = None, lut=None):
        from ocm.robot.model import Robot

        self.robot = Robot(robot if isinstance(robot, RobotConfig) else load_robot(robot), lut=lut)
        if self.robot.K != 1:
            raise DesignError(f"robot {self.robot.config.name!r} has {self.robot.K} segments: the controllers "
                              f"and the twin support one segment (three pressure channels)")
        self.config = self.robot.config
        seg = self.robot.segments[0]
        self.segment = seg
        self.design = self.config.designs[0]
        self.base = np.asarray(self.robot.base, dtype=float)
        self.gravity = np.asarray(self.robot.gravity, dtype=float)
        self.p_min, self.p_max = float(self.robot.p_min), float(self.robot.p_max)

    @property
    def geometry(self) -> Geometry:
        s = self.segment
        return Geometry(d=float(s.d), gamma1=float(s.gamma1), base=tuple(map(tuple, self.base.tolist())),
                        tool_offset=tuple(float(v) for v in self.robot.tool_offset))

    @property
    def down(self) -> np.ndarray:
        """Unit vector of gravity in the world frame."""
        return self.gravity / np.linalg.norm(self.gravity)

    @property
    def lut(self):
        return self.robot.maps[0].lut

    # ------------------------------------------------------------------ FK (eq. 35)
    def equilibrium(self, pressures, payload_kg=0.0, f_ext=None) -> Equilibrium:
        """Static equilibrium at pressures (..., 3) Pa, payload (kg) and tool force (..., 3) N."""
        P = np.clip(np.asarray(pressures, dtype=float), self.p_min, self.p_max)
        fk = self.robot.fk(P, payload_kg, f_ext, saturate=True)
        return Equilibrium(lengths=fk.lengths[..., 0, :], su=fk.su[..., 0, :], position=fk.position,
                           quat_base=_rotate_back(self.base[:3, :3], fk.quaternion), saturated=fk.saturated)

    # ------------------------------------------------------------------ IK (eq. 36)
    def su_for_position(self, target):
        """(su (..., 3), ok (...)) of the tool point at ``target`` (..., 3), world (m), closed form."""
        su, ok = self.robot.su_for_position(np.asarray(target, dtype=float))
        return su[..., 0, :], ok

    def pressures_for(self, su, payload_kg=0.0, f_ext=None):
        """(P (..., 3) Pa, ok (...), reason (...)) holding configuration ``su`` (..., 3) under the loads."""
        su = np.asarray(su, dtype=float)
        P, _, _, ok, reason = self.robot.pressures_for(su[..., None, :], payload_kg, f_ext)
        return P, ok, reason

    # ------------------------------------------------------------------ statics (eqs. 23, 27-31)
    def column_forces(self, su, payload_kg=0.0, f_ext=None) -> np.ndarray:
        """Column forces (..., floors, 3) in N, push positive, at configuration ``su`` (..., 3)."""
        forces, _ = self.robot.column_forces(np.asarray(su, dtype=float)[..., None, :], payload_kg, f_ext)
        return forces[0]

    def ocm_force(self, strain, pressure) -> np.ndarray:
        """F_A(eps, P) (N, push positive) of one OCM of the model's design (eq. 23, from the LUT)."""
        return np.asarray(self.lut.force(strain, pressure, clamp=True).value, dtype=float)

    def ocm_strain(self, lengths) -> np.ndarray:
        """Mean OCM strain (..., 3) of each column from column lengths (..., 3) (m)."""
        s = self.segment
        return (np.asarray(lengths, dtype=float) / s.floors - s.spacer) / s.l0 - 1.0


def _rotate_back(R, q_world) -> np.ndarray:
    """Quaternions (..., 4) of ``R^T R_world``: a world orientation expressed in the base frame."""
    from ocm.robot.kinematics import quaternion_multiply, rotation_to_quaternion

    qb = rotation_to_quaternion(R)
    conj = qb * np.array([1.0, -1.0, -1.0, -1.0])
    q = quaternion_multiply(conj, q_world)
    return np.where(q[..., :1] < 0, -q, q)
