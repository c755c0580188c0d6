"""Dotted-field access to a controller configuration: read one field, or replace some
and validate the result (sweeps, tuning studies, bench variants)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import BaseModel

from coopnav.core.config import ControllerConfig
from coopnav.core.model import ConfigError, validate_model


def field_value(config: BaseModel, path: str) -> Any:
    """The value of a dotted field (``negotiation.beta``) of a configuration; a
    ConfigError names an unknown field (with the section's fields, and the nearest
    name) or a section given where a value belongs."""
    import difflib

    node: Any = config.model_dump()
    parts = path.split(".")
    if not path or any(not p for p in parts):
        raise ConfigError(f"{path!r}: not a field name (sections and fields joined by dots)")
    for k, part in enumerate(parts):
        where = ".".join(parts[:k]) or "the configuration"
        if not isinstance(node, dict):
            raise ConfigError(f"{path}: {where} is a value, it has no field {part!r}")
        if part not in node:
            near = difflib.get_close_matches(part, [str(n) for n in node], n=1)
            hint = f"; did you mean {'.'.join([*parts[:k], near[0]])}?" if near else ""
            raise ConfigError(
                f"{path}: unknown field {part!r} in {where} (it has: "
                f"{', '.join(str(n) for n in node)}){hint}"
            )
        node = node[part]
    if isinstance(node, dict):
        raise ConfigError(
            f"{path} is a section, not a value; give one of its fields: {', '.join(node)}"
        )
    return node


def with_overrides(
    config: ControllerConfig, overrides: Mapping[str, Any], source: str = "overrides"
) -> ControllerConfig:
    """``config`` with dotted fields replaced (``{"negotiation.beta": 0.1}``), validated
    as a whole; a ConfigError names ``source``, the field and the problem."""
    if not overrides:
        return config
    data = config.model_dump()
    for path, value in overrides.items():
        field_value(config, path)  # an unknown field is named before the values are checked
        node = data
        *sections, leaf = path.split(".")
        for part in sections:
            node = node[part]
        node[leaf] = value
    return validate_model(ControllerConfig, data, source)
