"""Number options checked at the command line, so that a bad value is refused with its flag's
name before anything runs (the library would name its Python argument instead)."""

from __future__ import annotations

import math

import click


class NonNegative(click.ParamType):
    """A finite number >= 0 (``unit``: shown in the error, e.g. "kg")."""

    name = "number"
    bound = ">= 0"  # what the error says is allowed

    def __init__(self, unit: str = ""):
        self.unit = unit

    def allows(self, x: float) -> bool:
        return x >= 0

    def convert(self, value, param, ctx):
        try:
            x = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not (math.isfinite(x) and self.allows(x)):
            self.fail(f"{value}: must be a finite number {self.bound}{' ' + self.unit if self.unit else ''}",
                      param, ctx)
        return x


class Positive(NonNegative):
    """A finite number > 0."""

    bound = "> 0"

    def allows(self, x: float) -> bool:
        return x > 0


#: A random seed: an integer >= 0 (numpy's generators refuse a negative one).
SEED = click.IntRange(min=0)


def floats(text: str, flag: str, n: int | None = None) -> list[float]:
    """The comma-separated numbers of option ``flag`` (``n`` of them if given), every one finite;
    else a BadParameter naming the flag. An empty item ("1,,2", "1,") is an error, not skipped."""
    values = []
    for item in text.split(","):
        try:
            values.append(float(item))
        except ValueError:
            raise click.BadParameter(f"{text!r}: {item.strip()!r} is not a number (expected {n or 'some'} "
                                     "comma-separated numbers)", param_hint=flag) from None
    if n is not None and len(values) != n:
        raise click.BadParameter(f"{text!r}: expected {n} comma-separated numbers, got {len(values)}",
                                 param_hint=flag)
    if not all(math.isfinite(v) for v in values):
        raise click.BadParameter(f"{text!r}: every value must be a finite number (no nan or inf)", param_hint=flag)
    return values
