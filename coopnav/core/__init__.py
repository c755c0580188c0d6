"""The pure algorithm: no I/O, no simulator, no network, no clock. Nothing here opens
a file (the layout test checks); a configuration file is read by
coopnav.config_files.

Import what you need from the submodules; the most used names are here.
"""

from coopnav.core.config import ControllerConfig
from coopnav.core.controller import RobotController
from coopnav.core.model import ConfigError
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
]
