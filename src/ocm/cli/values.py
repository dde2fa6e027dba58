"""Number options checked at the command line, so that a bad value is refused with its flag's
name before anything runs (the library would name its Python argument instead)."""

from __future__ import annotations

import math

import click


class NonNegative(click.ParamType):
    """A finite number >= 0 (``unit``: shown in the error, e.g. "kg")."""

    name = "number"

    def __init__(self, unit: str = ""):
        self.unit = unit

    def convert(self, value, param, ctx):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not (math.isfinite(x) and x >= 0):
            self.fail(f"{value}: must be a finite number >= 0{' ' + self.unit if self.unit else ''}", param, ctx)
        return x


class Positive(NonNegative):
    """A finite number > 0."""

    def convert(self, value, param, ctx):
        x = super().convert(value, param, ctx)
        if x == 0:
            self.fail(f"{value}: must be > 0{' ' + self.unit if self.unit else ''}", param, ctx)
        return x


#: A random seed: an integer >= 0 (numpy's generators refuse a negative one).
SEED = click.IntRange(min=0)
