"""The full N-layer bar-and-hinge model of an OCM, with pressure (the high-fidelity
actuator model): mesh (:mod:`.mesh`), energy and exact tangent (:mod:`.energy`), end
conditions, loading and Newton solver (:mod:`.solve`), pictures (:mod:`.plot`).

Quick use::

    from ocm.design import PAPER
    from ocm.stack import Stack, stack_axial_force
    st = Stack(PAPER)                       # ring creases on, plates at both ends
    states = st.path([0.04, 0.03, 0.02], pressure=30e3)
    F = stack_axial_force(PAPER, [-0.5, 0.0, 0.5], [0.0, 30e3])
"""

from __future__ import annotations

import numpy as np

from ocm.design import Design
from ocm.stack.mesh import StackMesh
from ocm.stack.solve import Gas, Stack, StackState, backbone_length

__all__ = ["Gas", "Stack", "StackMesh", "StackState", "backbone_length", "squirm_pressure", "stack_axial_force"]


def stack_axial_force(design: Design, strains, pressures, progress=None, **options) -> np.ndarray:
    """Axial force F_A (N, push positive) of the full model on a grid, shape
    (len(pressures), len(strains)).

    For each gauge pressure (Pa) the rest state is pressurised at l0 and the strains
    (eps = l/l0 - 1, any order) are reached by displacement-control continuation from
    eps = 0 upward and downward (steps of at most 1 mm). ``options`` go to
    :class:`Stack` (``ring_creases``, ``ends``, ``rings``, ``fold_limit``, ``tol``);
    ``progress`` is called once per solved grid point.
    """
    eps = np.atleast_1d(np.asarray(strains, float))
    P = np.atleast_1d(np.asarray(pressures, float))
    st = Stack(design, **options)
    st.check_length(design.l0_m * (1.0 + eps))
    out = np.empty((len(P), len(eps)))
    for i, p in enumerate(P):
        base = st.solve(design.l0_m, float(p))
        for branch in (np.flatnonzero(eps >= 0), np.flatnonzero(eps < 0)):
            if not len(branch):
                continue
            order = branch[np.argsort(np.abs(eps[branch]))]
            states = st.path(design.l0_m * (1.0 + eps[order]), float(p), start=base, progress=progress)
            out[i, order] = [s.force for s in states]
    return out


def squirm_pressure(stack: Stack, length: float, p_max: float, resolution_Pa: float = 1.0) -> float | None:
    """The squirm pressure (Pa): the lowest gauge pressure in [0, ``p_max``] at which the straight,
    symmetric equilibrium at ``length`` (m) is unstable (:meth:`Stack.stability` < 0; docs/model.md,
    the full model), by bisection to ``resolution_Pa``; None if it is still stable at ``p_max``."""
    if stack.stability(stack.solve(length, p_max)) >= 0:
        return None
    lo, hi = 0.0, float(p_max)
    while hi - lo > resolution_Pa:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stack.stability(stack.solve(length, mid)) > 0 else (lo, mid)
    return 0.5 * (lo + hi)
