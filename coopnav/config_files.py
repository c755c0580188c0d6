"""Configuration files: a TOML or JSON file read into a pydantic model (the
controller's configuration, a HAL's, the agent's, the bridge's, an arena), every
error naming the file, the field and the problem; and the configurations that
ship with coopnav (``configs/``), found with or without a source checkout."""

from __future__ import annotations

import json
import logging
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel

from coopnav.core.config import DEPRECATED_SECTION, ControllerConfig
from coopnav.core.model import ConfigError, validate_model

M = TypeVar("M", bound=BaseModel)
log = logging.getLogger(__name__)

# The configurations that ship with coopnav: package data of an installed wheel, and
# ``configs/`` (a link to this folder) in a source checkout.
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
PAPER_CONFIG = CONFIG_DIR / "paper.toml"  # the paper's scheme and nothing else


def read_structured_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON file into a dict; ConfigError names the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte {exc.start}): is it the right file?"
        ) from None
    try:
        data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(
            f"{p}: not valid {p.suffix.lstrip('.').upper() or 'JSON'}: {exc}"
        ) from exc
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: (top level): expected a table/object, got {type(data).__name__}")
    return data


def load_model(model: type[M], path: str | Path) -> M:
    """Validate a file against a pydantic model; errors name the file and fields."""
    return validate_model(model, read_structured_file(path), str(path))


def load_config(path: str | Path | None) -> ControllerConfig:
    """Load a controller configuration; ``None`` gives the defaults."""
    if path is None:
        return ControllerConfig()
    data = read_structured_file(path)
    if DEPRECATED_SECTION in data and "cooperative" not in data:
        log.warning(
            "%s: section [%s] is deprecated: call it [cooperative] (the cooperative "
            "transport behaviour's settings)",
            path,
            DEPRECATED_SECTION,
        )
    return validate_model(ControllerConfig, data, str(path))
