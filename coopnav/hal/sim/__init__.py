"""The ``sim`` backend: a robot of a pybullet world, through a port.

Importing this package does not import pybullet: the in-process port that does
(``PybulletTeamIO``) lives in ``sim_harness``; the remote port
(``coopnav.hal.sim.remote``) reaches a world server over Zenoh.
"""

from coopnav.hal.sim.config_sim import SimDriveConfig, SimHALConfig, SimSensorConfig
from coopnav.hal.sim.sim import SimHAL, SimPort

__all__ = ["SimDriveConfig", "SimHAL", "SimHALConfig", "SimPort", "SimSensorConfig"]
