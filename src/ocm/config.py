"""Shared plumbing for validated configuration files (designs, robots, rigs).

Every configuration is a frozen pydantic model with SI keys that carry their unit
as a suffix (``L_m``, ``k_b_N_per_m``). Errors are re-raised as
:class:`ocm.errors.DesignError` with one line per problem naming the key, the value
and what is allowed.
"""

from __future__ import annotations

import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from ocm.errors import DesignError

M = TypeVar("M", bound=pydantic.BaseModel)


class Frozen(pydantic.BaseModel):
    """Base for configuration models: immutable, unknown keys rejected, NaN and inf refused,
    and strict types (pydantic strict mode): a bool or a string is never read as a number
    (``N = true``, ``N = "10"``, ``max_Pa = true`` are refused), a float is not an integer
    (``N = 10.0`` is refused; an integer is a valid float). Tuple-valued keys take TOML
    arrays (strict mode alone takes only Python tuples; :meth:`_arrays_to_tuples`)."""

    model_config = pydantic.ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False, strict=True)

    @pydantic.model_validator(mode="before")
    @classmethod
    def _arrays_to_tuples(cls, data: Any) -> Any:
        """A list given for a tuple-typed key becomes a tuple (its items stay strict)."""
        if not isinstance(data, dict):
            return data
        out = dict(data)
        for name, info in cls.model_fields.items():
            if isinstance(out.get(name), list) and typing.get_origin(info.annotation) is tuple:
                out[name] = tuple(out[name])
        return out


def format_validation_error(exc: pydantic.ValidationError, what: str) -> str:
    """One readable line per error: ``what: key = value: message`` (a check across keys, which
    pydantic reports at the top level as "Value error, ...": ``what: message``)."""
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key (allowed: see the documented keys)"
        elif err["type"] == "value_error":
            msg = msg.removeprefix("Value error, ")
        value = err.get("input")
        shown = "" if isinstance(value, dict) or not key else f" = {value!r}"
        lines.append(f"{what}: {key}{shown}: {msg}" if key else f"{what}: {msg}")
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
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise DesignError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise DesignError(f"{path}: is a directory, not a TOML file") from None
    except OSError as exc:
        raise DesignError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise DesignError(
            f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}); "
            f"TOML files must be UTF-8"
        ) from None
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path}: not valid TOML ({exc})") from None
    if section is not None:
        if section not in data:
            raise DesignError(f"{path}: missing table [{section}] (found: {', '.join(data) or 'none'})")
        data = data[section]
    return data


def builtin_or_path(source: str | Path, builtins: dict[str, Any], what: str) -> Any:
    """``builtins[source]`` if ``source`` names a built-in, else ``source`` as an existing
    :class:`Path`; a DesignError naming both choices otherwise (``what``: "design", "robot", ...)."""
    if str(source) in builtins:
        return builtins[str(source)]
    path = Path(source)
    if not path.exists():
        raise DesignError(f"{what} {source!r}: neither a built-in ({', '.join(builtins)}) nor an existing file")
    return path
