"""A blind robot: one whose range sensor is stuck (``sensing.range_stuck_after_s``), and its news.

``RobotController`` spreads it through the team; while one is blind every robot
judges obstacles by the team's footprint, and while one is blind and uncovered the
team stops (``sensing.blind_speed_factor``; docs/reliability.md)."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from coopnav.core.config import SensingConfig
from coopnav.core.geometry import wrap
from coopnav.core.types import DriveCommand, NeighbourState, Perception, RangeScan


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


log = logging.getLogger(__name__)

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


class RangeWatch:
    """Watches one robot's range scans for a stuck sensor (``range_stuck``,
    ``sensing.range_stuck_after_s``); ``stuck`` says whether it is now."""

    def __init__(self, robot_id: int, after_s: float) -> None:
        self.robot_id = robot_id
        self.after_s = after_s
        self.stuck = False
        self._changed: Since = None  # when the readings last changed, and the pose then
        self._fresh: Since = None  # when the last new scan came
        self._blank = True

    def scan(
        self, prev: RangeScan | None, scan: RangeScan, perception: Perception, now_s: float
    ) -> None:
        """A new scan (``prev`` the one before)."""
        pose = (now_s, perception.yaw_rad, perception.position_m)
        self._fresh = pose if scan.ranges_m.size else None
        self._blank = not np.isfinite(scan.ranges_m).any()
        if prev is None or not np.array_equal(prev.ranges_m, scan.ranges_m, equal_nan=True):
            self._changed = pose

    def check(self, perception: Perception, now_s: float) -> bool:
        """Whether the sensor is stuck now; its change either way is logged."""
        if self._blank:  # no return anywhere (open space) says nothing of the sensor
            self._changed = (now_s, perception.yaw_rad, perception.position_m)
        if not self.after_s:
            return False
        stuck = range_stuck(perception, now_s, self.after_s, self._changed, self._fresh)
        if stuck != self.stuck:
            self.stuck = stuck
            if stuck:
                log.warning(
                    "robot %d: range readings unchanged for over %.1f s while moving: the "
                    "sensor is stuck; ignoring it, following the neighbours and telling the team "
                    "(which stops unless a teammate covers this robot)",
                    self.robot_id,
                    self.after_s,
                )
            else:
                log.warning("robot %d: range readings change again: sensor trusted", self.robot_id)
        return stuck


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
