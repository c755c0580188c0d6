"""In-package test double: mirrors commands into state, with switches for faults.

The robot is a bicycle model: speed proportional to drive force, yaw rate
``v·tan(steering)/wheelbase``. Ranges are exact ray/circle intersections,
the light bearing is exact (no occlusion). The clock advances by
``period_s`` on every ``read()``, integrating the last command over it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from coopnav.core.geometry import wrap
from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import (
    ActuatorCommand,
    ActuatorLimits,
    LinkLostError,
    ReadError,
    RobotHAL,
    SensorFrame,
    mounting_of,
)
from coopnav.hal.fake.config_fake import FakeHALConfig
from coopnav.hal.registry import OpenRobot, RobotContext


@dataclass
class FakeFaults:
    """Switch any of these on at any time."""

    lost_feedback: bool = False  # reads raise LinkLostError
    failing_reads: bool = False  # reads raise ReadError
    nan_readings: bool = False  # ranges and heading are NaN
    stuck_sensor: bool = False  # readings stop changing (the last frame is repeated)
    failing_writes: bool = False  # commands raise LinkLostError


class FakeHAL(RobotHAL):
    def __init__(self, config: FakeHALConfig | None = None) -> None:
        cfg = config or FakeHALConfig()
        super().__init__(
            ActuatorLimits(math.radians(cfg.steering_limit_deg), cfg.max_drive_force_n),
            cfg.range_m,
        )
        self.cfg = cfg
        self.faults = FakeFaults()
        self.x_m, self.y_m = cfg.start_x_m, cfg.start_y_m
        self.yaw_rad = math.radians(cfg.start_yaw_deg)
        self.t_s = time.time() if cfg.clock == "wall" else 0.0
        self._wall_s: float | None = None
        # The latest commands written (a bounded history: an agent may run for days).
        self.applied: deque[ActuatorCommand] = deque(maxlen=10_000)
        self._angles = (
            np.linspace(-0.5, 0.5, cfg.rays) * math.radians(cfg.fov_deg)
            if cfg.rays > 1
            else np.zeros(1)
        )
        self._last_frame: SensorFrame | None = None
        self._cmd = ActuatorCommand.stop()

    def now_s(self) -> float:
        return self.t_s

    def _integrate(self, dt: float) -> None:
        v = self._cmd.drive_force_n * self.cfg.speed_per_newton_mps
        self.yaw_rad = wrap(
            self.yaw_rad + v * math.tan(self._cmd.steering_rad) / self.cfg.wheelbase_m * dt
        )
        self.x_m += v * math.cos(self.yaw_rad) * dt
        self.y_m += v * math.sin(self.yaw_rad) * dt

    def _ranges(self) -> np.ndarray:
        out = np.full(self._angles.shape, np.inf)
        for k, a in enumerate(self._angles):
            dx, dy = math.cos(self.yaw_rad + a), math.sin(self.yaw_rad + a)
            for ob in self.cfg.obstacles:
                fx, fy = self.x_m - ob.x_m, self.y_m - ob.y_m
                b = fx * dx + fy * dy
                c = fx * fx + fy * fy - ob.radius_m**2
                disc = b * b - c
                if disc >= 0.0:
                    t = -b - math.sqrt(disc)
                    if 0.0 <= t < min(out[k], self.cfg.range_m):
                        out[k] = t
        return out

    def _light(self) -> LightReading | None:
        if self.cfg.light_x_m is None or self.cfg.light_y_m is None:
            return None
        bearing = wrap(
            math.atan2(self.cfg.light_y_m - self.y_m, self.cfg.light_x_m - self.x_m) - self.yaw_rad
        )
        if abs(bearing) > math.radians(self.cfg.light_fov_deg) / 2:
            return None
        return LightReading(bearing, 1.0)

    def _read(self) -> SensorFrame:
        if self.faults.lost_feedback:
            raise LinkLostError("fake: feedback lost")
        if self.faults.failing_reads:
            raise ReadError("fake: sensor read failed")
        if self.cfg.clock == "wall":
            now = time.time()
            dt = self.cfg.period_s if self._wall_s is None else max(0.0, now - self._wall_s)
            self._wall_s = now
            self._integrate(dt)
            self.t_s = now
        else:
            self._integrate(self.cfg.period_s)
            self.t_s += self.cfg.period_s
        if self.faults.stuck_sensor and self._last_frame is not None:
            return self._last_frame
        ranges = self._ranges()
        yaw = self.yaw_rad
        if self.faults.nan_readings:
            ranges = np.full(ranges.shape, np.nan)
            yaw = math.nan
        frame = SensorFrame(
            self.t_s, RangeScan(self._angles, ranges), self._light(), yaw, (self.x_m, self.y_m)
        )
        self._last_frame = frame
        return frame

    def _write(self, cmd: ActuatorCommand) -> None:
        if self.faults.failing_writes:
            raise LinkLostError("fake: actuator link lost")
        self._cmd = cmd
        self.applied.append(cmd)


def open_robot(cfg: FakeHALConfig, ctx: RobotContext) -> OpenRobot:
    """The fake robot for one agent process, ticked by the agent at ``period_s``."""
    mounting = mounting_of(cfg.mounting, "--mounting")
    hal = FakeHAL(cfg)
    hal.configure()
    return OpenRobot(
        hal=hal,
        mounting=mounting,
        initial_heading_rad=math.radians(cfg.start_yaw_deg) - mounting.yaw_rad,
        paced=False,
        period_s=cfg.period_s,
    )
