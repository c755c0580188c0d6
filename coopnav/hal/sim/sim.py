"""The ``sim`` HAL backend: one robot of a pybullet world, through a port.

The port is the interface between the backend and the world that owns the
physics (``SimPort``). Two implement it: in a batch run, the harness's
``PybulletTeamIO`` in the same process (``sim_harness.pybullet_io``, which
imports pybullet); in one process per robot, ``coopnav.hal.sim.remote.WorldLink``
over Zenoh to the world server. The clock is sim time either way.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from coopnav.hal.base import ActuatorCommand, ActuatorLimits, RobotHAL, SensorFrame
from coopnav.hal.sim.config_sim import SimHALConfig


class SimPort(Protocol):
    """A world's robots, by index: their limits, sensors, actuators and the sim clock."""

    limits: ActuatorLimits

    def sense(self, index: int) -> SensorFrame: ...
    def actuate(self, index: int, cmd: ActuatorCommand) -> None: ...
    def clock(self) -> float: ...


@runtime_checkable
class ConnectingPort(SimPort, Protocol):
    """A port whose world is elsewhere: ``wait_ready`` blocks until it answers and
    learns the robot's limits (the remote port)."""

    def wait_ready(self, timeout_s: float) -> object: ...


class SimHAL(RobotHAL):
    def __init__(self, config: SimHALConfig, port: SimPort) -> None:
        super().__init__(port.limits)
        self.cfg = config
        self.port = port
        self.index = config.robot_id

    def _configure(self) -> None:
        if isinstance(self.port, ConnectingPort):
            self.port.wait_ready(self.cfg.connect_timeout_s)
        self.limits = self.port.limits  # as the world's drive settings say

    def now_s(self) -> float:
        return self.port.clock()

    def _read(self) -> SensorFrame:
        return self.port.sense(self.index)

    def _write(self, cmd: ActuatorCommand) -> None:
        self.port.actuate(self.index, cmd)
