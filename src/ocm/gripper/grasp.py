"""The three-finger gripper and its grasp of a sphere or a cylinder (paper Fig. 8A).

Geometry (docs/model.md section 13, "Gripper"): ``fingers`` side-held OCMs (:mod:`.finger`)
with their base centres on a circle of radius ``r_base`` around the gripper axis, at angles
``2 pi k / fingers``, all driven by one pressure channel. The gripper frame has its origin at
the palm centre and +z along the fingers (away from the palm).

Grasp (equator contact). The object (a sphere of diameter D, or a cylinder of diameter D with
its axis along the gripper axis) is centred on the gripper axis with its centre at the height
where the fingertips touch it, so each contact normal is horizontal and points at the axis. The
fingertip touches when its radial distance equals D/2, at the contact angle phi_c; the pressure
at which the free finger reaches phi_c is the touch pressure P_c. Above P_c the finger is blocked
at phi_c and presses with the normal force given by virtual work along its one degree of
freedom::

    N(P) = G(phi_c; P) / (d r_tip / d phi)        (G = dPi/dphi < 0, d r_tip/d phi < 0)

The weight is carried by friction, tangent to the object and vertical at an equator contact:
each finger carries m g / fingers, which must not exceed mu N. The largest holdable mass at P is
``fingers mu N(P) / g``, the pressure needed for a mass m the P with ``fingers mu N(P) = m g``.
The friction's own virtual work on the finger is neglected (the finger's axial stiffness carries
the tangential load; the bending balance alone sets N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from ocm.design import Design, load_design
from ocm.errors import RangeError
from ocm.gripper.finger import Finger

G0 = 9.81  # m/s^2, standard gravity for weights
SHAPES = ("sphere", "cylinder")


@dataclass(frozen=True)
class GripperConfig:
    """The gripper (SI): design, finger count, finger base radius, pressure range."""

    design: str = "paper_fit"
    fingers: int = 3
    r_base_m: float = 0.045
    pressure_max_Pa: float = 40_000.0


class Gripper:
    def __init__(self, config: GripperConfig | None = None, design: Design | None = None):
        self.config = config or GripperConfig()
        c = self.config
        if c.fingers < 2:
            raise RangeError(f"fingers = {c.fingers}: a grasp needs at least 2 fingers")
        if not (math.isfinite(c.pressure_max_Pa) and c.pressure_max_Pa > 0):
            raise RangeError(f"pressure_max_Pa = {c.pressure_max_Pa!r} must be a positive gauge pressure")
        self.design = design or load_design(c.design)
        self.finger = Finger(self.design, c.r_base_m)
        self.angles = 2 * np.pi * np.arange(c.fingers) / c.fingers
        self._free: dict[float, float] = {}

    # --- reach ------------------------------------------------------------------------
    def free_angle(self, P: float) -> float:
        """Bending angle (rad) of a free finger at pressure P (Pa)."""
        P = self._pressure(P)
        if P not in self._free:
            self._free[P] = self.finger.free_angle(P)
        return self._free[P]

    def _pressure(self, P: float) -> float:
        P = float(P)
        if not (math.isfinite(P) and 0.0 <= P <= self.config.pressure_max_Pa):
            raise RangeError(f"gripper pressure {P!r} Pa outside [0, {self.config.pressure_max_Pa:g}] Pa "
                             f"(the regulator's range)")
        return P

    def span(self) -> tuple[float, float]:
        """(smallest, largest) object diameter (m) the fingertips can touch: twice the fingertip
        radius at the largest pressure, and at rest."""
        f = self.finger
        closed = f.pose(self.free_angle(self.config.pressure_max_Pa)).tip_radial
        return 2.0 * closed, 2.0 * f.pose(0.0).tip_radial

    def tip_path(self, pressures) -> list[dict]:
        """Fingertip of the free finger at each pressure (Pa): angle, radius, height (SI)."""
        out = []
        for P in pressures:
            pose = self.finger.pose(self.free_angle(P))
            out.append({"pressure_Pa": float(P), "phi_rad": pose.phi, "s_m": pose.s,
                        "tip_radial_m": pose.tip_radial, "tip_z_m": pose.tip_z})
        return out

    # --- grasp ------------------------------------------------------------------------
    def contact_angle(self, diameter: float) -> float:
        """Bending angle (rad) at which the fingertip touches an object of ``diameter`` (m)."""
        lo, hi = self.span()
        if not (math.isfinite(diameter) and lo < diameter < hi):
            raise RangeError(
                f"object diameter {diameter * 1e3:.4g} mm outside the gripper's span ({lo * 1e3:.4g}, "
                f"{hi * 1e3:.4g}) mm: larger objects do not fit between the open fingers, smaller "
                f"ones are not reached at {self.config.pressure_max_Pa / 1e3:g} kPa")
        f = self.finger
        top = self.free_angle(self.config.pressure_max_Pa)
        return float(brentq(lambda p: f.pose(p).tip_radial - 0.5 * diameter, 0.0, top, xtol=1e-12))

    def touch_pressure(self, phi_c: float) -> float:
        """Pressure (Pa) at which the free finger reaches phi_c (G(phi_c; P) = 0)."""
        f = self.finger
        return float(brentq(lambda P: f.generalised_force(phi_c, P), 0.0, self.config.pressure_max_Pa,
                            xtol=1e-6))

    def normal_force(self, phi_c: float, P: float) -> float:
        """Normal force (N) of one blocked finger at phi_c and pressure P (0 below the touch)."""
        f = self.finger
        dr = f.dtip_dphi(phi_c)[0]
        return max(0.0, f.generalised_force(phi_c, self._pressure(P)) / dr)

    def holdable_mass(self, phi_c: float, P: float, mu: float) -> float:
        """Largest mass (kg) held by friction ``mu`` at pressure P."""
        return self.config.fingers * mu * self.normal_force(phi_c, P) / G0

    def grasp(self, shape: str, diameter: float, mass: float, mu: float = 0.5, pressure=None) -> dict:
        """Grasp of a sphere or cylinder (diameter m, mass kg, friction mu) at ``pressure`` (Pa;
        default: the least pressure that holds it). Contact points, normals and forces in the
        gripper frame; RangeError if the object is outside the span or too heavy."""
        if shape not in SHAPES:
            raise RangeError(f"object shape {shape!r}: must be one of {', '.join(SHAPES)}")
        if not (math.isfinite(mass) and mass >= 0):
            raise RangeError(f"object mass {mass!r} kg must be finite and >= 0")
        if not (math.isfinite(mu) and mu > 0):
            raise RangeError(f"friction coefficient {mu!r} must be finite and > 0")
        c, f = self.config, self.finger
        phi_c = self.contact_angle(diameter)
        P_touch = self.touch_pressure(phi_c)
        P_max = c.pressure_max_Pa
        m_max = self.holdable_mass(phi_c, P_max, mu)
        if mass > m_max:
            raise RangeError(
                f"object mass {mass * 1e3:.6g} g exceeds the holdable {m_max * 1e3:.4g} g at "
                f"{P_max / 1e3:g} kPa with friction {mu:g} (diameter {diameter * 1e3:.4g} mm)")
        weight = mass * G0
        if pressure is None:
            need = weight / (c.fingers * mu)
            if need <= 0:
                P = P_touch
            else:
                # the bracket's upper side: the returned pressure holds the mass
                P = min(P_max, float(brentq(lambda p: self.normal_force(phi_c, p) - need, P_touch, P_max,
                                            xtol=1e-6)) + 2e-6)
        else:
            P = self._pressure(pressure)
            if self.holdable_mass(phi_c, P, mu) < mass:
                raise RangeError(
                    f"at {P / 1e3:g} kPa the gripper holds {self.holdable_mass(phi_c, P, mu) * 1e3:.4g} g, "
                    f"less than the object's {mass * 1e3:.6g} g")
        N = self.normal_force(phi_c, P)
        pose = f.pose(phi_c)
        # the gripper hangs: +z (along the fingers) points down, so the weight is +m g along z
        contacts, total = [], np.array([0.0, 0.0, weight])
        friction = weight / c.fingers
        for a in self.angles:
            radial = np.array([math.cos(a), math.sin(a), 0.0])
            point = pose.tip_radial * radial + np.array([0.0, 0.0, pose.tip_z])
            force = -N * radial + np.array([0.0, 0.0, -friction])  # on the object: toward the axis, up
            total = total + force
            contacts.append({"point_m": point.tolist(), "normal": (-radial).tolist(), "force_N": force.tolist()})
        return {
            "object": {"shape": shape, "diameter_m": float(diameter), "mass_kg": float(mass), "friction": float(mu),
                       "centre_m": [0.0, 0.0, pose.tip_z]},
            "contact_angle_rad": phi_c,
            "touch_pressure_Pa": P_touch,
            "pressure_Pa": P,
            "normal_force_N": N,
            "friction_force_N": friction,
            "friction_used": friction / N if N > 0 else (0.0 if friction == 0 else math.inf),
            "holdable_mass_at_pressure_kg": self.holdable_mass(phi_c, P, mu),
            "holdable_mass_at_max_kg": m_max,
            "pressure_max_Pa": P_max,
            "contacts": contacts,
            "force_balance_N": total.tolist(),
        }

    def info(self, pressures=None) -> dict:
        c, f = self.config, self.finger
        lo, hi = self.span()
        P = np.linspace(0.0, c.pressure_max_Pa, 9) if pressures is None else pressures
        return {
            "design": self.design.name,
            "fingers": c.fingers,
            "r_base_m": c.r_base_m,
            "ring_radius_m": f.R,
            "held_side": "inner corner line at the ring radius, held at l0",
            "l0_m": self.design.l0_m,
            "phi_limit_rad": f.phi_limit,
            "pressure_max_Pa": c.pressure_max_Pa,
            "span_diameter_m": [lo, hi],
            "tip_path": self.tip_path(P),
        }
