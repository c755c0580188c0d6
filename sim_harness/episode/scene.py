"""A run as a Foxglove 3D scene, in Foxglove's well-known schemas (docs/viewing.md).

``RunScene`` logs, on channels of a Foxglove SDK context (the record's, so they go into
``record.mcap`` and to a live view attached to it):

- ``/scene/arena`` (``foxglove.SceneUpdate``): the obstacles as cylinders, the arena's
  bounds, the goal area and the light;
- ``/scene/team``: the payload and each robot (chassis and front wheels) in their own
  frames; at the start and whenever a robot fails (a failed robot is drawn red); both
  again when a live client subscribes;
- ``/tf`` (``foxglove.FrameTransforms``): world → payload → robot_k → robot_k/wheel_left and
  robot_k/wheel_right (the wheels turned by the steering sent);
- ``/robots/K/scan`` (``foxglove.LaserScan``): robot K's range scan as cast, in its frame
  (the world's ranges, before the run's sensor noise), each time the sensors update;
- ``/scene/headings``: each robot's negotiated heading as an arrow coloured by its state
  (green forward, orange avoiding an obstacle in range, purple backtracking, blue following
  a boundary out of a trap), and the light's direction from the payload, yellow;
- ``/scene/contacts`` and ``/log`` (``foxglove.Log``): a red marker on an obstacle while the
  team touches it, and a log line when each contact begins and ends;
- ``/team`` (JSON): what a plot wants per view step: the goal distance, the convergence
  and heading errors (the metrics' own definitions), how many robots are in each state,
  avoiding an obstacle in range, following a boundary, failed.

Everything but the scans is logged ``VIEW_HZ`` times a simulated second (the robots'
rows in ``/robots`` keep every control step); every message's timestamp and log time is
the simulation's time.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Collection
from typing import Any

from foxglove import Channel, Context
from foxglove.channels import (
    FrameTransformsChannel,
    LaserScanChannel,
    LogChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    ArrowPrimitive,
    FrameTransforms,
    LaserScan,
    Log,
    LogLevel,
    SceneEntity,
    SceneEntityDeletion,
    SceneUpdate,
    Timestamp,
)
from pydantic_core import to_json

from sim_harness.episode.metrics import step_values
from sim_harness.episode.scene_shapes import (
    LIGHT,
    PAYLOAD,
    WHEEL_X_M,
    WHEELS,
    WORLD,
    arena_update,
    colour,
    heights,
    pose,
    relative_pose,
    robot_frame,
    stamp,
    team_update,
    transform,
    upright_cylinder,
)
from sim_harness.world.physics import World

VIEW_HZ = 20.0
# What is logged once (and on a failure): a live client that subscribes late gets it again.
STATIC_TOPICS = ("/scene/arena", "/scene/team")
# A heading arrow's colour: green forward with nothing in range, orange forward avoiding
# an obstacle in range, purple backtracking, blue following a boundary out of a trap.
FREE_COLOUR = (0.2, 0.7, 0.2)
AVOID_COLOUR = (1.0, 0.6, 0.0)
BACKTRACK_COLOUR = (0.8, 0.2, 0.8)
ESCAPE_COLOUR = (0.1, 0.6, 1.0)

TEAM_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "coopnav.Team",
    "properties": {
        "t_s": {"type": "number"},
        "goal_distance_m": {"type": "number"},
        "convergence_error_deg": {"type": ["number", "null"]},
        "heading_error_deg": {"type": ["number", "null"]},
        "states": {"type": "object"},
        "avoiding": {"type": "integer"},
        "following_boundary": {"type": "integer"},
        "failed": {"type": "integer"},
    },
}


def _heading_colour(row: dict[str, Any]) -> tuple[float, float, float]:
    if row["escape_side"] is not None:
        return ESCAPE_COLOUR
    if row["state"] == "backtrack":
        return BACKTRACK_COLOUR
    return AVOID_COLOUR if row["d_obs_m"] is not None else FREE_COLOUR


def scan_topic(k: int) -> str:
    return f"/robots/{k}/scan"


class RunScene:
    """The scene of one run, logged on ``context``'s channels as the run goes."""

    def __init__(self, context: Context, world: World, failed: Collection[int]) -> None:
        self.world = world
        self.n = world.layout.n
        self.chassis_z_m, self.payload_z_m = heights(world)
        self.obstacle_height_m = world.physics.obstacle_height_m
        self.every = max(1, round(world.physics.control_hz / VIEW_HZ))
        self.arena_ch = SceneUpdateChannel("/scene/arena", context=context)
        self.team_ch = SceneUpdateChannel("/scene/team", context=context)
        self.headings_ch = SceneUpdateChannel("/scene/headings", context=context)
        self.contacts_ch = SceneUpdateChannel("/scene/contacts", context=context)
        self.tf_ch = FrameTransformsChannel("/tf", context=context)
        self.log_ch = LogChannel("/log", context=context)
        self.scan_ch = [LaserScanChannel(scan_topic(k), context=context) for k in range(self.n)]
        self.team_telemetry = Channel("/team", schema=TEAM_SCHEMA, context=context)
        self._failed = frozenset(failed)
        self._scan_step = -1
        self._contacts_seen = 0
        self._open: set[int] = set()  # contacts that have not ended
        self.resend = False  # set by a live view when a client subscribes
        self.log_arena(0.0)
        self._log_team(0.0)

    def log_arena(self, t_s: float) -> None:
        self.arena_ch.log(arena_update(self.world, t_s), log_time=round(t_s * 1e9))

    def _log_team(self, t_s: float) -> None:
        self.team_ch.log(team_update(self.world, t_s, self._failed), log_time=round(t_s * 1e9))

    # -- each control step ---------------------------------------------------
    def step(
        self,
        t_s: float,
        payload: tuple[float, float, float],
        goal_distance_m: float,
        payload_row: dict[str, Any],
        rows: list[dict[str, Any]],
        dead: Collection[int],
    ) -> None:
        """Log what is due at this control step (``rows``: the step's /robots rows)."""
        ns = round(t_s * 1e9)
        world = self.world
        if self.resend or frozenset(dead) != self._failed:
            if self.resend:  # what a client that subscribed late has not seen
                self.log_arena(t_s)
            self.resend = False
            self._failed = frozenset(dead)
            self._log_team(t_s)
        self._contacts(t_s, ns)
        io = world.io
        if io.scan_step != self._scan_step:
            self._scan_step = io.scan_step
            self._log_scans(t_s, ns)
        if world.steps % self.every:
            return
        t = stamp(t_s)
        tfs = [transform(t, WORLD, PAYLOAD, *payload)]
        for row in rows:
            k = row["id"]
            frame = robot_frame(k)
            tfs.append(transform(t, PAYLOAD, frame, *relative_pose(payload, io.poses[k])))
            steer = row["steering_rad"] or 0.0
            for wheel, y in WHEELS:
                tfs.append(transform(t, frame, f"{frame}/{wheel}", WHEEL_X_M, y, steer))
        self.tf_ch.log(FrameTransforms(transforms=tfs), log_time=ns)
        self.headings_ch.log(self._headings(t, payload, rows), log_time=ns)
        self.team_telemetry.log(
            to_json(self._telemetry(t_s, goal_distance_m, payload_row, rows)), log_time=ns
        )

    def _log_scans(self, t_s: float, ns: int) -> None:
        io = self.world.io
        t = stamp(t_s)
        angles = io.ray_angles
        start, end = float(angles[0]), float(angles[-1])
        ranges = io.scan_ranges.tolist()
        for k, rb in enumerate(io.robots):
            ox, oy, _oz = rb.sensor_offset_m
            self.scan_ch[k].log(
                LaserScan(
                    timestamp=t,
                    frame_id=robot_frame(k),
                    pose=pose(ox, oy, self.chassis_z_m, rb.sensor_yaw_rad),
                    start_angle=start,
                    end_angle=end,
                    ranges=ranges[k],
                ),
                log_time=ns,
            )

    def _headings(
        self, t: Timestamp, payload: tuple[float, float, float], rows: list[dict[str, Any]]
    ) -> SceneUpdate:
        z = self.payload_z_m + 0.1
        arrows = []
        for row in rows:
            heading = row["theta_social_rad"]
            if heading is None:
                continue
            rgb = _heading_colour(row)
            arrows.append(
                ArrowPrimitive(
                    pose=pose(row["x_m"], row["y_m"], z, heading),
                    shaft_length=0.35,
                    shaft_diameter=0.03,
                    head_length=0.1,
                    head_diameter=0.07,
                    color=colour(rgb),
                )
            )
        g = self.world.goal
        to_goal = math.atan2(g.y_m - payload[1], g.x_m - payload[0])
        goal_arrow = ArrowPrimitive(
            pose=pose(payload[0], payload[1], z + 0.05, to_goal),
            shaft_length=0.6,
            shaft_diameter=0.04,
            head_length=0.15,
            head_diameter=0.1,
            color=colour(LIGHT),
        )
        return SceneUpdate(
            entities=[
                SceneEntity(timestamp=t, frame_id=WORLD, id="headings", arrows=arrows),
                SceneEntity(timestamp=t, frame_id=WORLD, id="goal_direction", arrows=[goal_arrow]),
            ]
        )

    def _telemetry(
        self,
        t_s: float,
        goal_distance_m: float,
        payload_row: dict[str, Any],
        rows: list[dict[str, Any]],
    ) -> dict[str, Any]:
        conv, _coop, heading = step_values(payload_row, rows)
        states = Counter(r["state"] for r in rows if not r["failed"] and r["state"] is not None)
        return {
            "t_s": t_s,
            "goal_distance_m": goal_distance_m,
            "convergence_error_deg": conv,
            "heading_error_deg": heading,
            "states": dict(states),
            "avoiding": sum(r["d_obs_m"] is not None for r in rows if not r["failed"]),
            "following_boundary": sum(r["escape_side"] is not None for r in rows),
            "failed": sum(bool(r["failed"]) for r in rows),
        }

    def _contacts(self, t_s: float, ns: int) -> None:
        """A marker and a log line for each contact that began since the last step; the
        marker's deletion and a log line for each that ended."""
        events = self.world.events
        arena = self.world.arena
        t = stamp(t_s)
        while self._contacts_seen < len(events):
            i = self._contacts_seen
            ev = events[i]
            ob = arena.obstacles[ev.obstacle]
            r, h = ob.radius_m + 0.05, self.obstacle_height_m + 0.05
            marker = upright_cylinder(ob.x_m, ob.y_m, r, h, colour((1.0, 0.0, 0.0), 0.5))
            entity = SceneEntity(timestamp=t, frame_id=WORLD, id=f"contact-{i}", cylinders=[marker])
            self.contacts_ch.log(SceneUpdate(entities=[entity]), log_time=ns)
            self._log(
                t, ns, LogLevel.Warning, f"contact {i} began: {_who(ev)} obstacle {ev.obstacle}"
            )
            self._open.add(i)
            self._contacts_seen += 1
        for i in sorted(self._open):
            ev = events[i]
            if ev.t_end_s is None:
                continue
            self._open.discard(i)
            self.contacts_ch.log(
                SceneUpdate(deletions=[SceneEntityDeletion(timestamp=t, id=f"contact-{i}")]),
                log_time=ns,
            )
            self._log(
                t,
                ns,
                LogLevel.Error if ev.major else LogLevel.Warning,
                f"contact {i} ended: {ev.kind} collision with obstacle {ev.obstacle} "
                f"over {ev.t_end_s - ev.t_start_s:.2f} s ({_who(ev)})",
            )

    def _log(self, t: Timestamp, ns: int, level: LogLevel, message: str) -> None:
        self.log_ch.log(Log(timestamp=t, level=level, message=message, name="coopnav"), log_time=ns)


def _who(ev: Any) -> str:
    parts = []
    if ev.payload:
        parts.append("the payload")
    if ev.robots:
        parts.append("robot " + ", ".join(str(k) for k in sorted(ev.robots)))
    return " and ".join(parts) + " touched" if parts else "touched"
