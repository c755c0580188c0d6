"""The pybullet world: ground, obstacles, the payload and its robots.

Each robot is its own multibody (chassis, two steerable driven front wheels,
a passive caster), joined to the payload by a fixed constraint at the
payload's edge. Wheels are spheres; the caster is a frictionless sphere.
Collision groups keep the team from colliding with itself and let range
rays see only obstacles.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence

import numpy as np
import pybullet as pb
from pydantic import BaseModel, ConfigDict, Field, model_validator

from coopnav.hal.sim.config_sim import SimDriveConfig, SimSensorConfig
from sim_harness.world.arena import Arena
from sim_harness.world.collisions import CollisionEvent, Collisions
from sim_harness.world.pybullet_io import (
    GROUP_GROUND,
    GROUP_OBSTACLE,
    GROUP_TEAM,
    PybulletTeamIO,
    RobotBody,
)
from sim_harness.world.team import ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M, TeamLayout, team_layout

STEER_L, WHEEL_L, STEER_R, WHEEL_R, CASTER = range(5)
WHEEL_LINKS = (WHEEL_L, WHEEL_R, CASTER)
# Beyond the chassis: wheels stick out about 0.05 m; plus pybullet's contact margin.
CONTACT_REACH_MARGIN_M = 0.25
CANDIDATE_SLACK_M = 2.0
CHASSIS_HALF_HEIGHT_M = 0.03


class PhysicsConfig(BaseModel):
    """Simulation fidelity and the physical constants of the world."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    physics_hz: float = Field(240.0, gt=0.0, le=10000.0)
    control_hz: float = Field(60.0, gt=0.0, le=1000.0)
    solver_iterations: int = Field(10, ge=1, le=500)
    wheel_radius_m: float = Field(0.05, gt=0.0, le=0.5)
    chassis_mass_kg: float = Field(1.5, gt=0.0)
    wheel_mass_kg: float = Field(0.2, gt=0.0)
    payload_mass_kg: float = Field(3.0, gt=0.0, description="per 3 robots; grows with area")
    payload_thickness_m: float = Field(0.06, gt=0.0)
    wheel_friction: float = Field(1.0, ge=0.0)
    obstacle_mass_kg: float = Field(40.0, gt=0.0)
    obstacle_height_m: float = Field(0.5, gt=0.0)
    obstacle_friction: float = Field(0.6, ge=0.0)
    displaced_m: float = Field(0.02, gt=0.0, description="an obstacle moved this far is displaced")

    @model_validator(mode="after")
    def _whole_substeps(self) -> PhysicsConfig:
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"the control period must be a whole number of physics steps: physics_hz "
                f"{self.physics_hz} / control_hz {self.control_hz} = {ratio:g}"
            )
        return self

    @property
    def substeps(self) -> int:
        return round(self.physics_hz / self.control_hz)


