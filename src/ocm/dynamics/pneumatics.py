"""Pneumatics of one channel: regulator output -> tube -> the chambers of one column's OCMs.

The chambers of a column (``floors`` OCMs in series, one air supply) and the tube's and fittings'
dead volume hold isothermal air of content ``c = P_abs V = m R T`` (Pa m^3); the volume ``V(l)``
follows the column's length through the OCM map (:mod:`ocm.dynamics.maps`), so the chamber
pressure ``P = c/V - P_atm`` is a state, not a command. The tube is laminar, isothermal,
compressible (Poiseuille; docs/model.md section 11, "Pneumatics")::

    dc/dt = R T dm/dt = kappa (P_reg,abs^2 - P_abs^2) / 2,   kappa = pi r^4 / (8 mu L_tube)

limited to the regulator's flow capacity ``|dc/dt| <= q_max`` (its rated flow in normal litres
per minute times P_atm). Over a step of ``dt`` at a fixed volume the update is implicit in the
chamber pressure (a quadratic, solved exactly: monotone and stable at any step), then limited.
The regulator's own lag and rate limit stay with the plant that owns the regulator model.
SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocm.compiling import njit
from ocm.dynamics.kernels import P_PATM, chamber_volume, dg_step, pin
from ocm.errors import DesignError

#: dynamic viscosity of air at 20 degC (Pa s)
MU_AIR = 1.81e-5


@dataclass(frozen=True)
class PneumaticParams:
    """Tube and regulator flow of every channel (SI; ``rated_flow_NL_per_min`` in normal litres
    per minute, the regulator data sheet's unit, converted with P_atm)."""

    tube_inner_diameter_m: float = 2.5e-3
    tube_length_m: float = 1.0
    rated_flow_NL_per_min: float = 1000.0

    def __post_init__(self):
        for name in ("tube_inner_diameter_m", "tube_length_m", "rated_flow_NL_per_min"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise DesignError(f"pneumatics: {name} = {v!r} must be a finite number > 0")

    @property
    def conductance(self) -> float:
        """``kappa = pi r^4/(8 mu L)`` (m^3/(Pa s))."""
        r = 0.5 * self.tube_inner_diameter_m
        return math.pi * r ** 4 / (8.0 * MU_AIR * self.tube_length_m)

    def flow_limit(self, p_atm: float) -> float:
        """``q_max`` (Pa m^3/s): the rated flow at normal conditions, ``P_atm Q_N``."""
        return p_atm * self.rated_flow_NL_per_min * 1e-3 / 60.0


@njit(cache=True)
def fill(c, V, p_reg_abs, kappa, q_max, dt):
    """Chamber content (Pa m^3) after ``dt`` s at volume ``V`` (m^3) fed from ``p_reg_abs`` (Pa abs).

    Implicit: ``V P1 + (dt kappa/2) P1^2 = c + (dt kappa/2) P_reg^2``, then the change is limited to
    ``q_max dt``."""
    a = 0.5 * dt * kappa
    rhs = c + a * p_reg_abs * p_reg_abs
    if a > 0.0:
        p1 = 2.0 * rhs / (V + math.sqrt(V * V + 4.0 * a * rhs))
    else:
        p1 = c / V
    dc = p1 * V - c
    lim = q_max * dt
    if dc > lim:
        dc = lim
    elif dc < -lim:
        dc = -lim
    return c + dc


@njit(cache=True)
def advance(l, v, c, p0, p1, n, dt, kappa, q_max, f_base, M, D, prm, T, bod, tool, tol, max_iter, pinned, fkc, pin_l,
            pin_J, pin_r, bias, chamber):
    """``n`` steps of ``dt``: per step the regulator output moves linearly from ``p0`` to ``p1``
    (gauge, Pa, (3,)), each channel's chambers fill through the tube at the current volume, then
    the mechanics take one discrete-gradient step with the contents held. In place on ``l``, ``v``,
    ``c``; the chambers' gauge pressures at the end go to ``chamber`` (3,). With ``pinned`` the bias
    force (3,) is :func:`ocm.dynamics.kernels.pin`'s for each step's contents, after the fill: one
    chord step a step, tracking eq. 35's equilibrium ``pin_l`` (its Jacobian and residual state
    ``pin_J``, ``pin_r``, in place); else ``bias`` is used as given. Returns the most Newton
    iterations of a step, or -1 if the pin's equilibrium is lost (not finite)."""
    worst = 0
    for k in range(n):
        frac = (k + 1.0) / n
        for i in range(3):
            pr = p0[i] + (p1[i] - p0[i]) * frac + prm[P_PATM]
            c[i] = fill(c[i], chamber_volume(l[i], i, prm, T), pr, kappa, q_max, dt)
        if pinned and not math.isfinite(pin(pin_l, c, True, f_base, prm, T, bod, tool, fkc, 0.0, 1, pin_J, pin_r,
                                            bias) + bias[0] + bias[1] + bias[2]):
            return -1
        it = dg_step(l, v, c, True, f_base, bias, dt, M, D, prm, T, bod, tool, tol, max_iter)
        worst = max(worst, it)
    for i in range(3):
        chamber[i] = c[i] / chamber_volume(l[i], i, prm, T) - prm[P_PATM]
    return worst
