"""Model mismatch of the digital twin: the twin's actuators are not the controller's.

On by default (:class:`MismatchParams`), all configurable, drawn from the twin's seed:

* ``k_b_scale``, ``k_h_scale``: the twin's OCMs have bar and hinge stiffnesses (Table 1's
  fitting constants) scaled against the design the controller's model uses; the twin's
  force maps come from the actuator model of that perturbed design (:func:`true_design`).
* ``d_scale``: the columns sit at ``d_scale * d`` from the backbone (assembly tolerance), so the
  kinematics the estimator uses (eq. 26 with the nominal ``d``) are off too (:func:`true_robot`).
* Per-OCM manufacturing spread: each OCM's rest length ``l0`` (``spread_l0``, relative
  standard deviation) and its effective pressure area (``spread_area``). A column stacks
  ``floors`` OCMs in series at one pressure, so the column sees the floors' mean area
  factor as a gain on its pressure and the sum of the floors' rest-length errors, scaled by
  the column's strain, as a length offset (:class:`DrawnMismatch`).
* Force hysteresis (paper eq. 37: e_hyst = 4.7 % of the largest force of a characterisation
  cycle): ``hysteresis`` is the band between the loading and unloading force curves of one OCM
  as a fraction of its force span over the operating strain range at zero pressure (the
  tensile test's stroke); for Table 1 that is 0.047 x 8.5 N = 0.40 N (the paper: 0.48 N). Along
  a column of ``floors`` OCMs of axial stiffness ``k`` the band is a length band ``floors * band
  / k``; the equilibrium length follows the model's mean curve through a smooth play operator
  of that width (:func:`play_step`) whose lag builds up over ``hysteresis_travel`` of the
  column's stroke, so it lags behind on loading and on unloading, with minor loops for small
  motions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ocm.design import Design
from ocm.errors import DesignError


@dataclass(frozen=True)
class MismatchParams:
    """How the twin's OCMs differ from the model (fractions, N). ``none()``: a perfect model."""

    k_b_scale: float = 1.10
    k_h_scale: float = 0.85
    d_scale: float = 1.02
    spread_l0: float = 0.01
    spread_area: float = 0.03
    hysteresis: float = 0.047
    hysteresis_travel: float = 0.15

    def __post_init__(self):
        for name in ("k_b_scale", "k_h_scale", "d_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"mismatch: {name} = {v!r} must be a finite number > 0")
        for name in ("spread_l0", "spread_area", "hysteresis"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v < 1.0):
                raise DesignError(f"mismatch: {name} = {v!r} must be in [0, 1)")
        if not (math.isfinite(self.hysteresis_travel) and 0 < self.hysteresis_travel <= 1):
            raise DesignError(f"mismatch: hysteresis_travel = {self.hysteresis_travel!r} must be in (0, 1]")

    @classmethod
    def none(cls) -> "MismatchParams":
        return cls(k_b_scale=1.0, k_h_scale=1.0, d_scale=1.0, spread_l0=0.0, spread_area=0.0, hysteresis=0.0)

    @property
    def perturbs_design(self) -> bool:
        return self.k_b_scale != 1.0 or self.k_h_scale != 1.0


def true_design(design: Design, params: MismatchParams) -> Design:
    """The design of the twin's OCMs: ``k_b`` and ``k_h`` scaled (named ``<name>-twin``)."""
    if not params.perturbs_design:
        return design
    return design.replace(name=f"{design.name}-twin", k_b_N_per_m=design.k_b_N_per_m * params.k_b_scale,
                          k_h_N=design.k_h_N * params.k_h_scale)


def true_robot(robot, params: MismatchParams):
    """The twin's robot config: every segment's column radius ``d_m`` scaled by ``d_scale``."""
    from ocm.robot.config import make_robot

    if params.d_scale == 1.0:
        return robot
    data = robot.model_dump()
    data["name"] = f"{robot.name}-twin"
    for seg in data["segments"]:
        seg["d_m"] *= params.d_scale
    return make_robot(data)


@dataclass(frozen=True)
class DrawnMismatch:
    """One draw of the per-OCM spread, arrays (3, floors): ``l0_scale`` and ``area_scale``."""

    l0_scale: np.ndarray
    area_scale: np.ndarray

    @property
    def pressure_gain(self) -> np.ndarray:
        """(3,) factor on each column's pressure: the mean area factor of its floors."""
        return self.area_scale.mean(axis=1)

    def length_offset(self, lengths, floors: int, l0: float, spacer: float) -> np.ndarray:
        """(..., 3) column length error (m) from the rest-length spread, at column lengths (..., 3):
        ``sum_j (s_j - 1) l0 (1 + eps)`` with the column's mean strain eps."""
        stretch = (np.asarray(lengths, dtype=float) / floors - spacer) / l0  # 1 + eps
        return (self.l0_scale - 1.0).sum(axis=1) * l0 * stretch


def draw(params: MismatchParams, floors: int, rng: np.random.Generator) -> DrawnMismatch:
    """Per-OCM factors for 3 columns of ``floors`` OCMs (normal, clipped to +-3 sigma)."""

    def factors(sigma):
        return 1.0 + sigma * np.clip(rng.standard_normal((3, floors)), -3.0, 3.0)

    return DrawnMismatch(l0_scale=factors(params.spread_l0), area_scale=factors(params.spread_area))


def play_step(z: float, dx: float, half_width: float, travel: float) -> float:
    """Smooth play operator: new lag ``z`` (m) after the input moved by ``dx`` (m).

    The output is ``x - z``; ``z`` tends to ``+half_width`` while the input rises and to
    ``-half_width`` while it falls, exponentially over an input ``travel`` (m), so after a
    reversal the output follows with slope ``1 - 2 half_width / travel`` rising to 1 (stands
    still if ``travel = 2 half_width``). A band of zero width returns ``z = 0``.
    """
    if half_width <= 0.0:
        return 0.0
    target = half_width if dx > 0 else (-half_width if dx < 0 else z)
    return target + (z - target) * math.exp(-abs(dx) / travel)
