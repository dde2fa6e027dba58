"""A small stand-in for ``ocm.lut.ActuatorLUT`` used by the robot tests (no tests in this file).

Smooth bicubic splines of the forward model ``Actuator.force`` and ``Actuator.moment`` on
coarse grids, inverted by vectorised Newton, so that every query is exact for the spline
and derivatives are consistent (what the robot tests need: self-consistency of FK/IK and
finite-difference checks of Jacobians). Built once per session (~0.5 s).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np
from scipy.interpolate import RectBivariateSpline

from ocm.actuator import Actuator
from ocm.errors import RangeError


class Query(NamedTuple):
    value: np.ndarray
    inside: np.ndarray


class StandinLUT:
    def __init__(self, design):
        self.design = design
        act = Actuator(design)
        self.eps = np.linspace(-0.9, min(2.0, design.eps_star - 0.05), 60)
        self.P = np.linspace(-10e3, 40e3, 26)
        E, PP = np.meshgrid(self.eps, self.P, indexing="ij")
        F = act.force(E.ravel(), PP.ravel()).reshape(E.shape)
        self._F = RectBivariateSpline(self.eps, self.P, F, kx=3, ky=3)
        self.psi = np.linspace(0.0, 0.7, 15)
        self.s = np.linspace(0.016, 0.066, 11)
        Pg, Sg = np.meshgrid(self.psi, self.s, indexing="ij")
        M = act.moment(Pg.ravel(), Sg.ravel(), 0.0).reshape(Pg.shape)
        self._M = RectBivariateSpline(self.psi, self.s, M, kx=3, ky=3)
        self.calls = 0

    # forward
    def force(self, strain, pressure, clamp=False):
        e, P = np.broadcast_arrays(np.asarray(strain, float), np.asarray(pressure, float))
        inside = (e >= self.eps[0]) & (e <= self.eps[-1]) & (P >= self.P[0]) & (P <= self.P[-1])
        if not clamp and not inside.all():
            raise RangeError("force query outside the stand-in table")
        e, P = np.clip(e, self.eps[0], self.eps[-1]), np.clip(P, self.P[0], self.P[-1])
        return Query(self._F.ev(e, P), inside)

    def _solve_strain(self, F, P):
        lo, hi = self._F.ev(np.full_like(P, self.eps[-1]), P), self._F.ev(np.full_like(P, self.eps[0]), P)
        inside = (F >= lo) & (F <= hi) & (P >= self.P[0]) & (P <= self.P[-1])
        Fc = np.clip(F, lo, hi)
        e = self.eps[0] + (hi - Fc) / (hi - lo) * (self.eps[-1] - self.eps[0])
        for _ in range(30):
            r = self._F.ev(e, P) - Fc
            de = r / self._F.ev(e, P, dx=1)
            e = np.clip(e - de, self.eps[0], self.eps[-1])
            if np.all(np.abs(de) < 1e-14):
                break
        return e, inside

    def strain(self, force, pressure, clamp=False):
        self.calls += 1
        F, P = np.broadcast_arrays(np.asarray(force, float), np.asarray(pressure, float))
        Pc = np.clip(P, self.P[0], self.P[-1])
        e, inside = self._solve_strain(F, Pc)
        if not clamp and not inside.all():
            raise RangeError("strain query outside the stand-in table")
        return Query(e, inside)

    def dstrain(self, force, pressure):
        F, P = np.broadcast_arrays(np.asarray(force, float), np.asarray(pressure, float))
        Pc = np.clip(P, self.P[0], self.P[-1])
        e, inside = self._solve_strain(F, Pc)
        Fe, FP = self._F.ev(e, Pc, dx=1), self._F.ev(e, Pc, dy=1)
        return Query((1.0 / Fe, -FP / Fe), inside)

    def pressure(self, force, strain, clamp=False):
        F, e = np.broadcast_arrays(np.asarray(force, float), np.asarray(strain, float))
        e = np.clip(e, self.eps[0], self.eps[-1])
        P = np.zeros_like(F)
        for _ in range(30):
            dP = (self._F.ev(e, P) - F) / self._F.ev(e, P, dy=1)
            P = np.clip(P - dP, self.P[0], self.P[-1])
            if np.all(np.abs(dP) < 1e-9):
                break
        inside = np.abs(self._F.ev(e, P) - F) < 1e-6
        if not clamp and not inside.all():
            raise RangeError("pressure query outside the stand-in table")
        return Query(P, inside)

    def moment(self, phi, s, pressure=0.0, clamp=False):
        ph, s = np.broadcast_arrays(np.asarray(phi, float), np.asarray(s, float))
        inside = (ph >= 0) & (ph <= self.psi[-1]) & (s >= self.s[0]) & (s <= self.s[-1])
        if not clamp and not inside.all():
            raise RangeError("moment query outside the stand-in table")
        return Query(self._M.ev(np.clip(ph, 0, self.psi[-1]), np.clip(s, self.s[0], self.s[-1])), inside)

    def phi(self, moment, s, pressure=0.0, clamp=False):
        raise NotImplementedError


@functools.lru_cache(maxsize=4)
def standin_lut(design):
    return StandinLUT(design)
