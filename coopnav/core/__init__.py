"""The pure algorithm: no I/O, no simulator, no network, no clock.

Import what you need from the submodules; the most used names are here.
"""

from coopnav.core.config import ConfigError, ControllerConfig, load_config
from coopnav.core.controller import RobotController
from coopnav.core.types import (
    ControlOutput,
    DriveCommand,
    LightReading,
    MotionState,
    Mounting,
    NeighbourState,
    ObstacleEstimate,
    Perception,
    RangeScan,
)

__all__ = [
    "ConfigError",
    "ControlOutput",
    "ControllerConfig",
    "DriveCommand",
    "LightReading",
    "MotionState",
    "Mounting",
    "NeighbourState",
    "ObstacleEstimate",
    "Perception",
    "RangeScan",
    "RobotController",
    "load_config",
]
