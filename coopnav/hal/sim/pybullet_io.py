"""Sensing and actuation of a team of simulated robots in one pybullet world.

All range and light rays of the team are cast in one ``rayTestBatch`` per
control step. Range rays see only obstacles (collision group 1), so the
team's own bodies never count; light rays are also blocked by the team's
bodies (the carried object occludes the light).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from coopnav.core.geometry import wrap
from coopnav.core.types import LightReading, RangeScan
from coopnav.hal.base import ActuatorCommand, ActuatorLimits, LinkLostError, SensorFrame
from coopnav.hal.sim.config_sim import SimDriveConfig, SimSensorConfig

GROUP_OBSTACLE = 1
GROUP_TEAM = 2
GROUP_GROUND = 4


@dataclass(frozen=True)
class RobotBody:
    """Handles of one robot body and where its sensors sit (robot body frame)."""

    body_id: int
    steer_joints: tuple[int, int]
    wheel_joints: tuple[int, int]
    wheel_radius_m: float
    sensor_offset_m: tuple[float, float, float]
    sensor_yaw_rad: float  # outward direction, relative to the robot's heading


class PybulletTeamIO:
    """Reads every robot's sensors once per step and applies their commands."""

    def __init__(
        self,
        client: int,
        robots: Sequence[RobotBody],
        light_position_m: tuple[float, float, float] | None,
        sensors: SimSensorConfig,
        drive: SimDriveConfig,
        clock: Callable[[], float],
        step_counter: Callable[[], int],
    ) -> None:
        self.client = client
        self.robots = list(robots)
        self.light = light_position_m
        self.sensors = sensors
        self.drive = drive
        self.clock = clock
        self._step_counter = step_counter
        self.limits = ActuatorLimits(
            math.radians(drive.steering_limit_deg), drive.max_drive_force_n
        )
        n = sensors.range_rays
        half = math.radians(sensors.range_fov_deg) / 2
        self.ray_angles = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
        self.failed: set[int] = set()
        self.connected = True
        self._cache_step = -1
        self._frames: list[SensorFrame] = []
        self.poses: list[tuple[float, float, float]] = []

    # -- sensing -----------------------------------------------------------
    def _cast(self) -> None:
        c = self.client
        n_rays = self.ray_angles.size
        froms, tos = [], []
        poses = []
        for rb in self.robots:
            pos, orn = pb.getBasePositionAndOrientation(rb.body_id, physicsClientId=c)
            yaw = pb.getEulerFromQuaternion(orn)[2]
            poses.append((pos[0], pos[1], yaw))
            cy, sy = math.cos(yaw), math.sin(yaw)
            ox, oy, oz = rb.sensor_offset_m
            sx = pos[0] + cy * ox - sy * oy
            sy_ = pos[1] + sy * ox + cy * oy
            sz = pos[2] + oz
            base = yaw + rb.sensor_yaw_rad
            r = self.sensors.range_m
            for a in self.ray_angles:
                froms.append((sx, sy_, sz))
                tos.append((sx + r * math.cos(base + a), sy_ + r * math.sin(base + a), sz))
        hits = pb.rayTestBatch(froms, tos, collisionFilterMask=GROUP_OBSTACLE, physicsClientId=c)
        light_hits = None
        if self.light is not None:
            lf, lt = [], []
            for k in range(len(self.robots)):
                lf.append(froms[k * n_rays])
                lt.append(self.light)
            light_hits = pb.rayTestBatch(
                lf, lt, collisionFilterMask=GROUP_OBSTACLE | GROUP_TEAM, physicsClientId=c
            )
        t = self.clock()
        frames = []
        fracs = (
            np.fromiter((h[2] if h[0] >= 0 else np.inf for h in hits), float, count=len(hits))
            * self.sensors.range_m
        )
        for k, rb in enumerate(self.robots):
            x, y, yaw = poses[k]
            ranges = fracs[k * n_rays : (k + 1) * n_rays]
            angles = self.ray_angles + rb.sensor_yaw_rad
            light = None
            if light_hits is not None and light_hits[k][0] < 0:
                sx, sy_, _ = froms[k * n_rays]
                dx, dy = self.light[0] - sx, self.light[1] - sy_
                dist = math.hypot(dx, dy)
                bearing = wrap(math.atan2(dy, dx) - yaw)
                off = abs(wrap(bearing - rb.sensor_yaw_rad))
                if (
                    off <= math.radians(self.sensors.light_fov_deg) / 2
                    and dist <= self.sensors.light_range_m
                ):
                    light = LightReading(bearing, 1.0 / (1.0 + (dist / 10.0) ** 2))
            frames.append(SensorFrame(t, RangeScan(angles, ranges), light, yaw, (x, y)))
        self._frames = frames
        self.poses = poses

    def sense(self, index: int) -> SensorFrame:
        if not self.connected:
            raise LinkLostError("the simulated world is gone")
        step = self._step_counter()
        if step != self._cache_step:
            self._cast()
            self._cache_step = step
        return self._frames[index]

    # -- actuation ---------------------------------------------------------
    def actuate(self, index: int, cmd: ActuatorCommand) -> None:
        if not self.connected:
            raise LinkLostError("the simulated world is gone")
        if index in self.failed:
            return
        rb = self.robots[index]
        c = self.client
        steer = cmd.steering_rad
        pb.setJointMotorControlArray(
            rb.body_id,
            list(rb.steer_joints),
            pb.POSITION_CONTROL,
            targetPositions=[steer, steer],
            forces=[5.0, 5.0],
            physicsClientId=c,
        )
        # A torque-limited motor: the drive command sets both the speed it
        # drives toward and the torque it may use, like a voltage on a DC motor.
        frac = cmd.drive_force_n / self.drive.max_drive_force_n
        omega = frac * self.drive.max_speed_mps / rb.wheel_radius_m
        torque = abs(cmd.drive_force_n) * rb.wheel_radius_m / 2.0
        if cmd.drive_force_n == 0.0:
            torque = self.drive.max_drive_force_n * rb.wheel_radius_m / 2.0  # hold: brake
        pb.setJointMotorControlArray(
            rb.body_id,
            list(rb.wheel_joints),
            pb.VELOCITY_CONTROL,
            targetVelocities=[omega, omega],
            forces=[torque, torque],
            physicsClientId=c,
        )

    def fail(self, index: int) -> None:
        """Hardware failure: steering free of control (held straight by friction), wheels drag."""
        rb = self.robots[index]
        c = self.client
        self.failed.add(index)
        pb.setJointMotorControlArray(
            rb.body_id,
            list(rb.steer_joints),
            pb.POSITION_CONTROL,
            targetPositions=[0.0, 0.0],
            forces=[5.0, 5.0],
            physicsClientId=c,
        )
        drag = self.drive.failed_brake_force_n * rb.wheel_radius_m / 2.0
        pb.setJointMotorControlArray(
            rb.body_id,
            list(rb.wheel_joints),
            pb.VELOCITY_CONTROL,
            targetVelocities=[0.0, 0.0],
            forces=[drag, drag],
            physicsClientId=c,
        )
