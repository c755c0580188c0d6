"""Sensing and actuation of a team of simulated robots in one pybullet world.

All range rays of the team are cast in one ``rayTestBatch`` per sensor
update, the light rays in a second one. Range rays see only obstacles
(collision group 1), so the team's own bodies never count; light rays are
also blocked by the team's bodies (the carried object occludes the light).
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
    """Reads every robot's sensors once per control step and applies their commands."""

    def __init__(
        self,
        client: int,
        robots: Sequence[RobotBody],
        light_position_m: tuple[float, float, float] | None,
        sensors: SimSensorConfig,
        drive: SimDriveConfig,
        clock: Callable[[], float],
        step_counter: Callable[[], int],
        control_hz: float = 60.0,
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
        # Ray directions in each robot's body frame, (robots, rays).
        self._body_angles = np.array([self.ray_angles + rb.sensor_yaw_rad for rb in self.robots])
        self._offsets = np.array([rb.sensor_offset_m for rb in self.robots])
        self._range_every = max(1, round(control_hz / sensors.range_rate_hz))
        self._light_every = max(1, round(control_hz / sensors.light_rate_hz))
        self._light_step = -(10**9)
        self._lights: list[LightReading | None] = [None] * len(self.robots)
        self.failed: set[int] = set()
        self.connected = True
        self._cache_step = -1
        self._range_step = -(10**9)
        self._ranges = np.full(self._body_angles.shape, np.inf)
        self._scans = [
            RangeScan(self._body_angles[k], self._ranges[k]) for k in range(len(self.robots))
        ]
        self._frames: list[SensorFrame] = []
        self.poses: list[tuple[float, float, float]] = []

    # -- sensing -----------------------------------------------------------
    def _cast(self, step: int) -> None:
        c = self.client
        poses = []
        for rb in self.robots:
            pos, orn = pb.getBasePositionAndOrientation(rb.body_id, physicsClientId=c)
            poses.append((pos[0], pos[1], pos[2], pb.getEulerFromQuaternion(orn)[2]))
        p = np.array(poses)
        yaw = p[:, 3]
        cy, sy = np.cos(yaw), np.sin(yaw)
        ox, oy, oz = self._offsets[:, 0], self._offsets[:, 1], self._offsets[:, 2]
        sensor = np.stack(
            [p[:, 0] + cy * ox - sy * oy, p[:, 1] + sy * ox + cy * oy, p[:, 2] + oz], axis=1
        )
        if step - self._range_step >= self._range_every:
            self._range_step = step
            world = yaw[:, None] + self._body_angles
            r = self.sensors.range_m
            n_rays = world.shape[1]
            froms = np.repeat(sensor, n_rays, axis=0)
            tos = froms.copy()
            tos[:, 0] += r * np.cos(world).ravel()
            tos[:, 1] += r * np.sin(world).ravel()
            hits = pb.rayTestBatch(
                froms.tolist(), tos.tolist(), collisionFilterMask=GROUP_OBSTACLE, physicsClientId=c
            )
            frac = np.fromiter(
                (h[2] if h[0] >= 0 else np.inf for h in hits), float, count=len(hits)
            )
            self._ranges = (frac * r).reshape(world.shape)
            # One scan object per sensor update: readers can tell a new scan from the last.
            self._scans = [
                RangeScan(self._body_angles[k], self._ranges[k]) for k in range(len(self.robots))
            ]
        if self.light is not None and step - self._light_step >= self._light_every:
            self._light_step = step
            lights: list[LightReading | None] = [None] * len(self.robots)
            target = [self.light] * len(self.robots)
            hits = pb.rayTestBatch(
                sensor.tolist(),
                target,
                collisionFilterMask=GROUP_OBSTACLE | GROUP_TEAM,
                physicsClientId=c,
            )
            half_fov = math.radians(self.sensors.light_fov_deg) / 2
            for k, rb in enumerate(self.robots):
                if hits[k][0] >= 0:
                    continue  # occluded
                dx, dy = self.light[0] - sensor[k, 0], self.light[1] - sensor[k, 1]
                dist = math.hypot(dx, dy)
                bearing = wrap(math.atan2(dy, dx) - yaw[k])
                if (
                    abs(wrap(bearing - rb.sensor_yaw_rad)) <= half_fov
                    and dist <= self.sensors.light_range_m
                ):
                    lights[k] = LightReading(bearing, 1.0 / (1.0 + (dist / 10.0) ** 2))
            self._lights = lights
        lights = self._lights
        t = self.clock()
        self._frames = [
            SensorFrame(
                t,
                self._scans[k],
                lights[k],
                float(yaw[k]),
                (float(p[k, 0]), float(p[k, 1])),
            )
            for k in range(len(self.robots))
        ]
        self.poses = [
            (float(p[k, 0]), float(p[k, 1]), float(yaw[k])) for k in range(len(self.robots))
        ]

    def sense(self, index: int) -> SensorFrame:
        if not self.connected:
            raise LinkLostError("the simulated world is gone")
        step = self._step_counter()
        if step != self._cache_step:
            self._cast(step)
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
        """Hardware failure: steering held straight, wheels drag."""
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
