"""Continuum manipulator: kinematics, statics, FK/IK.

The package's main names, each imported on first use (``import ocm.robot`` loads nothing else):
:class:`Robot` with its results :class:`FKResult` and :class:`IKResult` (:mod:`ocm.robot.model`),
:class:`RobotConfig`, :func:`load_robot` and the built-in robots :data:`BUILTIN`
(:mod:`ocm.robot.config`), and the pressure sweep :func:`sweep` (:mod:`ocm.robot.workspace`).
"""

from __future__ import annotations

from ocm import lazy_attribute

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "Robot": "ocm.robot.model",
    "FKResult": "ocm.robot.model",
    "IKResult": "ocm.robot.model",
    "RobotConfig": "ocm.robot.config",
    "load_robot": "ocm.robot.config",
    "BUILTIN": "ocm.robot.config",
    "sweep": "ocm.robot.workspace",
}

__all__ = list(_LAZY)


def __getattr__(name: str):
    return lazy_attribute(__name__, _LAZY, name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