class World:
    """One team in one arena. ``step()`` advances one control period."""

    def __init__(
        self,
        arena: Arena,
        goal_index: int,
        n_robots: int,
        physics: PhysicsConfig | None = None,
        sensors: SimSensorConfig | None = None,
        drive: SimDriveConfig | None = None,
        gui: bool = False,
    ) -> None:
        self.arena = arena
        self.goal_index = goal_index
        self.goal = arena.goal(goal_index)
        self.physics = physics or PhysicsConfig()
        self.sensors = sensors or SimSensorConfig()
        self.drive = drive or SimDriveConfig()
        self.layout: TeamLayout = team_layout(n_robots)
        if gui and not os.environ.get("DISPLAY"):
            raise RuntimeError("--gui needs a display (DISPLAY is not set); run without it")
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        self.t_s = 0.0
        self.steps = 0
        # Wall time spent in pybullet's stepping and in the collision bookkeeping.
        self.wall_s = {"physics": 0.0, "collisions": 0.0}
        self.collisions = Collisions()
        try:
            self._build()
        except Exception:
            pb.disconnect(self.client)
            raise
        light = arena.light_for(goal_index)
        self.io = PybulletTeamIO(
            self.client,
            self.robot_bodies,
            (light.x_m, light.y_m, light.z_m),
            self.sensors,
            self.drive,
            clock=lambda: self.t_s,
            step_counter=lambda: self.steps,
            control_hz=self.physics.control_hz,
            obstacles=[
                (bid, ob.x_m, ob.y_m, ob.radius_m)
                for bid, ob in zip(self.obstacle_ids, self.arena.obstacles, strict=True)
            ],
        )

    # -- construction ------------------------------------------------------
    def _build(self) -> None:
        c = self.client
        ph = self.physics
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / ph.physics_hz,
            numSolverIterations=ph.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.ground = pb.createMultiBody(0, plane, physicsClientId=c)
        pb.setCollisionFilterGroupMask(
            self.ground, -1, GROUP_GROUND, GROUP_OBSTACLE | GROUP_TEAM, physicsClientId=c
        )
        pb.changeDynamics(self.ground, -1, lateralFriction=1.0, physicsClientId=c)
        self.obstacle_ids: list[int] = []
        self.obstacle_start: list[tuple[float, float]] = []
        for ob in self.arena.obstacles:
            shape = pb.createCollisionShape(
                pb.GEOM_CYLINDER, radius=ob.radius_m, height=ph.obstacle_height_m, physicsClientId=c
            )
            vis = pb.createVisualShape(
                pb.GEOM_CYLINDER,
                radius=ob.radius_m,
                length=ph.obstacle_height_m,
                rgbaColor=[0.2, 0.2, 0.2, 1],
                physicsClientId=c,
            )
            bid = pb.createMultiBody(
                ph.obstacle_mass_kg * (ob.radius_m / 0.5) ** 2,
                shape,
                vis,
                [ob.x_m, ob.y_m, ph.obstacle_height_m / 2],
                physicsClientId=c,
            )
            pb.setCollisionFilterGroupMask(
                bid,
                -1,
                GROUP_OBSTACLE,
                GROUP_OBSTACLE | GROUP_TEAM | GROUP_GROUND,
                physicsClientId=c,
            )
            # Resting obstacles sleep until touched: most of an arena costs nothing.
            pb.changeDynamics(
                bid,
                -1,
                lateralFriction=ph.obstacle_friction,
                activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING,
                physicsClientId=c,
            )
            self.obstacle_ids.append(bid)
            self.obstacle_start.append((ob.x_m, ob.y_m))
        self._obstacle_xyr = np.array(
            [[o.x_m, o.y_m, o.radius_m] for o in self.arena.obstacles], dtype=float
        ).reshape(-1, 3)
        self._build_team()

    def _build_team(self) -> None:
        """The payload, then each robot: its body, joined to the payload at its place."""
        c = self.client
        ph = self.physics
        lay = self.layout
        start = self.arena.start
        yaw0 = math.radians(start.yaw_deg)
        q0 = pb.getQuaternionFromEuler([0, 0, yaw0])
        chassis_z = ph.wheel_radius_m + 0.03
        payload_z = chassis_z + CHASSIS_HALF_HEIGHT_M + ph.payload_thickness_m / 2 + 0.005
        self.payload = self._payload_body([start.x_m, start.y_m, payload_z], q0)
        shapes = self._robot_shapes()
        self.robot_bodies: list[RobotBody] = []
        self.robot_ids: list[int] = []
        for place in lay.places:
            m = place.mounting
            cx = start.x_m + math.cos(yaw0) * m.x_m - math.sin(yaw0) * m.y_m
            cy = start.y_m + math.sin(yaw0) * m.x_m + math.cos(yaw0) * m.y_m
            body = self._robot_body(shapes, [cx, cy, chassis_z], q0)
            cid = pb.createConstraint(
                self.payload,
                -1,
                body,
                -1,
                pb.JOINT_FIXED,
                [0, 0, 0],
                parentFramePosition=[m.x_m, m.y_m, chassis_z - payload_z],
                childFramePosition=[0, 0, 0],
                physicsClientId=c,
            )
            pb.changeConstraint(cid, maxForce=1e5, physicsClientId=c)
            self.robot_bodies.append(self._robot_handles(body, place.outward_rad))
            self.robot_ids.append(body)
        self._team_link = {bid: k for k, bid in enumerate(self.robot_ids)}
        # Only obstacles within reach of some part of the team can touch it (the margin
        # covers the wheels below the chassis and pybullet's contact margin).
        self._contact_reach_m = lay.radius_m() + CONTACT_REACH_MARGIN_M
        self._candidates: list[int] = []
        self._candidates_at = (math.inf, math.inf)

    def _payload_body(self, position: list[float], orientation: Sequence[float]) -> int:
        """The carried box; its mass grows with the team (per 3 robots)."""
        c, ph, lay = self.client, self.physics, self.layout
        half = [lay.payload_length_m / 2, lay.payload_width_m / 2, ph.payload_thickness_m / 2]
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.8, 0.6, 0.2, 1], physicsClientId=c
        )
        body = pb.createMultiBody(
            ph.payload_mass_kg * max(1.0, lay.n / 3.0),
            shape,
            vis,
            position,
            orientation,
            physicsClientId=c,
        )
        pb.setCollisionFilterGroupMask(
            body, -1, GROUP_TEAM, GROUP_OBSTACLE | GROUP_GROUND, physicsClientId=c
        )
        return body

    def _robot_shapes(self) -> tuple[int, int, int]:
        """(chassis collision shape, chassis visual, wheel shape), shared by every robot."""
        c = self.client
        half = [ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M, CHASSIS_HALF_HEIGHT_M]
        chassis = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.1, 0.3, 0.8, 1], physicsClientId=c
        )
        wheel = pb.createCollisionShape(
            pb.GEOM_SPHERE, radius=self.physics.wheel_radius_m, physicsClientId=c
        )
        return chassis, vis, wheel

    def _robot_body(
        self, shapes: tuple[int, int, int], position: list[float], orientation: Sequence[float]
    ) -> int:
        """One robot: a chassis with two steerable driven front wheels and a caster."""
        c, ph = self.client, self.physics
        chassis, vis, wheel = shapes
        wx = ROBOT_HALF_LENGTH_M * 0.6
        wy = ROBOT_HALF_WIDTH_M + 0.005
        body = pb.createMultiBody(
            ph.chassis_mass_kg,
            chassis,
            vis,
            position,
            orientation,
            linkMasses=[0.05, ph.wheel_mass_kg, 0.05, ph.wheel_mass_kg, 0.1],
            linkCollisionShapeIndices=[-1, wheel, -1, wheel, wheel],
            linkVisualShapeIndices=[-1, -1, -1, -1, -1],
            linkPositions=[
                [wx, wy, -0.03],
                [0, 0, 0],
                [wx, -wy, -0.03],
                [0, 0, 0],
                [-wx, 0, -0.03],
            ],
            linkOrientations=[[0, 0, 0, 1]] * 5,
            linkInertialFramePositions=[[0, 0, 0]] * 5,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 5,
            linkParentIndices=[0, 1, 0, 3, 0],
            linkJointTypes=[
                pb.JOINT_REVOLUTE,
                pb.JOINT_REVOLUTE,
                pb.JOINT_REVOLUTE,
                pb.JOINT_REVOLUTE,
                pb.JOINT_FIXED,
            ],
            linkJointAxis=[[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]],
            physicsClientId=c,
        )
        for link in (-1, *range(5)):
            pb.setCollisionFilterGroupMask(
                body, link, GROUP_TEAM, GROUP_OBSTACLE | GROUP_GROUND, physicsClientId=c
            )
        for link in (WHEEL_L, WHEEL_R):
            pb.changeDynamics(
                body,
                link,
                lateralFriction=ph.wheel_friction,
                spinningFriction=0.0,
                rollingFriction=0.0,
                physicsClientId=c,
            )
        pb.changeDynamics(
            body,
            CASTER,
            lateralFriction=0.0,
            spinningFriction=0.0,
            rollingFriction=0.0,
            physicsClientId=c,
        )
        return body

    def _robot_handles(self, body: int, outward_rad: float) -> RobotBody:
        """The joints the drive uses and where the sensors sit (facing outward)."""
        return RobotBody(
            body_id=body,
            steer_joints=(STEER_L, STEER_R),
            wheel_joints=(WHEEL_L, WHEEL_R),
            wheel_radius_m=self.physics.wheel_radius_m,
            sensor_offset_m=(
                math.cos(outward_rad) * (ROBOT_HALF_LENGTH_M + 0.01),
                math.sin(outward_rad) * (ROBOT_HALF_WIDTH_M + 0.01),
                0.0,
            ),
            sensor_yaw_rad=outward_rad,
        )

    # -- stepping ----------------------------------------------------------
    def step(self) -> None:
        """One control period of physics, then the collision bookkeeping."""
        self.step_physics()
        t0 = time.perf_counter()
        self._check_collisions()
        self.wall_s["collisions"] += time.perf_counter() - t0

    def step_physics(self) -> None:
        """One control period of pybullet stepping alone (no collision bookkeeping)."""
        c = self.client
        t0 = time.perf_counter()
        for _ in range(self.physics.substeps):
            pb.stepSimulation(physicsClientId=c)
        self.wall_s["physics"] += time.perf_counter() - t0
        self.steps += 1
        self.t_s = self.steps / self.physics.control_hz

    def payload_pose(self) -> tuple[float, float, float]:
        pos, orn = pb.getBasePositionAndOrientation(self.payload, physicsClientId=self.client)
        return pos[0], pos[1], pb.getEulerFromQuaternion(orn)[2]

    def payload_velocity(self) -> tuple[float, float]:
        v, _ = pb.getBaseVelocity(self.payload, physicsClientId=self.client)
        return v[0], v[1]

    def robot_velocity(self, index: int) -> tuple[float, float]:
        v, _ = pb.getBaseVelocity(self.robot_ids[index], physicsClientId=self.client)
        return v[0], v[1]

    def distance_to_goal(self, x_m: float, y_m: float) -> float:
        """Distance from a payload position (e.g. ``payload_pose()``) to the goal."""
        return math.hypot(self.goal.x_m - x_m, self.goal.y_m - y_m)

    def _check_collisions(self) -> None:
        c = self.client
        px, py, _ = self.payload_pose()
        touching: set[int] = set()
        xyr = self._obstacle_xyr
        reach = self._contact_reach_m
        # Candidates within reach plus a slack, refreshed when the team has moved half
        # the slack (checked one by one in between: a handful instead of every obstacle).
        ax, ay = self._candidates_at
        if math.hypot(px - ax, py - ay) > CANDIDATE_SLACK_M / 2 and xyr.size:
            d = np.hypot(xyr[:, 0] - px, xyr[:, 1] - py)
            self._candidates = np.nonzero(d <= reach + CANDIDATE_SLACK_M + xyr[:, 2])[0].tolist()
            self._candidates_at = (px, py)
        for k in self._candidates:
            ox, oy, r = xyr[k].tolist()
            if math.hypot(ox - px, oy - py) > reach + r:
                continue
            bid = self.obstacle_ids[k]
            contacts = pb.getContactPoints(bodyA=bid, physicsClientId=c)
            payload_hit = chassis_hit = False
            robots: set[int] = set()
            for cp in contacts:
                other, link = cp[2], cp[4]
                if other == self.payload:
                    payload_hit = True
                elif other in self._team_link:
                    robots.add(self._team_link[other])
                    if link not in WHEEL_LINKS:
                        chassis_hit = True
            if not (payload_hit or robots):
                continue
            touching.add(k)
            self.collisions.touch(k, self.t_s, robots, payload_hit, chassis_hit, self._displaced(k))
        self.collisions.settle(self.t_s, touching, self._displaced)

    def _displaced(self, k: int) -> bool:
        pos, _ = pb.getBasePositionAndOrientation(self.obstacle_ids[k], physicsClientId=self.client)
        # Follow an obstacle the team touches: one pushed along stays within reach.
        self._obstacle_xyr[k, 0], self._obstacle_xyr[k, 1] = pos[0], pos[1]
        sx, sy = self.obstacle_start[k]
        return math.hypot(pos[0] - sx, pos[1] - sy) > self.physics.displaced_m

    @property
    def events(self) -> list[CollisionEvent]:
        """Every collision so far, in the order they began (sim_harness.world.collisions)."""
        return self.collisions.events

    def collision_counts(self) -> dict[str, int]:
        return self.collisions.counts()

    def close(self) -> None:
        if self.io.connected:
            self.io.connected = False
            pb.disconnect(self.client)
