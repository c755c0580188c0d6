"""Hardware-abstraction layer: sensor and actuator interfaces and their backends.

Backends: ``fake`` (in-package test double), ``sim`` (pybullet). Choose one
with ``make_hal(config)``, where ``config.type`` names it.
"""

from coopnav.hal.base import (
    ActuatorCommand,
    ActuatorLimits,
    HalError,
    Lifecycle,
    LinkLostError,
    NotActiveError,
    NotConfiguredError,
    ReadError,
    RobotHAL,
    SensorFrame,
    validate_frame,
)
from coopnav.hal.registry import backend_names, make_hal, register_backend

__all__ = [
    "ActuatorCommand",
    "ActuatorLimits",
    "HalError",
    "Lifecycle",
    "LinkLostError",
    "NotActiveError",
    "NotConfiguredError",
    "ReadError",
    "RobotHAL",
    "SensorFrame",
    "backend_names",
    "make_hal",
    "register_backend",
    "validate_frame",
]
