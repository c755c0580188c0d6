"""Sensing and actuation of a team of simulated robots in one pybullet world.

All range rays of the team are cast together once per sensor update. Range
rays see only obstacles (collision group 1), so the team's own bodies never
count: by default they are intersected analytically with the circles of the
upright cylindrical obstacles near the team, at their current poses (exact,
and several times cheaper than pybullet's ray test against convex shapes);
``range_casting = "pybullet"`` uses one ``rayTestBatch`` instead. The light
rays are one ``rayTestBatch``, also blocked by the team's bodies (the
carried object occludes the light).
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
        obstacles: Sequence[tuple[int, float, float, float]] = (),
    ) -> None:
        """``obstacles``: (body id, x, y, radius) of the upright cylinders range rays see."""
        self.client = client
        self._obst_ids = [o[0] for o in obstacles]
        self._obst_xy = np.array([[o[1], o[2]] for o in obstacles], dtype=float).reshape(-1, 2)
        self._obst_r = np.array([o[3] for o in obstacles], dtype=float)
        self._obst_r_max = float(self._obst_r.max()) if obstacles else 0.0
        self.robots = list(robots)
        self.light = light_position_m
        self.sensors = sensors
        self.drive = drive
        self.clock = clock
        self._step_counter = step_counter
        self.limits = ActuatorLimits(
            math.radians(drive.steering_limit_deg), drive.max_drive_force_n
        )
        self.range_reach_m: float | None = sensors.range_m
        n = sensors.range_rays
        half = math.radians(sensors.range_fov_deg) / 2
        self.ray_angles = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
        # Ray directions in each robot's body frame, (robots, rays).
        self._body_angles = np.array([self.ray_angles + rb.sensor_yaw_rad for rb in self.robots])
        self._range_every = max(1, round(control_hz / sensors.range_rate_hz))
        self._light_every = max(1, round(control_hz / sensors.light_rate_hz))
        self._light_step = -(10**9)
        self._lights: list[LightReading | None] = [None] * len(self.robots)
        self.failed: set[int] = set()
        self._applied: dict[int, tuple[float, float]] = {}  # last (steering, drive) sent
        self.connected = True
        self._cache_step = -1
        self._range_step = -(10**9)
        self._ranges = np.full(self._body_angles.shape, np.inf)
        self._scans = [
            RangeScan(self._body_angles[k], self._ranges[k]) for k in range(len(self.robots))
        ]
        self._frames: list[SensorFrame] = []
        self.poses: list[tuple[float, float, float]] = []

    @property
    def scan_ranges(self) -> np.ndarray:
        """Every robot's last range scan as cast (robots, rays), before any sensor noise;
        inf where a ray hit nothing within reach. Its rays are ``ray_angles`` about each
        robot's sensor direction."""
        return self._ranges

    @property
    def scan_step(self) -> int:
        """The control step the last range scan was cast at."""
        return self._range_step

    # -- sensing -----------------------------------------------------------
    def _cast(self, step: int) -> None:
        c = self.client
        get_pose, euler = pb.getBasePositionAndOrientation, pb.getEulerFromQuaternion
        poses: list[tuple[float, float, float]] = []
        sensor: list[tuple[float, float, float]] = []
        # Plain floats for the poses: a handful of robots is cheaper in Python than in numpy.
        for rb in self.robots:
            pos, orn = get_pose(rb.body_id, physicsClientId=c)
            yaw = euler(orn)[2]
            cy, sy = math.cos(yaw), math.sin(yaw)
            ox, oy, oz = rb.sensor_offset_m
            poses.append((pos[0], pos[1], yaw))
            sensor.append((pos[0] + cy * ox - sy * oy, pos[1] + sy * ox + cy * oy, pos[2] + oz))
        if step - self._range_step >= self._range_every:
            self._range_step = step
            yaws = np.array([p[2] for p in poses])
            world = yaws[:, None] + self._body_angles
            if self.sensors.range_casting == "analytic":
                self._ranges = self._cast_circles(sensor, world)
            else:
                self._ranges = self._cast_pybullet(np.array(sensor), world)
            # One scan object per sensor update: readers can tell a new scan from the last.
            self._scans = [
                RangeScan(self._body_angles[k], self._ranges[k]) for k in range(len(self.robots))
            ]
        self._cast_light(step, sensor, poses)
        lights, scans = self._lights, self._scans
        t = self.clock()
        self._frames = [
            SensorFrame(t, scans[k], lights[k], p[2], (p[0], p[1])) for k, p in enumerate(poses)
        ]
        self.poses = poses

    def _cast_pybullet(self, sensor: np.ndarray, world: np.ndarray) -> np.ndarray:
        c = self.client
        r = self.sensors.range_m
        n_rays = world.shape[1]

        froms = np.repeat(sensor, n_rays, axis=0)
        tos = froms.copy()
        tos[:, 0] += r * np.cos(world).ravel()
        tos[:, 1] += r * np.sin(world).ravel()
        hits = pb.rayTestBatch(
            froms.tolist(), tos.tolist(), collisionFilterMask=GROUP_OBSTACLE, physicsClientId=c
        )
        frac = np.fromiter((h[2] if h[0] >= 0 else np.inf for h in hits), float, count=len(hits))
        return (frac * r).reshape(world.shape)

    def _cast_circles(
        self, sensor: list[tuple[float, float, float]], world: np.ndarray
    ) -> np.ndarray:
        """Ranges of horizontal rays to the nearest obstacle circle (inf: nothing in reach)."""
        r_max = self.sensors.range_m
        out = np.full(world.shape, np.inf)
        if not self._obst_ids:
            return out
        n = len(sensor)
        mx = sum(p[0] for p in sensor) / n
        my = sum(p[1] for p in sensor) / n
        reach = (
            max(math.hypot(p[0] - mx, p[1] - my) for p in sensor) + r_max + self._obst_r_max + 0.5
        )
        d = np.hypot(self._obst_xy[:, 0] - mx, self._obst_xy[:, 1] - my)
        near = np.nonzero(d <= reach)[0].tolist()
        if not near:
            return out
        c = self.client
        # Obstacles near the team may have been pushed: use their poses now. Far ones
        # cannot have moved (nothing touched them) since they were last near.
        for i in near:
            pos, _ = pb.getBasePositionAndOrientation(self._obst_ids[i], physicsClientId=c)
            self._obst_xy[i, 0], self._obst_xy[i, 1] = pos[0], pos[1]
        # Few rays meet an obstacle (a sensor usually has none or one within range):
        # plain floats beat numpy on arrays this small.
        circles = [(self._obst_xy[i, 0], self._obst_xy[i, 1], self._obst_r[i]) for i in near]
        sqrt = math.sqrt
        for k, (sx, sy, _) in enumerate(sensor):
            mine = []
            for cx, cy, r in circles:
                fx, fy = sx - cx, sy - cy
                f2 = fx * fx + fy * fy
                if f2 <= (r_max + r) ** 2:
                    mine.append((fx, fy, f2 - r * r))
            if not mine:
                continue
            if any(cc <= 0.0 for _, _, cc in mine):
                out[k] = 0.0  # a sensor inside an obstacle reads zero
                continue
            row = [math.inf] * world.shape[1]
            for j, a in enumerate(world[k].tolist()):
                dx, dy = math.cos(a), math.sin(a)
                best = math.inf
                for fx, fy, cc in mine:
                    b = fx * dx + fy * dy
                    disc = b * b - cc
                    if disc >= 0.0:
                        t = -b - sqrt(disc)
                        if 0.0 <= t < best:
                            best = t
                if best <= r_max:
                    row[j] = best
            out[k] = row
        return out

    def _cast_light(
        self,
        step: int,
        sensor: list[tuple[float, float, float]],
        poses: list[tuple[float, float, float]],
    ) -> None:
        """Bearing and intensity for each robot whose sensor faces the light, within
        range, if nothing (an obstacle or the team itself) blocks the line of sight."""
        if self.light is None or step - self._light_step < self._light_every:
            return
        self._light_step = step
        lx, ly, _ = self.light
        half_fov = math.radians(self.sensors.light_fov_deg) / 2
        lights: list[LightReading | None] = [None] * len(self.robots)
        candidates = []
        for k, rb in enumerate(self.robots):
            dx, dy = lx - sensor[k][0], ly - sensor[k][1]
            dist = math.hypot(dx, dy)
            bearing = wrap(math.atan2(dy, dx) - poses[k][2])
            if (
                abs(wrap(bearing - rb.sensor_yaw_rad)) <= half_fov
                and dist <= self.sensors.light_range_m
            ):
                candidates.append((k, bearing, dist))
        if candidates:
            # Only the robots that could see it cast a line-of-sight ray.
            hits = pb.rayTestBatch(
                [sensor[k] for k, _, _ in candidates],
                [self.light] * len(candidates),
                collisionFilterMask=GROUP_OBSTACLE | GROUP_TEAM,
                physicsClientId=self.client,
            )
            for (k, bearing, dist), hit in zip(candidates, hits, strict=True):
                if hit[0] < 0:  # nothing in the way
                    lights[k] = LightReading(bearing, 1.0 / (1.0 + (dist / 10.0) ** 2))
        self._lights = lights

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
        last = self._applied.get(index)
        # The motors keep their targets: send only what changed (a saturated or
        # held steering angle, a steady stop).
        if last is None or last[0] != steer:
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
        drive = cmd.drive_force_n
        if last is None or last[1] != drive:
            frac = drive / self.drive.max_drive_force_n
            omega = frac * self.drive.max_speed_mps / rb.wheel_radius_m
            torque = abs(drive) * rb.wheel_radius_m / 2.0
            if drive == 0.0:
                torque = self.drive.max_drive_force_n * rb.wheel_radius_m / 2.0  # hold: brake
            pb.setJointMotorControlArray(
                rb.body_id,
                list(rb.wheel_joints),
                pb.VELOCITY_CONTROL,
                targetVelocities=[omega, omega],
                forces=[torque, torque],
                physicsClientId=c,
            )
        self._applied[index] = (steer, drive)

    def fail(self, index: int) -> None:
        """Hardware failure: steering held straight, wheels drag."""
        rb = self.robots[index]
        c = self.client
        self.failed.add(index)
        self._applied.pop(index, None)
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
