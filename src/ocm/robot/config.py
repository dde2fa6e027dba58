"""Robot description: segments of three OCM columns around a passive backbone (paper Fig. 4, Table 1).

A robot is a chain of segments, base to tip. Segment k has three actuator columns at radius
``d_m`` around its axis, column 1 at angle ``gamma1_rad`` from the segment base frame's +x axis
and columns 2, 3 at +120 and +240 degrees (the conventions of :mod:`ocm.robot.kinematics`). Each
column is a stack of ``floors`` OCMs of one design, separated by plates; the backbone (optional,
on by default) is one more OCM of the same design per floor on the axis, never pressurised.
``spacer_m`` is the rigid (unstrained) length per floor that caps and plate add to every
column, so a floor's column length is ``l0 (1 + eps) + spacer``.

Keys are SI with the unit in the name. A TOML file holds a ``[robot]`` table with an array of
``[[robot.segments]]`` tables, e.g.::

    [robot]
    name = "my_robot"
    payload_kg = 0.0
    tool_mass_kg = 0.05
    tool_offset_m = [0.0, 0.0, 0.03]        # tool point in the tip frame
    base_position_m = [0.0, 0.0, 0.0]       # base frame origin in the world
    base_rpy_rad = [3.141592653589793, 0.0, 0.0]   # R = Rz(yaw) Ry(pitch) Rx(roll): hanging down
    gravity_m_per_s2 = [0.0, 0.0, -9.81]    # in the world frame
    pressure_min_Pa = 0.0
    pressure_max_Pa = 40000.0

    [[robot.segments]]
    d_m = 0.06
    floors = 3
    design = "paper"        # a built-in design name or a design TOML path
    plate_mass_kg = 0.0273
    spacer_m = 0.0
    backbone = true
    gamma1_rad = 0.0

``d_m`` and ``floors`` are required (no defaults: a missing dimension is an error).
"""

from __future__ import annotations

import math
from functools import cached_property
from pathlib import Path

import numpy as np
import pydantic

from ocm.config import Frozen, build, builtin_or_path, read_toml
from ocm.design import PAPER_FIT_FILE, Design, load_design
from ocm.errors import DesignError

Vec3 = tuple[float, float, float]


class SegmentConfig(Frozen):
    """One segment: three columns of ``floors`` OCMs at radius ``d_m``, plus the backbone."""

    d_m: float = pydantic.Field(gt=0, le=10.0, description="column radius d from the axis (m)")
    floors: int = pydantic.Field(ge=1, le=100, description="OCMs stacked in each column")
    design: str = pydantic.Field(default="paper", description="built-in design name or design TOML path")
    plate_mass_kg: float = pydantic.Field(default=0.0, ge=0, le=1e3, description="mass of one plate (kg)")
    spacer_m: float = pydantic.Field(default=0.0, ge=0, le=10.0,
                                     description="rigid length per floor added to each column (m)")
    backbone: bool = pydantic.Field(default=True, description="passive backbone OCM on the axis")
    gamma1_rad: float = pydantic.Field(default=0.0, description="angle of column 1 from base +x (rad)")


class RobotConfig(Frozen):
    """A robot: segments base to tip, tool and payload, base pose, gravity, regulator range."""

    name: str = "custom"
    segments: list[SegmentConfig] = pydantic.Field(min_length=1, max_length=20)
    payload_kg: float = pydantic.Field(default=0.0, ge=0, le=1e3, description="payload at the tool point (kg)")
    tool_mass_kg: float = pydantic.Field(default=0.0, ge=0, le=1e3, description="tool mass at the tool point (kg)")
    tool_offset_m: Vec3 = pydantic.Field(default=(0.0, 0.0, 0.0), description="tool point in the tip frame (m)")
    base_position_m: Vec3 = pydantic.Field(default=(0.0, 0.0, 0.0), description="base origin in the world (m)")
    base_rpy_rad: Vec3 = pydantic.Field(default=(0.0, 0.0, 0.0),
                                        description="base orientation, R = Rz(yaw) Ry(pitch) Rx(roll) (rad)")
    gravity_m_per_s2: Vec3 = pydantic.Field(default=(0.0, 0.0, -9.81), description="gravity in the world (m/s^2)")
    pressure_min_Pa: float = pydantic.Field(default=0.0, ge=-101_325.0, description="regulator minimum (Pa gauge)")
    pressure_max_Pa: float = pydantic.Field(default=40_000.0, le=1e6, description="regulator maximum (Pa gauge)")

    @pydantic.model_validator(mode="after")
    def _range(self) -> "RobotConfig":
        if not self.pressure_min_Pa < self.pressure_max_Pa:
            raise ValueError(f"pressure_min_Pa = {self.pressure_min_Pa} must be below "
                             f"pressure_max_Pa = {self.pressure_max_Pa}")
        return self

    # --- derived ----------------------------------------------------------------------
    @cached_property
    def designs(self) -> tuple[Design, ...]:
        """The OCM design of each segment (resolved built-in name or TOML file)."""
        return tuple(load_design(s.design) for s in self.segments)

    @cached_property
    def base_transform(self) -> np.ndarray:
        """4x4 pose of the robot base frame in the world."""
        return pose_from_rpy(self.base_position_m, self.base_rpy_rad)

    @property
    def n_segments(self) -> int:
        return len(self.segments)

    def segment_mass(self, k: int) -> float:
        """Moving mass of segment k (kg): its OCMs (columns and backbone) and its plates."""
        s = self.segments[k]
        return s.floors * ((3 + s.backbone) * self.designs[k].mass_kg + s.plate_mass_kg)

    @property
    def mass_kg(self) -> float:
        """Moving mass of all segments (kg), without tool and payload."""
        return sum(self.segment_mass(k) for k in range(self.n_segments))

    def replace(self, **changes) -> "RobotConfig":
        """A validated copy with some top-level keys changed."""
        data = self.model_dump()
        data.update(changes)
        return make_robot(data)


