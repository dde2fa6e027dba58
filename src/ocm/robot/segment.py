"""A one-segment robot as the control loop and the digital twin use it (SI units).

Scalar kinematics on plain floats (eq. 26; a few microseconds per call, fit for the control
loop): column lengths -> configuration ``(S, ux, uy)``, the tip orientation, the tool-point
position, and the bending vector of a measured orientation. Frames and conventions:
:mod:`ocm.robot.kinematics`, whose bending functions they use.

:class:`RobotModel` wraps a one-segment :class:`ocm.robot.model.Robot` (the one class that talks
to :mod:`ocm.robot.model`, eqs. 26-36, for the controllers and the twin) and offers, in SI
units: static equilibrium from pressures and loads (FK, eq. 35, strain limits as hard stops),
pressures that hold a configuration (IK, eq. 36), the closed-form configuration of a tool
position, the load-sharing column forces (eqs. 27-31) and the OCM force map ``F_A(eps, P)``
(eq. 23). Loads are a payload mass at the tool point and an external force there (world frame).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ocm.errors import DesignError
from ocm.robot.config import RobotConfig, load_robot
from ocm.robot.kinematics import arc_position, arc_rotation, bending_f12


@dataclass(frozen=True)
class Geometry:
    """What the scalar kinematics and the estimator need of a one-segment robot (SI): column radius ``d`` (m), angle of
    column 1 ``gamma1`` (rad), world pose of the base ``base`` (4, 4), tool point in the tip frame
    ``tool_offset`` (3,) (m)."""

    d: float
    gamma1: float
    base: tuple
    tool_offset: tuple

    @property
    def directions(self) -> tuple[tuple[float, float], ...]:
        """(cos gamma_i, sin gamma_i) of the three columns."""
        return tuple((math.cos(self.gamma1 + i * 2 * math.pi / 3), math.sin(self.gamma1 + i * 2 * math.pi / 3))
                     for i in range(3))


def lengths_to_su(l, dirs, d) -> tuple[float, float, float]:
    """(S, ux, uy) from three column lengths (m) (eq. 26): S the mean, u = -(2/(3d)) sum l_i e_i."""
    l1, l2, l3 = l
    (c1, s1), (c2, s2), (c3, s3) = dirs
    k = -2.0 / (3.0 * d)
    # on the differences to l1: exact for equal lengths (the directions sum to zero)
    a, b = l2 - l1, l3 - l1
    return l1 + (a + b) / 3.0, k * (a * c2 + b * c3), k * (a * s2 + b * s3)


def bending_from_quaternion(q) -> tuple[float, float]:
    """Bending vector (ux, uy) (rad) of a constant-curvature tip orientation ``q`` (w, x, y, z)
    in the segment base frame: the rotation vector ``w = (-uy, ux, w_z)``; ``w_z`` is dropped."""
    w, x, y, z = q
    n = math.sqrt(x * x + y * y + z * z)
    if w < 0:
        w, x, y, n = -w, -x, -y, n
    k = 2.0 * math.atan2(n, w) / n if n > 1e-12 else 2.0
    return k * y, -k * x


def quaternion_product(a, b) -> tuple[float, float, float, float]:
    """Hamilton product ``a b`` of quaternions (w, x, y, z) on floats: the scalar form, for the
    control loop and the twin, of :func:`ocm.robot.kinematics.quaternion_multiply` (tested equal)."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def su_to_quaternion(su) -> tuple[float, float, float, float]:
    """Tip orientation (w, x, y, z) in the segment base frame of configuration (S, ux, uy)."""
    _, ux, uy = su
    theta = math.hypot(ux, uy)
    half = 0.5 * theta
    s = math.sin(half) / theta if theta > 1e-12 else 0.5
    return math.cos(half), -uy * s, ux * s, 0.0


