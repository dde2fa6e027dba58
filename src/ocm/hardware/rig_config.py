"""The rig configuration file (``examples/rig.toml`` documents every key), validated.

:class:`RigConfig`: the board's and IMUs' ports, baud rates and channel counts, which board
connector drives which plant channel, the regulators' scaling, one Hall calibration per
column, the pressure limits and the safety timeouts. Every number is strict: a bool or a
string where a number belongs is refused (:class:`ocm.config.Frozen`). :func:`load_rig`
reads one; :func:`command_rate_limit_Hz` is the control rate the serial link carries.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import pydantic
from pydantic import Field, field_validator, model_validator
from pydantic_core import PydanticCustomError

from ocm.calibration.hall import HallCalibration
from ocm.config import Frozen, build, read_toml
from ocm.errors import DataError
from ocm.hardware.ebimu import EBIMU_BAUD, MODE_FIELDS
from ocm.hardware.protocol import (
    BOARD_SILENCE_S,
    COMMAND_MV_MAX,
    HOST_KEEPALIVE_S,
    MAX_CHANNELS,
    REPLY_TIMEOUT_S,
    SEQ_MAX,
    WATCHDOG_S,
    encode_ack,
    encode_sensor_sample,
    encode_set_pressures,
)
from ocm.hardware.regulator import RegulatorConfig
from ocm.plant import PressureLimits

#: Share of the link a board's SENS stream may use (docs/protocol.md §1).
LINK_BUDGET = 0.7


def _fail(message: str) -> PydanticCustomError:
    return PydanticCustomError("rig", message)


def sens_line_bytes(n_pressure: int, n_hall: int) -> int:
    """Bytes of a long SENS line (board time ~11.6 days) including its ``\\n``."""
    return len(encode_sensor_sample(999_999.999999, 65535, [5.0] * n_hall, [5.0] * n_pressure))


class BoardConfig(Frozen):
    """``[board]``: the OCM/1 board (docs/protocol.md)."""

    port: str = Field(min_length=1)
    baud: int = Field(115200, gt=0)
    n_pressure: int = Field(3, ge=1, le=MAX_CHANNELS)
    n_hall: int = Field(3, ge=1, le=MAX_CHANNELS)
    sample_rate_Hz: float = Field(100.0, ge=10.0, le=1000.0)
    handshake_timeout_s: float = Field(3.0, gt=0.0, le=60.0)

    @model_validator(mode="after")
    def _link_budget(self) -> BoardConfig:
        need = sens_line_bytes(self.n_pressure, self.n_hall) * 10 * self.sample_rate_Hz / LINK_BUDGET
        if need > self.baud:
            raise _fail(
                f"sample_rate_Hz = {self.sample_rate_Hz:g} with {self.n_pressure} + {self.n_hall} "
                f"channels needs baud >= {math.ceil(need)} (SENS may use {LINK_BUDGET:.0%} of the link), "
                f"but baud = {self.baud}"
            )
        return self


class ImuConfig(Frozen):
    """``[[imu]]``: one EBIMU per segment tip plate, in segment order.

    ``world_in_base_wxyz`` turns the IMU's world frame (gravity / magnetic north) into
    the robot base frame; ``mount_wxyz`` is the sensor's orientation in its tip plate.
    The reported orientation is ``world_in_base * q_imu * conj(mount)``.
    """

    port: str = Field(min_length=1)
    baud: int = Field(EBIMU_BAUD, gt=0)
    mode: Literal["euler", "quaternion"] = "quaternion"
    n_fields: int | None = Field(None, ge=3, le=64)
    configure: bool = True
    startup_timeout_s: float = Field(2.0, gt=0.0, le=60.0)
    world_in_base_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mount_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @model_validator(mode="after")
    def _fields(self) -> ImuConfig:
        if self.n_fields is not None and self.n_fields < MODE_FIELDS[self.mode]:
            raise _fail(f"n_fields = {self.n_fields} is fewer than the {MODE_FIELDS[self.mode]} orientation fields "
                        f"of mode {self.mode!r}")
        for name in ("world_in_base_wxyz", "mount_wxyz"):
            q = getattr(self, name)
            if not all(math.isfinite(c) for c in q) or abs(math.hypot(*q) - 1.0) > 1e-3:
                raise _fail(f"{name} = {q}: must be a unit quaternion (w, x, y, z)")
        return self


class ChannelMap(Frozen):
    """``[channels]``: board connector (1-based) of each plant channel, in plant order.

    ``pressure[i]`` is the regulator connector driving plant channel ``i``;
    ``hall[j]`` the Hall input of actuator column ``j``. Default: 1..n in order.
    Board regulators not listed are held at 0 V.
    """

    pressure: list[int] | None = None
    hall: list[int] | None = None


class LimitsConfig(Frozen):
    """``[limits]``: the safety limits of the commanded gauge pressure (Pa, Pa/s)."""

    min_Pa: float = Field(0.0, ge=0.0)
    max_Pa: float = Field(40e3, gt=0.0)
    rate_Pa_per_s: float = Field(200e3, gt=0.0)


class SafetyConfig(Frozen):
    """``[safety]``: host-side watchdog and link supervision (docs/hardware.md)."""

    sensor_timeout_s: float = Field(BOARD_SILENCE_S, gt=0.0, le=5.0)
    imu_timeout_s: float = Field(0.25, gt=0.0, le=5.0)
    ack_timeout_s: float = Field(REPLY_TIMEOUT_S, gt=0.0, le=1.0)
    max_missed_acks: int = Field(3, ge=1, le=100)
    keepalive_s: float = Field(HOST_KEEPALIVE_S, gt=0.0, lt=WATCHDOG_S)
    max_reject_fraction: float = Field(0.1, gt=0.0, le=1.0)
    reject_window_s: float = Field(1.0, gt=0.0, le=60.0)
    supervisor_period_s: float = Field(0.005, gt=0.0, le=0.05)
    write_timeout_s: float = Field(0.1, gt=0.0, le=5.0)


class RigConfig(Frozen):
    """A whole rig configuration file (see ``examples/rig.toml``)."""

    name: str = "rig"
    board: BoardConfig
    imu: list[ImuConfig] = []
    regulator: RegulatorConfig = RegulatorConfig()
    channels: ChannelMap = Field(default_factory=ChannelMap, validate_default=True)
    limits: LimitsConfig = Field(default_factory=LimitsConfig, validate_default=True)
    safety: SafetyConfig = SafetyConfig()
    hall: list[dict[str, Any]] = Field(default_factory=list, validate_default=True)

    @field_validator("channels")
    @classmethod
    def _channels(cls, v: ChannelMap, info: pydantic.ValidationInfo) -> ChannelMap:
        board = info.data.get("board")
        if board is None:
            return v
        pressure = v.pressure if v.pressure is not None else list(range(1, board.n_pressure + 1))
        hall = v.hall if v.hall is not None else list(range(1, board.n_hall + 1))
        for key, conns, n in (("pressure", pressure, board.n_pressure), ("hall", hall, board.n_hall)):
            if not conns:
                raise _fail(f"{key} = []: at least one channel is needed")
            if any(not 1 <= c <= n for c in conns):
                raise _fail(f"{key} = {conns}: connectors must be in 1..{n} (board.n_{key})")
            if len(set(conns)) != len(conns):
                raise _fail(f"{key} = {conns}: a connector appears twice")
        return ChannelMap(pressure=pressure, hall=hall)

    @field_validator("limits")
    @classmethod
    def _limits(cls, v: LimitsConfig, info: pydantic.ValidationInfo) -> LimitsConfig:
        reg = info.data.get("regulator")
        if reg is None:
            return v
        if v.max_Pa > reg.p_max_Pa:
            raise _fail(
                f"max_Pa = {v.max_Pa:g} Pa is above the regulator range 0..{reg.p_max_Pa:g} Pa "
                f"(regulator.p_max_Pa); the regulator cannot be commanded above its range"
            )
        if not v.min_Pa < v.max_Pa:
            raise _fail(f"min_Pa = {v.min_Pa:g} must be below max_Pa = {v.max_Pa:g}")
        return v

    @field_validator("hall")
    @classmethod
    def _hall(cls, v: list[dict[str, Any]], info: pydantic.ValidationInfo) -> list[dict[str, Any]]:
        for i, d in enumerate(v):
            try:
                HallCalibration.from_dict(d)
            except DataError as exc:
                raise _fail(f"[{i + 1}]: {exc}") from None
        channels = info.data.get("channels")  # its hall list is None if [board] failed (reported there)
        if v and channels is not None and channels.hall is not None and len(v) != len(channels.hall):
            raise _fail(f"{len(v)} calibrations for {len(channels.hall)} Hall channels (channels.hall): "
                        "give one per channel or none")
        return v

    @model_validator(mode="after")
    def _timing(self) -> RigConfig:
        period = 1.0 / self.board.sample_rate_Hz
        if self.safety.sensor_timeout_s < 3 * period:
            raise _fail(
                f"safety.sensor_timeout_s = {self.safety.sensor_timeout_s:g} s is shorter than 3 sample "
                f"periods ({3 * period:g} s at board.sample_rate_Hz = {self.board.sample_rate_Hz:g})"
            )
        return self

    # ------------------------------------------------------------------ derived

    @property
    def n_channels(self) -> int:
        return len(self.channels.pressure)

    def pressure_limits(self) -> PressureLimits:
        lim = self.limits
        return PressureLimits(lim.min_Pa, lim.max_Pa, lim.rate_Pa_per_s, self.regulator.p_max_Pa)

    def hall_calibrations(self) -> tuple[HallCalibration, ...] | None:
        """One calibration per Hall channel (plant order), or None if the file has none."""
        return tuple(HallCalibration.from_dict(d) for d in self.hall) or None


def load_rig(source: str | Path | dict[str, Any]) -> RigConfig:
    """A validated :class:`RigConfig` from a TOML file or a dict; DesignError lines name
    each bad key, its value and the rule."""
    if isinstance(source, dict):
        return build(RigConfig, source, "rig config")
    return build(RigConfig, read_toml(source), f"rig config {source}")


def set_line_bytes(n_pressure: int) -> int:
    """Bytes of the longest SET line (seq 65535, every channel at 10.000 V) with its ``\\n``."""
    return len(encode_set_pressures(SEQ_MAX, [COMMAND_MV_MAX / 1000] * n_pressure))


def command_rate_limit_Hz(board: BoardConfig) -> float:
    """The highest control rate (Hz, one SET per tick) the serial link carries.

    10 bits per byte (8N1). Host -> board: one SET per tick within :data:`LINK_BUDGET` of
    ``baud``. Board -> host: one ACK per SET beside the SENS stream (``sample_rate_Hz``),
    together within the same budget. The lower of the two.
    """
    budget = LINK_BUDGET * board.baud / 10.0  # bytes/s per direction
    ack = len(encode_ack(SEQ_MAX))
    down = budget / set_line_bytes(board.n_pressure)
    up = (budget - sens_line_bytes(board.n_pressure, board.n_hall) * board.sample_rate_Hz) / ack
    return max(0.0, min(down, up))
