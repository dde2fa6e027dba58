"""The twin's static equilibrium: its robot model (eq. 35) tabulated over pressures and load.

The twin's model is the manipulator model (:class:`ocm.robot.segment.RobotModel`) built on
the twin's own OCM force maps (the perturbed design, see :mod:`ocm.twin.mismatch`). One FK
solve costs milliseconds, the twin needs one per simulation step, so the equilibrium column
lengths are computed once, vectorised, on a grid of pressures (``step_Pa`` apart, from 0 to
the pressure ``p_top`` above which every column of the twin sits at its strain limit) and of
tool loads along gravity ``W`` (payload weight plus external force, N), and interpolated
(trilinear in the pressures, linear in the load) in pure Python. Pressures above ``p_top``
change nothing (hard stops), so queries are clamped there.
"""

from __future__ import annotations

import math

import numpy as np


def saturation_pressure(model, w_N: float, p_max: float, step_Pa: float) -> float:
    """Lowest pressure (Pa, a multiple of ``step_Pa``, at most ``p_max``) at which a column of the
    model reaches its length limit with the other two columns vented, under tool load ``w_N``."""
    levels = np.arange(0.0, p_max + step_Pa, step_Pa)
    levels = levels[levels <= p_max + 1e-9]
    P = np.zeros((levels.size, 3))
    P[:, 0] = levels
    eq = model.equilibrium(P, 0.0, w_N * model.down if w_N else None)
    l1 = eq.lengths[:, 0]
    flat = np.flatnonzero(np.abs(np.diff(l1)) < 1e-7)
    return float(levels[flat[0]]) if flat.size else float(levels[-1])


class EquilibriumTable:
    """Equilibrium lengths (m) of ``model`` on a pressure x load grid (module docstring).

    ``p_top``: highest tabulated pressure (Pa); ``step_Pa``: pressure spacing; ``loads_N``:
    increasing tool loads along gravity (N), one or more.
    """

    def __init__(self, model, p_top: float, step_Pa: float, loads_N):
        n = max(2, int(math.ceil(p_top / step_Pa - 1e-9)) + 1)
        self.levels = np.linspace(0.0, (n - 1) * step_Pa, n)
        self.loads = np.asarray(loads_N, dtype=float).reshape(-1)
        self.n, self.step, self.p_top = n, float(step_Pa), float(self.levels[-1])
        grid = np.stack(np.meshgrid(self.levels, self.levels, self.levels, indexing="ij"), -1).reshape(-1, 3)
        down = model.down
        self._L = []
        for w in self.loads:
            eq = model.equilibrium(grid, 0.0, w * down if w else None)
            self._L.append([eq.lengths[:, c].tolist() for c in range(3)])
        self._corners = (0, 1, n, n + 1, n * n, n * n + 1, n * n + n, n * n + n + 1)

    def _one(self, table, p) -> list:
        idx, frac = [], []
        top = self.n - 1
        for x in p:
            f = x / self.step
            f = 0.0 if not f > 0.0 else (float(top) if f > top else f)
            i = min(int(f), top - 1)
            idx.append(i)
            frac.append(f - i)
        (i, j, k), (a, b, c) = idx, frac
        base = (i * self.n + j) * self.n + k
        wa, wb, wc = 1.0 - a, 1.0 - b, 1.0 - c
        weights = (wa * wb * wc, wa * wb * c, wa * b * wc, wa * b * c, a * wb * wc, a * wb * c, a * b * wc, a * b * c)
        return [sum(wt * col[base + off] for wt, off in zip(weights, self._corners)) for col in table]

    def __call__(self, p, w_N: float) -> list:
        """Equilibrium column lengths [l1, l2, l3] (m) at pressures ``p`` (Pa) and tool load ``w_N`` (N)."""
        loads = self.loads
        if loads.size == 1 or w_N <= loads[0]:
            return self._one(self._L[0], p)
        if w_N >= loads[-1]:
            return self._one(self._L[-1], p)
        m = int(np.searchsorted(loads, w_N)) - 1
        t = (w_N - loads[m]) / (loads[m + 1] - loads[m])
        lo, hi = self._one(self._L[m], p), self._one(self._L[m + 1], p)
        return [x + t * (y - x) for x, y in zip(lo, hi)]
