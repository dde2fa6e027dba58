"""One gripper finger: a bending OCM with one side's length held (paper Fig. 8A).

The finger is one OCM whose inner side (the corner line at the ring radius R that faces the
gripper's axis; pattern rotation beta = 0 of :meth:`ocm.actuator.Actuator.bend`) is strain
limited: its length stays at the OCM's rest length l0. Pressure lengthens the free sides, so the
finger bends toward the centre. docs/model.md section 13, "Gripper".

Kinematics (eqs. 10-15 with one side held). A bent OCM with backbone (axis arc) length s and
bending angle phi has N layers of chord height ``h = (s/N) sin(psi/2)/(psi/2)``, ``psi = phi/N``,
and the corner at lateral distance R on the inner side has the chord ``h - 2 R sin(psi/2)`` per
layer (eq. 11's delta_l = R sin(psi/2) at both rings). Holding the inner side at l0::

    N (h - 2 R sin(psi/2)) = l0   =>   s(phi) = phi (R + l0 / (2 N sin(psi/2)))      (s(0) = l0)

The finger has one degree of freedom, phi. Its potential along that path is the per-layer
model's ``Pi(s(phi), phi; P)`` (:meth:`Actuator.bend`, energy of the whole OCM, pressure work
included), and its generalised force is ``G(phi; P) = dPi/dphi`` along the path (central
difference of the energy, step :data:`DPHI`). The free finger rests where G = 0.

Fingertip: the inner corner of the tip ring, the end of the held side. In the finger's bending
plane, with the finger base centre at radial distance ``r_base`` from the gripper axis and the
finger pointing along +z (away from the palm), it sits at radial distance
``r_base - R - (rho - R)(1 - cos phi)`` and height ``z = (rho - R) sin phi`` with
``rho - R = l0 / (2 N sin(psi/2))`` (the radius of the circle through the inner corners).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.optimize import brentq

from ocm.actuator import Actuator
from ocm.design import Design
from ocm.errors import RangeError

#: step (rad) of the central difference of the path potential
DPHI = 1e-5


@dataclass(frozen=True)
class FingerPose:
    """One finger state (SI): bending angle, backbone length, fingertip in the bending plane."""

    phi: float  # rad
    s: float  # m, backbone length on the held-side path
    tip_radial: float  # m, fingertip distance from the gripper axis
    tip_z: float  # m, fingertip height below the palm (along the fingers)


class Finger:
    """A side-held OCM of ``design`` whose base centre is ``r_base`` (m) from the gripper axis."""

    def __init__(self, design: Design, r_base: float):
        self.design = design
        self.act = Actuator(design)
        self.R = design.ring_radius
        if not r_base > self.R:
            raise RangeError(f"finger base radius {r_base:.6g} m must exceed the OCM ring radius "
                             f"{self.R:.6g} m (the fingers would overlap the gripper axis)")
        self.r_base = float(r_base)

    # --- kinematics -----------------------------------------------------------------
    def s_of(self, phi):
        """Backbone length s(phi) (m) with the inner side held at l0 (module doc)."""
        d = self.design
        phi = np.asarray(phi, float)
        half = phi / (2 * d.N)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(half > 0, phi * (self.R + d.l0_m / (2 * d.N * np.sin(np.where(half > 0, half, 1.0)))),
                         d.l0_m)
        return s

    def held_side(self, phi, s):
        """Length of the inner corner line (m) of a bent OCM: N (h - 2 R sin(psi/2)), eqs. 11-14."""
        d = self.design
        psi = np.asarray(phi, float) / d.N
        half = psi / 2
        sinc = np.where(half > 0, np.sin(half) / np.where(half > 0, half, 1.0), 1.0)
        return d.N * ((np.asarray(s, float) / d.N) * sinc - 2 * self.R * np.sin(half))

    @cached_property
    def phi_limit(self) -> float:
        """Largest bending angle (rad): where s(phi) reaches the design's largest operating strain.

        The fold limit phi < s/R of :meth:`Actuator.phi_max` never binds on this path: the held
        side keeps its length l0 > 0, so s(phi) > R phi."""
        s_top = self.design.l0_m * (1.0 + self.design.strain_max)
        return float(brentq(lambda p: float(self.s_of(p)) - s_top, 1e-9, s_top / self.R))

    def pose(self, phi: float) -> FingerPose:
        d = self.design
        half = phi / (2 * d.N)
        rr = d.l0_m / (2 * d.N * math.sin(half)) if half > 0 else math.inf  # rho - R
        if half > 0:
            radial = self.r_base - self.R - rr * (1.0 - math.cos(phi))
            z = rr * math.sin(phi)
        else:
            radial, z = self.r_base - self.R, d.l0_m
        return FingerPose(float(phi), float(self.s_of(phi)), float(radial), float(z))

    def dtip_dphi(self, phi: float) -> tuple[float, float]:
        """(d radial/d phi, d z/d phi) of the fingertip (central difference, m/rad)."""
        h = min(DPHI, 0.5 * phi) if phi > 0 else DPHI
        a, b = self.pose(max(phi - h, 0.0)), self.pose(phi + h)
        w = b.phi - a.phi
        return (b.tip_radial - a.tip_radial) / w, (b.tip_z - a.tip_z) / w

    # --- statics --------------------------------------------------------------------
    def energy(self, phi, P: float):
        """Pi(s(phi), phi; P) (J) of the per-layer model along the held-side path."""
        phi = np.asarray(phi, float)
        return self.act.bend(phi, self.s_of(phi), P).energy

    def generalised_force(self, phi: float, P: float) -> float:
        """G = dPi/dphi (N m) along the held-side path; negative: pressure bends the finger further."""
        h = min(DPHI, 0.5 * phi) if phi > 0 else DPHI
        lo = max(phi - h, 0.0)
        e = self.energy(np.array([lo, phi + h]), P)
        return float((e[1] - e[0]) / (phi + h - lo))

    def free_angle(self, P: float) -> float:
        """Bending angle (rad) of the unloaded finger at pressure P (G = 0); 0 if G >= 0 at rest."""
        lo = 1e-4
        if self.generalised_force(lo, P) >= 0:
            return 0.0
        top = self.phi_limit
        if self.generalised_force(top, P) < 0:
            return top
        return float(brentq(lambda p: self.generalised_force(p, P), lo, top, xtol=1e-9))
