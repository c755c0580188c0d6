"""The pybullet backend. Importing this package imports pybullet."""

from coopnav.hal.sim.config_sim import SimDriveConfig, SimHALConfig, SimSensorConfig
from coopnav.hal.sim.sim import SimHAL

__all__ = ["SimDriveConfig", "SimHAL", "SimHALConfig", "SimSensorConfig"]
