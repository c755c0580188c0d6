"""What the scene draws, in Foxglove's schemas: the arena, the payload and the robots in
their frames, the transforms between them (``sim_harness.episode.scene`` logs them).

Frames: ``world``; ``payload`` (its centre, on the ground, turned with it); ``robot_K``
(robot K's centre and heading); ``robot_K/wheel_left`` and ``robot_K/wheel_right`` (its
front wheels, turned by the steering sent). Heights are the world's
(sim_harness.world.physics builds the bodies there).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence

from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from sim_harness.world.physics import CHASSIS_HALF_HEIGHT_M, World
from sim_harness.world.team import ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M

WORLD = "world"
PAYLOAD = "payload"
# Where the front wheels sit on a robot (as sim_harness.world.physics builds them).
WHEEL_X_M = ROBOT_HALF_LENGTH_M * 0.6
WHEEL_Y_M = ROBOT_HALF_WIDTH_M + 0.005
WHEELS = (("wheel_left", WHEEL_Y_M), ("wheel_right", -WHEEL_Y_M))
LIVE_ROBOT = (0.1, 0.3, 0.8)
FAILED_ROBOT = (0.85, 0.1, 0.1)
LIGHT = (1.0, 0.85, 0.0)


def robot_frame(k: int) -> str:
    return f"robot_{k}"


def stamp(t_s: float) -> Timestamp:
    sec = math.floor(t_s)
    return Timestamp(sec, min(999_999_999, round((t_s - sec) * 1e9)))


def yaw_quaternion(rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(rad / 2), w=math.cos(rad / 2))


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=yaw_quaternion(yaw))


def colour(rgb: Sequence[float], a: float = 1.0) -> Color:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def transform(
    t: Timestamp, parent: str, child: str, x: float, y: float, yaw: float
) -> FrameTransform:
    return FrameTransform(
        timestamp=t,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=x, y=y, z=0.0),
        rotation=yaw_quaternion(yaw),
    )


def relative_pose(
    parent: tuple[float, float, float], child: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``child``'s (x, y, yaw) in ``parent``'s frame, both given in the world's."""
    px, py, pyaw = parent
    c, s = math.cos(pyaw), math.sin(pyaw)
    dx, dy = child[0] - px, child[1] - py
    yaw = math.atan2(math.sin(child[2] - pyaw), math.cos(child[2] - pyaw))
    return c * dx + s * dy, -s * dx + c * dy, yaw


def upright_cylinder(
    x: float, y: float, radius_m: float, height_m: float, rgba: Color
) -> CylinderPrimitive:
    """A cylinder standing on the ground at (x, y)."""
    return CylinderPrimitive(
        pose=pose(x, y, height_m / 2),
        size=Vector3(x=2 * radius_m, y=2 * radius_m, z=height_m),
        bottom_scale=1.0,
        top_scale=1.0,
        color=rgba,
    )


def heights(world: World) -> tuple[float, float]:
    """(chassis centre, payload centre) heights above the ground (m)."""
    ph = world.physics
    chassis = ph.wheel_radius_m + 0.03
    return chassis, chassis + CHASSIS_HALF_HEIGHT_M + ph.payload_thickness_m / 2 + 0.005


def arena_update(world: World, t_s: float) -> SceneUpdate:
    """The obstacles (where they started), the bounds, the goal area and the light."""
    arena = world.arena
    t = stamp(t_s)
    h = world.physics.obstacle_height_m
    grey = colour((0.25, 0.25, 0.25))
    w, d = arena.size_m
    corners = [Point3(x=x, y=y, z=0.0) for x, y in ((0, 0), (w, 0), (w, d), (0, d), (0, 0))]
    bounds = LinePrimitive(
        type=LinePrimitiveLineType.LineStrip,
        thickness=0.05,
        points=corners,
        color=colour((0.4, 0.4, 0.4)),
    )
    goal, light = world.goal, arena.light_for(world.goal_index)
    r = arena.goal_radius_m
    ball = SpherePrimitive(
        pose=pose(light.x_m, light.y_m, light.z_m),
        size=Vector3(x=0.3, y=0.3, z=0.3),
        color=colour(LIGHT),
    )
    obstacles = [upright_cylinder(o.x_m, o.y_m, o.radius_m, h, grey) for o in arena.obstacles]
    area = upright_cylinder(goal.x_m, goal.y_m, r, 0.01, colour((0.2, 0.7, 0.2), 0.35))
    return SceneUpdate(
        entities=[
            SceneEntity(timestamp=t, frame_id=WORLD, id="obstacles", cylinders=obstacles),
            SceneEntity(timestamp=t, frame_id=WORLD, id="bounds", lines=[bounds]),
            SceneEntity(timestamp=t, frame_id=WORLD, id="goal", cylinders=[area]),
            SceneEntity(timestamp=t, frame_id=WORLD, id="light", spheres=[ball]),
        ]
    )


def _box(z: float, size: tuple[float, float, float], rgba: Color) -> CubePrimitive:
    return CubePrimitive(
        pose=pose(0.0, 0.0, z), size=Vector3(x=size[0], y=size[1], z=size[2]), color=rgba
    )


def team_update(world: World, t_s: float, failed: Collection[int]) -> SceneUpdate:
    """The payload, and each robot's chassis (red when failed) and front wheels, each in
    its own frame (the transforms on /tf move them)."""
    t = stamp(t_s)
    lay = world.layout
    chassis_z, payload_z = heights(world)
    board = (lay.payload_length_m, lay.payload_width_m, world.physics.payload_thickness_m)
    entities = [
        SceneEntity(
            timestamp=t,
            frame_id=PAYLOAD,
            id="payload",
            frame_locked=True,
            cubes=[_box(payload_z, board, colour((0.8, 0.6, 0.2), 0.6))],
        )
    ]
    r = world.physics.wheel_radius_m
    # the wheel's axle along its frame's y
    axle = Quaternion(x=math.sqrt(0.5), y=0.0, z=0.0, w=math.sqrt(0.5))
    wheel = CylinderPrimitive(
        pose=Pose(position=Vector3(x=0.0, y=0.0, z=r), orientation=axle),
        size=Vector3(x=2 * r, y=2 * r, z=0.02),
        bottom_scale=1.0,
        top_scale=1.0,
        color=colour((0.1, 0.1, 0.1)),
    )
    body = (2 * ROBOT_HALF_LENGTH_M, 2 * ROBOT_HALF_WIDTH_M, 2 * CHASSIS_HALF_HEIGHT_M)
    for k in range(lay.n):
        frame = robot_frame(k)
        rgb = FAILED_ROBOT if k in failed else LIVE_ROBOT
        entities.append(
            SceneEntity(
                timestamp=t,
                frame_id=frame,
                id=frame,
                frame_locked=True,
                cubes=[_box(chassis_z, body, colour(rgb))],
            )
        )
        for name, _y in WHEELS:
            wf = f"{frame}/{name}"
            entities.append(
                SceneEntity(timestamp=t, frame_id=wf, id=wf, frame_locked=True, cylinders=[wheel])
            )
    return SceneUpdate(entities=entities)
