"""Electro-pneumatic regulator scaling (ITV2030 class), the one source of volts <-> Pa.

A regulator takes a command voltage ``0..v_max`` and holds the gauge set-point
``0..p_max`` (linear); its monitor output reads ``v_lo..v_hi`` for ``0..p_max`` (linear).
docs/protocol.md section 10 gives the numbers. Two pairs of maps, each pair exact
inverses of each other on the range:

* host side, strict (a value outside the range raises :class:`RangeError`, never clipped):
  :func:`pressure_to_command_V` (set-point -> command) and :func:`monitor_V_to_pressure`
  (monitor -> pressure);
* device side (what an emulated regulator does; it saturates, so these clip):
  :func:`command_V_to_pressure` (command -> set-point) and :func:`pressure_to_monitor_V`
  (pressure -> monitor).

:class:`RegulatorConfig` is the ``[regulator]`` table of a rig file and carries the
scaling parameters to every user (the rig driver, the emulator's device models);
:data:`ITV2030` is the default unit.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from ocm.config import Frozen
from ocm.errors import DesignError, RangeError
from ocm.hardware.protocol import COMMAND_MV_MAX

__all__ = [
    "pressure_to_command_V",
    "command_V_to_pressure",
    "monitor_V_to_pressure",
    "monitor_V_to_pressure_float",
    "pressure_to_monitor_V",
    "RegulatorConfig",
    "ITV2030",
]


def _check_positive(**values: float) -> None:
    """Scaling parameters must be finite and > 0, else DesignError."""
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise DesignError(f"{name} = {value!r}: must be a finite number > 0")


def pressure_to_command_V(
    p_Pa: float | np.ndarray, p_max_Pa: float = 0.5e6, v_max: float = 10.0
) -> float | np.ndarray:
    """Regulator command voltage (V) for a gauge set-point (Pa): ``p / p_max * v_max``.

    Raises RangeError if any set-point is outside 0..p_max_Pa or not finite.
    Inverse: :func:`command_V_to_pressure`.
    """
    _check_positive(p_max_Pa=p_max_Pa, v_max=v_max)
    p = np.asarray(p_Pa, dtype=float)
    if not np.all(np.isfinite(p) & (p >= 0.0) & (p <= p_max_Pa)):
        raise RangeError(f"pressure set-point {p_Pa!r} Pa: must be in 0..{p_max_Pa:g} Pa")
    return (p / p_max_Pa * v_max)[()]


def command_V_to_pressure(
    v: float | np.ndarray, p_max_Pa: float = 0.5e6, v_max: float = 10.0
) -> float | np.ndarray:
    """The set-point (Pa) a regulator holds for a command voltage (V): ``v / v_max * p_max``,
    the command clipped to 0..v_max first (the regulator saturates). Device side: the
    inverse of :func:`pressure_to_command_V`."""
    _check_positive(p_max_Pa=p_max_Pa, v_max=v_max)
    return (np.clip(np.asarray(v, dtype=float), 0.0, v_max) / v_max * p_max_Pa)[()]


def _monitor_map(v_in_range, p_max_Pa: float, v_lo: float, v_hi: float):
    """``(v - v_lo) / (v_hi - v_lo) * p_max``: the monitor map itself, on a float or an array
    already inside v_lo..v_hi."""
    return (v_in_range - v_lo) / (v_hi - v_lo) * p_max_Pa


def monitor_V_to_pressure(
    v: float | np.ndarray,
    p_max_Pa: float = 0.5e6,
    v_lo: float = 1.0,
    v_hi: float = 5.0,
    tol_V: float = 0.1,
) -> float | np.ndarray:
    """Gauge pressure (Pa) from the regulator's monitor voltage (V): v_lo..v_hi -> 0..p_max_Pa.

    Readings up to ``tol_V`` outside v_lo..v_hi (offset and ADC error) are clipped to the
    end of the range; anything further out, e.g. ~0 V from a broken monitor wire, or a
    non-finite value, raises RangeError. Inverse: :func:`pressure_to_monitor_V`.
    """
    _check_positive(p_max_Pa=p_max_Pa, span_V=v_hi - v_lo)
    if not (math.isfinite(tol_V) and tol_V >= 0):
        raise DesignError(f"tol_V = {tol_V!r}: must be a finite number >= 0")
    volts = np.asarray(v, dtype=float)
    if not np.all(np.isfinite(volts) & (volts >= v_lo - tol_V) & (volts <= v_hi + tol_V)):
        raise RangeError(
            f"monitor voltage {v!r} V: must be in {v_lo:g}..{v_hi:g} V (+-{tol_V:g} V tolerance)"
        )
    return _monitor_map(np.clip(volts, v_lo, v_hi), p_max_Pa, v_lo, v_hi)[()]


def monitor_V_to_pressure_float(v: float, p_max_Pa: float, v_lo: float, v_hi: float) -> float:
    """:func:`monitor_V_to_pressure` of one reading the caller has already range-checked,
    on a plain float (no numpy: cheap enough for a reader thread at 1 kHz)."""
    return _monitor_map(min(max(v, v_lo), v_hi), p_max_Pa, v_lo, v_hi)


def pressure_to_monitor_V(
    p_Pa: float | np.ndarray, p_max_Pa: float = 0.5e6, v_lo: float = 1.0, v_hi: float = 5.0
) -> float | np.ndarray:
    """The monitor voltage (V) a regulator at ``p_Pa`` outputs: ``v_lo + p / p_max * (v_hi - v_lo)``,
    the pressure clipped to 0..p_max first. Device side: the inverse of
    :func:`monitor_V_to_pressure`."""
    _check_positive(p_max_Pa=p_max_Pa, span_V=v_hi - v_lo)
    p = np.clip(np.asarray(p_Pa, dtype=float), 0.0, p_max_Pa)
    return (v_lo + p / p_max_Pa * (v_hi - v_lo))[()]


class RegulatorConfig(Frozen):
    """``[regulator]``: the scaling shared by every channel (docs/protocol.md section 10).

    Pa and V; the defaults are an ITV2030 (0-10 V command, 1-5 V monitor, 0.5 MPa).
    """

    p_max_Pa: float = Field(0.5e6, gt=0.0, le=2e6)
    command_V_max: float = Field(10.0, gt=0.0, le=COMMAND_MV_MAX / 1000)
    monitor_V_lo: float = Field(1.0, ge=0.0, le=5.0)
    monitor_V_hi: float = Field(5.0, ge=0.0, le=5.0)
    monitor_tol_V: float = Field(0.1, ge=0.0, le=1.0)

    @model_validator(mode="after")
    def _span(self) -> RegulatorConfig:
        if not self.monitor_V_hi > self.monitor_V_lo:
            raise PydanticCustomError(
                "rig", f"monitor_V_hi = {self.monitor_V_hi} must be above monitor_V_lo = {self.monitor_V_lo}"
            )
        return self

    def command_V(self, p_Pa: np.ndarray) -> np.ndarray:
        """:func:`pressure_to_command_V` (host: strict)."""
        return np.asarray(pressure_to_command_V(p_Pa, self.p_max_Pa, self.command_V_max), dtype=float)

    def setpoint_Pa(self, command_V: np.ndarray) -> np.ndarray:
        """:func:`command_V_to_pressure` (device: clips)."""
        return np.asarray(command_V_to_pressure(command_V, self.p_max_Pa, self.command_V_max), dtype=float)

    def pressure_Pa(self, monitor_V: np.ndarray) -> np.ndarray:
        """:func:`monitor_V_to_pressure` (host: strict, within ``monitor_tol_V``)."""
        return np.asarray(
            monitor_V_to_pressure(monitor_V, self.p_max_Pa, self.monitor_V_lo, self.monitor_V_hi, self.monitor_tol_V),
            dtype=float,
        )

    def pressure_Pa_floats(self, monitor_V: list[float]) -> list[float]:
        """:func:`monitor_V_to_pressure_float` of range-checked readings, plain floats."""
        return [monitor_V_to_pressure_float(v, self.p_max_Pa, self.monitor_V_lo, self.monitor_V_hi) for v in monitor_V]

    def monitor_V(self, p_Pa: np.ndarray) -> np.ndarray:
        """:func:`pressure_to_monitor_V` (device: clips)."""
        return np.asarray(pressure_to_monitor_V(p_Pa, self.p_max_Pa, self.monitor_V_lo, self.monitor_V_hi), dtype=float)


#: The default regulator: SMC ITV2030, 0-10 V command, 1-5 V monitor, 0.5 MPa full scale.
ITV2030 = RegulatorConfig()
