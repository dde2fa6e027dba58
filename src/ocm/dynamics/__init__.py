"""Dynamics of the manipulator derived from the OCM model (docs/model.md section 11).

:mod:`.maps` (the OCM's force, pressure area and their exact integrals from the LUT),
:mod:`.kernels` (compiled potential, body positions, the discrete-gradient step),
:mod:`.model` (:class:`DynamicModel`: mass matrix, potential, statics, modes, step) and
:mod:`.pneumatics` (tube and chamber filling per channel).
"""

from ocm.dynamics.model import DynamicModel, DynamicsParams

__all__ = ["DynamicModel", "DynamicsParams"]
