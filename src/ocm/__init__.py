"""ocm: model-based control of pneumatic origami cylinder modules (OCMs).

SI units inside (m, N, Pa, rad, kg, s); human units only at the edges (CLI, plots,
config keys that say so). See docs/architecture.md for what lives where.

The main entry points are reachable from here and imported on first use (``import ocm``
loads nothing else): :class:`Design` / :data:`PAPER` / :func:`load_design`, :class:`Actuator`,
:func:`build_lut` / :func:`load_lut` / :func:`default_lut`, :class:`Robot`, :class:`Stack`,
and the experiment runners (:func:`twin_setup`, :func:`run_experiment`, :func:`run_rom`,
:func:`run_trajectory`, :func:`run_points`, :func:`run_load_ramp`, :func:`run_all_experiments`).
"""

from __future__ import annotations

import importlib
import sys

__version__ = "0.1.0"

#: Bumped whenever a change alters the numbers the model produces; lookup tables
#: record it and refuse to load under another model version.
MODEL_VERSION = "1"

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "Design": "ocm.design",
    "PAPER": "ocm.design",
    "load_design": "ocm.design",
    "Actuator": "ocm.actuator",
    "ActuatorLUT": "ocm.lut",
    "LUTGrid": "ocm.lut",
    "build_lut": "ocm.lut",
    "load_lut": "ocm.lut",
    "default_lut": "ocm.lut",
    "Robot": "ocm.robot.model",
    "load_robot": "ocm.robot.config",
    "Stack": "ocm.stack",
    "twin_setup": "ocm.experiments",
    "run_experiment": "ocm.experiments",
    "run_rom": "ocm.experiments",
    "run_trajectory": "ocm.experiments",
    "run_points": "ocm.experiments",
    "run_load_ramp": "ocm.experiments",
    "run_all_experiments": "ocm.experiments",
}

__all__ = ["__version__", "MODEL_VERSION", *_LAZY]


def lazy_attribute(package: str, table: dict[str, str], name: str):
    """A package's ``__getattr__``: attribute ``name`` of ``package`` from the module ``table[name]``,
    imported on first use and kept (later look-ups skip the hook); AttributeError for other names."""
    module = table.get(name)
    if module is None:
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    setattr(sys.modules[package], name, value)
    return value


def __getattr__(name: str):
    return lazy_attribute(__name__, _LAZY, name)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
