"""The digital twin: a simulated OCM manipulator behind the :class:`ocm.plant.Plant` interface.

Regulators (:mod:`.regulator`), mechanics relaxing toward the static equilibrium of the twin's
own model (:mod:`.mechanics`, :mod:`.equilibrium`), model mismatch (:mod:`.mismatch`), sensors
(:mod:`.sensors`), assembled in :class:`~ocm.twin.plant.DigitalTwin` (:mod:`.plant`).
"""

from ocm.twin.mechanics import LoadSchedule, MechanicsParams
from ocm.twin.mismatch import MismatchParams
from ocm.twin.plant import DigitalTwin, TwinConfig
from ocm.twin.regulator import RegulatorParams
from ocm.twin.sensors import HallParams, ImuParams, SensorFaults

__all__ = ["DigitalTwin", "TwinConfig", "LoadSchedule", "MechanicsParams", "MismatchParams", "RegulatorParams",
           "HallParams", "ImuParams", "SensorFaults"]