def tool_position(su, geometry: Geometry) -> tuple[float, float, float]:
    """Tool point in the world (m) for configuration (S, ux, uy) (constant-curvature transform,
    :func:`ocm.robot.kinematics.segment_transform`, then the base pose)."""
    S, ux, uy = su
    t = ux * ux + uy * uy
    f1, f2 = bending_f12(t)
    r = arc_rotation(ux, uy, t, f1, f2)
    p = arc_position(S, ux, uy, f1, f2)
    ox, oy, oz = geometry.tool_offset
    # tip-frame rotation applied to the tool offset, plus the tip position
    px = r[0] * ox + r[1] * oy + r[2] * oz + p[0]
    py = r[3] * ox + r[4] * oy + r[5] * oz + p[1]
    pz = r[6] * ox + r[7] * oy + r[8] * oz + p[2]
    B = geometry.base
    return tuple(B[i][0] * px + B[i][1] * py + B[i][2] * pz + B[i][3] for i in range(3))


class PressureClipWarning(UserWarning):
    """:meth:`RobotModel.equilibrium` was given pressures beyond the robot's limits and clipped them."""


@dataclass(frozen=True)
class Equilibrium:
    """FK result (batch ``B``): column lengths B + (3,) (m), configuration B + (3,), tool position
    B + (3,) (world, m), tip orientation B + (4,) in the base frame, ``saturated`` B (an OCM at a
    strain limit), ``clipped`` B (a pressure was outside the robot's limits and the equilibrium is
    that of the pressures clipped to them, :meth:`RobotModel.equilibrium`)."""

    lengths: np.ndarray
    su: np.ndarray
    position: np.ndarray
    quat_base: np.ndarray
    saturated: np.ndarray
    clipped: np.ndarray


class RobotModel:
    """A one-segment manipulator model (see the module docstring).

    ``robot``: a config, a built-in name or file (default ``paper``); ``lut``: as for
    :class:`ocm.robot.model.Robot`; None is the project's cached LUT of the segment's design
    (``ocm.lut.default_lut``, the twin's and the controllers' documented default).
    """

    def __init__(self, robot: RobotConfig | str | None = None, lut=None):
        from ocm.robot.model import Robot

        if lut is None:
            from ocm.lut import default_lut as lut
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
        return self.robot.luts[0]

    # ------------------------------------------------------------------ FK (eq. 35)
    def equilibrium(self, pressures, payload_kg=0.0, f_ext=None, clip_tol_Pa: float = 1e-6) -> Equilibrium:
        """Static equilibrium at pressures (..., 3) Pa, payload (kg) and tool force (..., 3) N.

        Pressures outside the robot's limits ``p_min..p_max`` are clipped to them, never silently:
        ``clipped`` marks the rows where a pressure was beyond a limit by more than ``clip_tol_Pa``
        and a :class:`PressureClipWarning` names how many rows, the worst pressure and the limits."""
        P_in = np.asarray(pressures, dtype=float)
        P = np.clip(P_in, self.p_min, self.p_max)
        clipped = np.any(np.abs(P_in - P) > clip_tol_Pa, axis=-1)
        if clipped.any():
            worst = P_in[np.unravel_index(np.argmax(np.abs(P_in - P)), P_in.shape)]
            warnings.warn(f"{int(clipped.sum())} of {clipped.size} pressure rows outside the robot's limits "
                          f"{self.p_min:g}..{self.p_max:g} Pa (worst {worst:g} Pa): the equilibrium is that of "
                          f"the pressures clipped to the limits (Equilibrium.clipped)", PressureClipWarning,
                          stacklevel=2)
        fk = self.robot.fk(P, payload_kg, f_ext, saturate=True)
        return Equilibrium(lengths=fk.lengths[..., 0, :], su=fk.su[..., 0, :], position=fk.position,
                           quat_base=_rotate_back(self.base[:3, :3], fk.quaternion), saturated=fk.saturated,
                           clipped=clipped)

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
        su = np.asarray(su, dtype=float)[..., None, :]
        return self.robot.column_forces(su, self.robot._payload(payload_kg), f_ext)[0]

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
