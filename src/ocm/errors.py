"""Exceptions with messages that name what is wrong and what is allowed.

A message may end with a *remedy* that names a Python argument (``Pass clamp=True ...``).
Such an error carries ``remedy = (argument, text)``: ``str(err)`` is the message followed by
the Python text, and the command line, which has flags instead of arguments, prints the
message followed by its own wording for that argument (:data:`ocm.cli.REMEDIES`).
"""

from __future__ import annotations

import contextlib


class OcmError(Exception):
    """Base of every error ocm raises on purpose (the CLI prints it in one line).

    ``remedy``: optional ``(argument, text)``, the Python argument that would avoid the error
    and a sentence saying so in Python terms, appended to the message as "; text"."""

    def __init__(self, message: str = "", remedy: tuple[str, str] | None = None):
        super().__init__(f"{message}; {remedy[1]}" if remedy else message)
        self.message = message
        self.remedy = remedy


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


def renamed(message: str, names: dict[str, str]) -> str:
    """``message`` with every whole-word occurrence of a key of ``names`` replaced by its value: an
    error raised in one vocabulary (a dataclass field, a config key) retold in the words the user
    wrote (a sweep axis, a command-line flag)."""
    if not names:
        return message
    import re

    return re.sub(r"\b(" + "|".join(map(re.escape, names)) + r")\b", lambda found: names[found[1]], message)


@contextlib.contextmanager
def retold(names: dict[str, str], catch: type[OcmError] = OcmError):
    """An error of type ``catch`` raised inside the block, retold with :func:`renamed` in the words
    the user wrote (``names``: the library's name -> the user's), its type and remedy kept."""
    try:
        yield
    except catch as exc:
        raise type(exc)(renamed(exc.message, names), remedy=exc.remedy) from None
