"""The ``sim`` HAL backend: one robot of a pybullet world, through a port.

The port is the interface between the backend and the world that owns the
physics (``SimPort``). Two implement it: in a batch run, the harness's
``PybulletTeamIO`` in the same process (``sim_harness.world.pybullet_io``, which
imports pybullet); in one process per robot, ``coopnav.hal.sim.remote.WorldLink``
over Zenoh to the world server. The clock is sim time either way, as this
robot's own clock sees it: ``clock_offset_s`` and ``clock_drift_ppm`` make it
a clock that started elsewhere and runs at its own rate, as every robot's
does (no robot compares another's clock with its own).
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

from coopnav.hal.base import ActuatorCommand, ActuatorLimits, RobotHAL, SensorFrame
from coopnav.hal.sim.config_sim import SimHALConfig


class SimPort(Protocol):
    """A world's robots, by index: their limits, sensors, actuators and the sim clock."""

    limits: ActuatorLimits
    range_reach_m: float | None  # the range sensor's reach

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
        super().__init__(port.limits, port.range_reach_m)
        self.cfg = config
        self.port = port
        self.index = config.robot_id
        self._rate = 1.0 + config.clock_drift_ppm * 1e-6
        self._offset_s = config.clock_offset_s

    def _configure(self) -> None:
        if isinstance(self.port, ConnectingPort):
            self.port.wait_ready(self.cfg.connect_timeout_s)
        self.limits = self.port.limits  # as the world's drive settings say
        self.range_reach_m = self.port.range_reach_m

    def _own_clock(self, sim_s: float) -> float:
        return self._offset_s + self._rate * sim_s

    def now_s(self) -> float:
        return self._own_clock(self.port.clock())

    def _read(self) -> SensorFrame:
        frame = self.port.sense(self.index)
        if self._offset_s == 0.0 and self._rate == 1.0:
            return frame
        return dataclasses.replace(frame, stamp_s=self._own_clock(frame.stamp_s))

    def _write(self, cmd: ActuatorCommand) -> None:
        self.port.actuate(self.index, cmd)
