"""Backends are chosen by a ``type`` name in configuration, imported lazily.

An optional SDK (pybullet, pymavlink) is imported only when its backend is used.
"""

from __future__ import annotations

import importlib
from typing import Any

from coopnav.hal.base import HalError, RobotHAL

_BACKENDS: dict[str, str] = {
    "fake": "coopnav.hal.fake.fake:FakeHAL",
    "sim": "coopnav.hal.sim.sim:SimHAL",
}


def register_backend(type_name: str, target: str) -> None:
    """Register ``"package.module:Class"`` under ``type_name``."""
    if ":" not in target:
        raise ValueError(f"backend target must look like 'module:Class', got {target!r}")
    _BACKENDS[type_name] = target


def backend_names() -> list[str]:
    return sorted(_BACKENDS)


def backend_class(type_name: str) -> type[RobotHAL]:
    try:
        target = _BACKENDS[type_name]
    except KeyError:
        raise HalError(
            f"unknown HAL backend type {type_name!r}; known: {', '.join(backend_names())}"
        ) from None
    module_name, _, cls_name = target.partition(":")
    module = importlib.import_module(module_name)
    return getattr(module, cls_name)


def make_hal(config: Any, **kwargs: Any) -> RobotHAL:
    """Build the backend named by ``config.type``; extra arguments go to its constructor."""
    return backend_class(config.type)(config, **kwargs)
