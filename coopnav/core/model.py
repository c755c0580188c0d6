"""What every configuration model shares: the base model (unknown fields are errors,
values frozen), the error that names the source, the field and the problem, and
validating data against a model with such errors."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A configuration file or value is invalid. The message names file, field and problem."""


class ConfigModel(BaseModel):
    """A configuration section: unknown fields are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def format_validation_error(
    source: str, err: ValidationError, given_by: Mapping[str, str] | None = None
) -> str:
    """One line per problem: ``source: field.path: message``. ``given_by``: top-level
    fields that another source set (a command-line option), named instead of ``source``."""
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"].removeprefix("Value error, ")
        top = str(e["loc"][0]) if e["loc"] else ""
        if given_by and top in given_by:
            lines.append(f"{given_by[top]}: {msg}")
        else:
            lines.append(f"{source}: {loc}: {msg}")
    return "\n".join(lines)


def validate_model(
    model: type[M], data: Any, source: str, given_by: Mapping[str, str] | None = None
) -> M:
    """Validate ``data`` against a pydantic model; ConfigError names ``source`` (or, for a
    field in ``given_by``, what set it) and the fields."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc, given_by)) from None
