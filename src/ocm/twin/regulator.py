"""Pressure regulators of the digital twin: quantisation, range, first-order lag, rate limit.

One regulator per channel (ITV2030 class). A set-point is quantised to the command
resolution (1 mV of the 0-10 V command over 0-0.5 MPa: 50 Pa), clipped to the hardware
range, and the output pressure follows it as a first-order lag with time constant
``tau_s`` whose slope is limited to ``rate_Pa_per_s``. Pure scalar functions (the twin
calls them per channel and step); SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocm.errors import DesignError


@dataclass(frozen=True)
class RegulatorParams:
    """Regulator dynamics. ``tau_s`` (s): first-order time constant; ``rate_Pa_per_s``: largest
    output slope; ``max_Pa``: hardware range 0..max_Pa (gauge); ``quantum_Pa``: set-point step."""

    tau_s: float = 0.08
    rate_Pa_per_s: float = 150e3
    max_Pa: float = 0.5e6
    quantum_Pa: float = 50.0

    def __post_init__(self):
        for name in ("tau_s", "rate_Pa_per_s", "max_Pa", "quantum_Pa"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"regulator: {name} = {v!r} must be a finite number > 0")


def quantise(p_Pa: float, params: RegulatorParams) -> float:
    """Set-point as the regulator takes it: rounded to ``quantum_Pa``, clipped to 0..max_Pa (Pa)."""
    q = params.quantum_Pa * round(p_Pa / params.quantum_Pa)
    return 0.0 if q < 0.0 else (params.max_Pa if q > params.max_Pa else q)


def regulator_step(p_Pa: float, setpoint_Pa: float, dt_s: float, params: RegulatorParams) -> float:
    """Output pressure (Pa) after ``dt_s`` seconds at a constant set-point (quantised here).

    Exact first-order response ``p + (p_set - p)(1 - exp(-dt/tau))``, its change limited
    to ``rate_Pa_per_s * dt``.
    """
    step = (quantise(setpoint_Pa, params) - p_Pa) * -math.expm1(-dt_s / params.tau_s)
    limit = params.rate_Pa_per_s * dt_s
    return p_Pa + (-limit if step < -limit else (limit if step > limit else step))
