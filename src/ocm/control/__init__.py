"""Controllers that talk only to an :class:`ocm.plant.Plant` (paper Fig. 4D).

:mod:`.reference` checked references (the manipulator model: :mod:`ocm.robot.segment`);
:mod:`.estimator` Hall + IMU state estimation (eq. 26); :mod:`.inverse` the tabulated inverse
model (eq. 36); :mod:`.openloop` and :mod:`.pd` the controllers;
:mod:`.force_estimation` the external force (eqs. 22-23); :mod:`.loop` the fixed-rate runner
with its safe-state logic.
"""

from ocm.control.estimator import Estimator
from ocm.control.force_estimation import ForceEstimator, tool_force
from ocm.control.inverse import Box, InverseTable
from ocm.control.loop import RunResult, SafetyParams, run
from ocm.control.openloop import OpenLoopController
from ocm.control.pd import Gains, PDController
from ocm.control.reference import Reference, configuration_reference, position_reference

__all__ = ["Estimator", "ForceEstimator", "tool_force", "Box", "InverseTable", "RunResult", "SafetyParams", "run",
           "OpenLoopController", "Gains", "PDController", "Reference", "configuration_reference",
           "position_reference"]
