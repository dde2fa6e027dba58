"""Exceptions with messages that name what is wrong and what is allowed."""

from __future__ import annotations


class OcmError(Exception):
    """Base of every error ocm raises on purpose (the CLI prints it in one line)."""


class DesignError(OcmError, ValueError):
    """A design, robot or rig configuration value outside its allowed range."""


class RangeError(OcmError, ValueError):
    """An input (strain, pressure, angle, query) outside the feasible or tabulated range."""


class ConvergenceError(OcmError, RuntimeError):
    """A solver did not reach its tolerance; the message gives the residual."""


class DataError(OcmError, ValueError):
    """A malformed data file: missing columns, bad units, NaN rows, corrupt or stale file."""


class SafetyError(OcmError, RuntimeError):
    """A safety limit tripped or a device was lost; the plant has been vented."""
