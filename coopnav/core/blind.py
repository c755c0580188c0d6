"""A blind robot: one whose range sensor is stuck (``sensing.range_stuck_after_s``), and its news.

``RobotController`` spreads it through the team; while one is blind every robot
judges obstacles by the team's footprint, and while one is blind and uncovered the
team stops (``sensing.blind_speed_factor``; docs/reliability.md)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from coopnav.core.config import SensingConfig
from coopnav.core.geometry import wrap
from coopnav.core.types import DriveCommand, NeighbourState, Perception


def blind_news(
    heard: Sequence[NeighbourState],
    stuck: bool,
    nearest_teammate_m: float | None,
    cfg: SensingConfig,
) -> tuple[int | None, int | None]:
    """Hops to the nearest robot whose range sensor is stuck (``blind``), and to the
    nearest such robot that no teammate covers (``halt``): 0 is this robot (``stuck``),
    None none known within ``cfg.blind_horizon_hops`` (distance-vector counts, like the
    avoidance news: stale counts grow until they expire). A blind robot is covered when
    a teammate it hears is within ``cfg.blind_cover_m`` of it (that teammate's scan sees
    nearly what its own would)."""
    horizon = cfg.blind_horizon_hops

    def spread(own: bool, hops: list[int]) -> int | None:
        if own:
            return 0
        h = min(hops) + 1 if hops else None
        return h if h is not None and h <= horizon else None

    covered = nearest_teammate_m is not None and nearest_teammate_m <= cfg.blind_cover_m
    blind = spread(stuck, [n.blind_hops for n in heard if n.blind_hops is not None])
    halt = spread(stuck and not covered, [n.halt_hops for n in heard if n.halt_hops is not None])
    return blind, halt


# How far a robot must turn or move with unchanged range readings for them to be stuck.
STUCK_TURN_RAD = math.radians(3.0)
STUCK_MOVE_M = 0.1
Since = tuple[float, float, Any] | None  # (time, yaw, position) when the readings last changed


def range_stuck(
    perception: Perception, now_s: float, after_s: float, changed: Since, fresh: Since
) -> bool:
    """A range sensor whose readings stay the same (``changed``: since when), or that
    gives no new scan (``fresh``), for over ``after_s`` while the robot turned or moved
    is stuck: its scan no longer says where obstacles are. It is trusted again as soon
    as its readings change. (One stuck showing no return at all cannot be told from
    open space.)"""

    def unchanged_while_moving(since: Since) -> bool:
        if since is None:
            return False
        t0, yaw0, pos0 = since
        pos = perception.position_m
        return now_s - t0 > after_s and (
            abs(wrap(perception.yaw_rad - yaw0)) > STUCK_TURN_RAD
            or (pos0 is not None and pos is not None and math.dist(pos0, pos) > STUCK_MOVE_M)
        )

    return unchanged_while_moving(changed) or unchanged_while_moving(fresh)


def restrained(
    command: DriveCommand, gave_up: bool, halted: bool, cfg: SensingConfig
) -> DriveCommand:
    """The command as a robot may drive it: not at all once it gave up
    (``backtrack.give_up_after_stalls``); at ``cfg.blind_speed_factor`` of its force
    while an uncovered robot is blind (``halted``)."""
    if gave_up:
        return dataclasses.replace(command, steering_rad=0.0, drive_force_n=0.0)
    factor = cfg.blind_speed_factor
    if halted and factor < 1.0:
        return dataclasses.replace(command, drive_force_n=command.drive_force_n * factor)
    return command
