"""The inverse model in the control loop: eq. 36 tabulated over configuration space.

The exact inverse (:meth:`ocm.robot.segment.RobotModel.pressures_for`: statics at the target
configuration, then one monotone pressure solve per column) costs 21-40 microseconds per
query (compiled; benchmarks/robot.py, one IK), most of the loop's 50 microseconds. So, as the
paper does with its LUTs, the controller
tabulates it once, over a box of configurations ``(S, ux, uy)`` around the reference, at a
reference tool force ``w0`` along gravity and at ``w0 + dw`` (the pressures are affine in the
tool load to first order), and interpolates trilinearly in pure Python::

    P(su, w) = P0(su) + (w - w0) dP/dw(su)

Pressures outside the model's regulator range are stored clipped to it; a query outside the
box is clamped to the box and reported as saturated, so the PD's anti-windup sees it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocm.errors import DesignError


@dataclass(frozen=True)
class Box:
    """Axis-aligned box of configurations: ``lo``/``hi`` (S m, ux rad, uy rad), nodes per axis."""

    lo: tuple
    hi: tuple
    n: tuple = (13, 25, 25)

    def __post_init__(self):
        if not all(h > l for l, h in zip(self.lo, self.hi)) or min(self.n) < 2:
            raise DesignError(f"inverse table box: need hi > lo on every axis and >= 2 nodes, got {self}")

    def axes(self):
        return [np.linspace(l, h, k) for l, h, k in zip(self.lo, self.hi, self.n)]


class InverseTable:
    """Trilinear table of the inverse model (see the module docstring).

    ``model``: :class:`ocm.robot.segment.RobotModel`; ``payload_kg``: the payload the table
    assumes; ``w0_N``, ``dw_N``: reference tool force along gravity and its finite-difference step.
    """

    def __init__(self, model, box: Box, payload_kg: float = 0.0, w0_N: float = 0.0, dw_N: float = 0.5):
        self.box, self.payload_kg, self.w0 = box, float(payload_kg), float(w0_N)
        grids = np.meshgrid(*box.axes(), indexing="ij")
        su = np.stack([g.ravel() for g in grids], axis=-1)
        down = model.down
        P0, _, _ = model.pressures_for(su, payload_kg, w0_N * down if w0_N else None)
        P1, _, _ = model.pressures_for(su, payload_kg, (w0_N + dw_N) * down)
        self.p_min, self.p_max = model.p_min, model.p_max
        self._P0 = [P0[:, c].tolist() for c in range(3)]
        self._dP = [((P1[:, c] - P0[:, c]) / dw_N).tolist() for c in range(3)]
        self._n = box.n
        self._lo = box.lo
        self._inv = tuple((k - 1) / (h - l) for l, h, k in zip(box.lo, box.hi, box.n))

    def __call__(self, S: float, ux: float, uy: float, w_N: float):
        """(pressures (p1, p2, p3) in Pa, saturated) at configuration (S, ux, uy) and tool force w (N)."""
        (l0, l1, l2), (v0, v1, v2), (n0, n1, n2) = self._lo, self._inv, self._n
        clamped = False
        f0, f1, f2 = (S - l0) * v0, (ux - l1) * v1, (uy - l2) * v2
        if not (0.0 <= f0 <= n0 - 1 and 0.0 <= f1 <= n1 - 1 and 0.0 <= f2 <= n2 - 1):  # NaN clamps too
            clamped = True
            f0 = min(max(f0, 0.0), n0 - 1.0) if f0 == f0 else 0.0
            f1 = min(max(f1, 0.0), n1 - 1.0) if f1 == f1 else 0.0
            f2 = min(max(f2, 0.0), n2 - 1.0) if f2 == f2 else 0.0
        i, j, k = min(int(f0), n0 - 2), min(int(f1), n1 - 2), min(int(f2), n2 - 2)
        a, b, c = f0 - i, f1 - j, f2 - k
        base = (i * n1 + j) * n2 + k
        wa, wb, wc = 1.0 - a, 1.0 - b, 1.0 - c
        w0, w1, w2, w3 = wa * wb * wc, wa * wb * c, wa * b * wc, wa * b * c
        w4, w5, w6, w7 = a * wb * wc, a * wb * c, a * b * wc, a * b * c
        i0, i2, i4, i6 = base, base + n2, base + n1 * n2, base + n1 * n2 + n2
        i1, i3, i5, i7 = i0 + 1, i2 + 1, i4 + 1, i6 + 1
        dw = w_N - self.w0
        out = []
        for P0, dP in zip(self._P0, self._dP):
            p = (w0 * P0[i0] + w1 * P0[i1] + w2 * P0[i2] + w3 * P0[i3]
                 + w4 * P0[i4] + w5 * P0[i5] + w6 * P0[i6] + w7 * P0[i7])
            if dw:
                p += dw * (w0 * dP[i0] + w1 * dP[i1] + w2 * dP[i2] + w3 * dP[i3]
                           + w4 * dP[i4] + w5 * dP[i5] + w6 * dP[i6] + w7 * dP[i7])
            out.append(p)
        sat = clamped or any(p <= self.p_min or p >= self.p_max for p in out)
        return tuple(out), sat