def pose_from_rpy(position, rpy) -> np.ndarray:
    """4x4 pose with rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` for ``rpy = (roll, pitch, yaw)`` (rad)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = [float(v) for v in position]
    return T


def make_robot(data: dict) -> RobotConfig:
    """Validate a mapping of robot keys into a :class:`RobotConfig` (DesignError if bad)."""
    robot = build(RobotConfig, data, "robot")
    for k, seg in enumerate(robot.segments):
        try:
            robot.designs[k]
        except DesignError as exc:
            raise DesignError(f"robot: segments.{k}.design = {seg.design!r}: {exc}") from None
    return robot


_PAPER_OCM = 0.013  # kg, Table 1
_PAPER_FLOORS = 3
#: plate mass so that 12 OCMs (3 columns + backbone, 3 floors) and 3 plates weigh 238 g (Table 1)
_PAPER_PLATE = (0.238 - _PAPER_FLOORS * 4 * _PAPER_OCM) / _PAPER_FLOORS
_HANGING = (math.pi, 0.0, 0.0)  # base frame z axis points down the world's -z

BUILTIN_DATA: dict[str, dict] = {
    # Table 1 / Fig. 4: one segment, d = 60 mm, three floors, 238 g, hanging from the ceiling
    # (the paper's trajectories lie on z = -100 mm below the base). spacer: s_c = 210 mm at rest
    # = 3 x (l0 = 40 mm + 30 mm of caps and plate per floor).
    "paper": dict(
        name="paper",
        segments=[dict(d_m=0.060, floors=_PAPER_FLOORS, design="paper", plate_mass_kg=_PAPER_PLATE,
                       spacer_m=0.030, backbone=True, gamma1_rad=0.0)],
        base_rpy_rad=_HANGING,
    ),
    # Fig. 8B: two such segments in series with a gripper at the tip, hanging; the upper
    # segment's columns are turned by 60 degrees against the lower one's.
    "two_segment_gripper": dict(
        name="two_segment_gripper",
        segments=[dict(d_m=0.060, floors=_PAPER_FLOORS, design="paper", plate_mass_kg=_PAPER_PLATE,
                       spacer_m=0.030, backbone=True, gamma1_rad=0.0),
                  dict(d_m=0.060, floors=_PAPER_FLOORS, design="paper", plate_mass_kg=_PAPER_PLATE,
                       spacer_m=0.030, backbone=True, gamma1_rad=math.pi / 3)],
        tool_mass_kg=0.060,
        tool_offset_m=(0.0, 0.0, 0.040),
        base_rpy_rad=_HANGING,
    ),
}

BUILTIN = {name: make_robot(data) for name, data in BUILTIN_DATA.items()}
# `paper` with the calibrated OCMs and spacer (``ocm fit robot paper``; design.PAPER_FIT_FILE)
BUILTIN["paper_fit"] = make_robot(read_toml(PAPER_FIT_FILE, "robot"))
# `two_segment_gripper` on the calibrated OCMs: two `paper_fit` segments (its design, plates and
# spacer), the upper one's columns turned by 60 degrees, the same gripper (docs/model.md, "Gripper")
_FIT_SEGMENT = BUILTIN["paper_fit"].segments[0].model_dump()
BUILTIN["two_segment_gripper_fit"] = make_robot(dict(
    BUILTIN_DATA["two_segment_gripper"], name="two_segment_gripper_fit",
    segments=[_FIT_SEGMENT, dict(_FIT_SEGMENT, gamma1_rad=math.pi / 3)]))


def load_robot(source: str | Path | None = None) -> RobotConfig:
    """A built-in robot by name (default ``paper``) or a TOML file with a ``[robot]`` table."""
    if source is None:
        return BUILTIN["paper"]
    path = builtin_or_path(source, BUILTIN, "robot")
    if isinstance(path, RobotConfig):
        return path
    data = read_toml(path, "robot")
    # a relative design path is relative to the robot file
    for seg in data.get("segments", []) if isinstance(data.get("segments"), list) else []:
        if isinstance(seg, dict) and isinstance(seg.get("design"), str) and seg["design"].endswith(".toml"):
            p = Path(seg["design"])
            if not p.is_absolute():
                seg["design"] = str(path.parent / p)
    return make_robot(data)


def robot_to_toml(robot: RobotConfig) -> str:
    """TOML text of a robot (a ``[robot]`` table), loadable by :func:`load_robot`."""
    import tomli_w

    return tomli_w.dumps({"robot": robot.model_dump()})
