"""The ``sim`` HAL backend: one robot of a pybullet world, through a port.

In a batch run the port is the world's ``PybulletTeamIO`` in the same
process; the clock is sim time.
"""

from __future__ import annotations

from typing import Protocol

from coopnav.hal.base import ActuatorCommand, ActuatorLimits, RobotHAL, SensorFrame
from coopnav.hal.sim.config_sim import SimHALConfig


class SimPort(Protocol):
    limits: ActuatorLimits

    def sense(self, index: int) -> SensorFrame: ...
    def actuate(self, index: int, cmd: ActuatorCommand) -> None: ...
    def clock(self) -> float: ...


class SimHAL(RobotHAL):
    def __init__(self, config: SimHALConfig, port: SimPort) -> None:
        super().__init__(port.limits)
        self.cfg = config
        self.port = port
        self.index = config.robot_id

    def now_s(self) -> float:
        return self.port.clock()

    def _read(self) -> SensorFrame:
        return self.port.sense(self.index)

    def _write(self, cmd: ActuatorCommand) -> None:
        self.port.actuate(self.index, cmd)
