"""Shared plumbing for validated configuration files (designs, robots, rigs).

Every configuration is a frozen pydantic model with SI keys that carry their unit
as a suffix (``L_m``, ``k_b_N_per_m``). Errors are re-raised as
:class:`ocm.errors.DesignError` with one line per problem naming the key, the value
and what is allowed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from ocm.errors import DesignError

M = TypeVar("M", bound=pydantic.BaseModel)


class Frozen(pydantic.BaseModel):
    """Base for configuration models: immutable, unknown keys rejected, NaN and inf refused."""

    model_config = pydantic.ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


def format_validation_error(exc: pydantic.ValidationError, what: str) -> str:
    """One readable line per error: ``what: key = value: message``."""
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key (allowed: see the documented keys)"
        value = err.get("input")
        shown = "" if isinstance(value, dict) else f" = {value!r}"
        lines.append(f"{what}: {key}{shown}: {msg}")
    return "\n".join(lines)


def build(model: type[M], data: dict[str, Any], what: str) -> M:
    """Validate ``data`` into ``model``; raise DesignError with readable lines."""
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        allowed = ", ".join(model.model_fields)
        text = format_validation_error(exc, what)
        if "unknown key" in text:
            text += f"\n{what}: allowed keys are {allowed}"
        raise DesignError(text) from None


def read_toml(path: str | Path, section: str | None = None) -> dict[str, Any]:
    """Read a TOML file (optionally one table of it) with a clear error if unreadable."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise DesignError(f"{path}: file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: not valid TOML ({exc})") from None
    if section is not None:
        if section not in data:
            raise DesignError(f"{path}: missing table [{section}] (found: {', '.join(data) or 'none'})")
        data = data[section]
    return data
