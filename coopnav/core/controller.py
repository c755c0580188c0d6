"""One robot's controller: cooperative transport behaviour + motion controller.

Deterministic given its inputs: no clock (the caller passes ``now_s``, this
robot's own clock, which is never compared with another robot's), no I/O.
``step`` follows the paper's Fig. 6: perceive the goal and the nearest obstacle,
join a neighbour's backtrack episode or start one when too close, propose a heading
(along a trap's boundary while escaping it), negotiate it (Fig. 4), then drive.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Sequence
from functools import partial
from typing import Any

from coopnav.core.backtrack import Backtracking, away_from
from coopnav.core.behaviours import by_footprint, goal_bearing, nearest_return, obstacle_estimate
from coopnav.core.blind import RangeWatch, blind_news, restrained
from coopnav.core.config import ControllerConfig
from coopnav.core.cooperative import avoid_hops, proposed_heading
from coopnav.core.escape import Escape, EscapeState, payload_centre, side_toward, way_to_goal
from coopnav.core.estimators import GiveUp, GoalEstimator, StallDetector
from coopnav.core.geometry import blend, wrap
from coopnav.core.mediation import mediate, select_neighbours
from coopnav.core.motion import MotionController
from coopnav.core.types import (
    ActuatorLimits,
    ControlOutput,
    MotionState,
    Mounting,
    NeighbourState,
    ObstacleEstimate,
    Perception,
    RangeScan,
)

log = logging.getLogger(__name__)

# An obstacle within 60 degrees of the direction a backtrack episode drives is in its way;
# closer than this fraction of d_safe_m, it is about to be hit.
IN_THE_WAY = math.cos(math.radians(60.0))
IMMINENT = 0.5


Negotiated = tuple[float, float | None, ObstacleEstimate | None, tuple[int, ...]]


class NotConfiguredError(RuntimeError):
    """``step`` before ``configure``: the controller needs the platform's limits."""


class SensorReachError(ValueError):
    """``sensing.d_max_m`` is beyond what the robot's range sensor reaches."""


class RobotController:
    """The per-robot algorithm. ``configure`` it with the platform's limits (the
    agent does, from its HAL), then call ``step`` once per control period."""

    def __init__(
        self,
        robot_id: int,
        mounting: Mounting,
        cfg: ControllerConfig | None = None,
        initial_heading_rad: float | None = None,
        limits: ActuatorLimits | None = None,
    ) -> None:
        self.robot_id = robot_id
        self.mounting = mounting
        self.cfg = cfg = cfg or ControllerConfig()
        # The failure-tolerant options are on by default and act where they can; one
        # that a configuration asks for by name and cannot act is refused.
        if cfg.sensing.footprint_clearance and mounting.half_width_m is None:
            if "footprint_clearance" in cfg.sensing.model_fields_set:
                raise ValueError(
                    "sensing.footprint_clearance needs the payload's half width in the robot's "
                    "mounting (half_width_m)"
                )
            log.debug("robot %d: no payload half width: footprint clearance is off", robot_id)
        if (
            cfg.failure_tolerant_when == "teammate_silent"
            and cfg.team_size is None
            and "failure_tolerant_when" in cfg.model_fields_set
        ):
            raise ValueError("failure_tolerant_when = 'teammate_silent' needs team_size")
        self.motion: MotionController | None = None
        self.range_reach_m: float | None = None
        if limits is not None:
            self.configure(limits)
        self.theta_social_rad: float | None = initial_heading_rad
        self.episodes = Backtracking(robot_id)
        self._last_message: NeighbourState | None = None
        self.goal = GoalEstimator(self.cfg.cooperative)
        self._from_centre = cfg.cooperative.goal_fix and cfg.cooperative.goal_from_centre
        self.stall = StallDetector(self.cfg.backtrack)
        self.escape = (
            Escape(robot_id, cfg.escape, cfg.sensing.d_max_m) if cfg.escape.enabled else None
        )
        # The last scan seen and its nearest return (sensor frame).
        self._scan_seen: RangeScan | None = None
        self._nearest: tuple[float, float] | None = None
        self.range_watch = RangeWatch(robot_id, cfg.sensing.range_stuck_after_s)
        self.giving_up = GiveUp(robot_id, cfg.backtrack)
        self._sees_obstacle = False  # at the last step (the avoidance news it relays)
        # What the last negotiate() saw for drive(): team yaw, goal, obstacle, who was used.
        self._negotiated: Negotiated | None = None

    def configure(self, limits: ActuatorLimits, range_reach_m: float | None = None) -> None:
        """Take the platform's limits (steering angle, drive force) and its range sensor's
        reach (None: not reported) from its HAL. A ``sensing.d_max_m`` beyond the reach is
        refused: the controller would take "nothing seen" for "nothing there"."""
        if not (limits.steering_limit_rad > 0.0 and limits.max_drive_force_n > 0.0):
            raise ValueError(f"platform limits must be positive, got {limits}")
        d_max = self.cfg.sensing.d_max_m
        if range_reach_m is not None:
            if not range_reach_m > 0.0:
                raise ValueError(f"the range sensor's reach must be positive, got {range_reach_m}")
            if d_max > range_reach_m + 1e-9:
                raise SensorReachError(
                    f"sensing.d_max_m ({d_max:g} m) is beyond the reach of robot "
                    f"{self.robot_id}'s range sensor ({range_reach_m:g} m, as its HAL reports): "
                    f"set sensing.d_max_m to at most {range_reach_m:g}"
                )
        self.range_reach_m = range_reach_m
        self.motion = MotionController(self.cfg.motion, self.cfg.backtrack.force_fraction, limits)

    @property
    def limits(self) -> ActuatorLimits | None:
        return None if self.motion is None else self.motion.limits

    def team_yaw(self, robot_yaw_rad: float) -> float:
        return wrap(robot_yaw_rad - self.mounting.yaw_rad)

    def _start_backtrack(
        self, now_s: float, direction: int, duration_s: float | None = None
    ) -> None:
        duration = self.cfg.backtrack.duration_s if duration_s is None else duration_s
        self.episodes.start(now_s, direction, duration)
        self.stall.reset()

    @property
    def range_stuck(self) -> bool:
        """Its range sensor is stuck (``sensing.range_stuck_after_s``): it is ignored."""
        return self.range_watch.stuck

    @property
    def gave_up(self) -> bool:
        """Stopped for good: the team cannot get past (``backtrack.give_up_after_stalls``)."""
        return self.giving_up.gave_up

    @property
    def message(self) -> NeighbourState | None:
        """The state last published to neighbours (None before the first step)."""
        return self._last_message

    def _escaping(self, now_s: float) -> bool:  # following a trap's boundary now
        return self.escape is not None and self.escape.active(now_s)

    def _tolerant(self, teammates_heard: int | None, now_s: float) -> bool:
        """Whether the failure-tolerant options act now (they may wait for a silent
        teammate: fewer heard than the team has). They do while the team follows a
        boundary, which it passes closely."""
        cfg = self.cfg
        if cfg.failure_tolerant_when == "always" or self._escaping(now_s):
            return True
        if cfg.team_size is None:
            return False  # cannot tell that a teammate is silent
        return teammates_heard is not None and teammates_heard < cfg.team_size - 1

    def _obstacle(
        self, perception: Perception, team_yaw: float, tolerant: bool, now_s: float
    ) -> tuple[ObstacleEstimate | None, ObstacleEstimate | None]:
        """Fig. 6 step 2: the nearest obstacle, as the sensor saw it and as the controller
        judges it (with ``sensing.footprint_clearance``, by its distance from the whole
        team)."""
        sensing = self.cfg.sensing
        scan = perception.scan
        if scan is not self._scan_seen:  # a slower range sensor repeats its last scan
            self.range_watch.scan(self._scan_seen, scan, perception, now_s)
            self._scan_seen = scan
            self._nearest = nearest_return(scan, sensing.d_max_m)
        if self.range_watch.check(perception, now_s):
            return None, None
        seen = obstacle_estimate(
            self._nearest, perception.yaw_rad, sensing.d_max_m, sensing.d_safe_m
        )
        if seen is None or not (sensing.footprint_clearance and tolerant):
            return seen, seen
        return seen, by_footprint(seen, self.mounting, team_yaw, sensing)

    def _sense(
        self, perception: Perception, team_yaw: float, tolerant: bool, now_s: float
    ) -> tuple[float | None, ObstacleEstimate | None, ObstacleEstimate | None]:
        """(1) The goal's bearing (remembered or located; from the payload centre with
        ``goal_from_centre``) and (2) the nearest obstacle, as seen and as judged. A robot
        blind to obstacles must not lead the team: it proposes nothing (not even the
        goal) and takes the heading its neighbours negotiate."""
        pos, light = perception.position_m, perception.light
        centre = payload_centre(pos, team_yaw, self.mounting) if self._from_centre else None
        goal = self.goal.bearing(goal_bearing(light, perception.yaw_rad), pos, now_s, centre)
        seen, obstacle = self._obstacle(perception, team_yaw, tolerant, now_s)
        return (None if self.range_stuck else goal), seen, obstacle

    def _own_backtrack(
        self,
        seen: ObstacleEstimate | None,
        obstacle: ObstacleEstimate | None,
        perception: Perception,
        team_yaw: float,
        now_s: float,
        tolerant: bool,
    ) -> None:
        """Avoid obstacle: too close starts an episode of this robot's own. During an
        episode adopted from a neighbour, only an obstacle in its way does, and only one
        about to be hit (closer than half of ``d_safe_m``, within 60 degrees of the
        direction the episode drives): it starts an episode the other way, the next
        generation, so the team turns round with it. (Acting on every reading in the way
        made teams between two obstacles turn round and back every few rounds.) Outside
        an episode, so do the stall checks."""
        if self.gave_up:
            return  # stopped for good: it starts no episode of its own
        episodes = self.episodes
        active = episodes.active(now_s)
        if obstacle is not None and obstacle.too_close:
            assert seen is not None
            if not active:
                way = away_from(seen, team_yaw, self.mounting, self.cfg.backtrack.direction)
                self._start_backtrack(now_s, way)
            elif (
                not episodes.own
                and self.cfg.backtrack.direction != "reverse"
                and obstacle.d_obs_m < IMMINENT * self.cfg.sensing.d_safe_m
                and episodes.direction * math.cos(seen.theta_obs_rad - team_yaw) > IN_THE_WAY
            ):
                self._start_backtrack(now_s, -episodes.direction)
            return
        if active:
            return
        if self.stall.stalled(perception.position_m, now_s):
            # Driving but not moving: pressed against something no working
            # sensor sees (a failed robot's side is blind). Back off.
            self._start_backtrack(now_s, -1)
            self.giving_up.stalled(now_s)
        elif tolerant:
            assert self.theta_social_rad is not None
            if self.stall.turn_stalled(wrap(self.theta_social_rad - team_yaw), now_s):
                self._start_backtrack(now_s, -1, self.cfg.backtrack.turn_reverse_s)

    def _escape_watch(
        self,
        heard: Sequence[NeighbourState],
        perception: Perception,
        goal: float | None,
        avoiding: bool,
        now_s: float,
    ) -> Escape | None:
        """Join or end the team's escape episode, measure progress, start one when trapped
        (coopnav.core.escape). It revives a robot that gave up: it is the way past."""
        if (escape := self.escape) is None:
            return None
        joined = self.cfg.negotiation.scheme != "none" and escape.hear(heard, now_s)
        team_yaw, light = self.team_yaw(perception.yaw_rad), perception.light
        centre = payload_centre(perception.position_m, team_yaw, self.mounting)
        seen = None if self.range_stuck else self.goal.remembered(now_s)
        measured = escape.progress.measure(centre, seen, light and light.intensity)
        side = side_toward(goal, self.theta_social_rad or 0.0)
        way = partial(way_to_goal, self._scan_seen, perception.yaw_rad, goal, escape.d_max_m)
        started = escape.watch(measured, avoiding, now_s, side, way)
        if started or joined:
            self.giving_up.revive()
        return escape

    def _configured(self) -> MotionController:
        if self.motion is None:
            raise NotConfiguredError(
                f"robot {self.robot_id}: configure(limits) the controller with its "
                "platform's limits before step()"
            )
        return self.motion

    def _proposal(
        self,
        escape: Escape | None,
        goal: float | None,
        obstacle: ObstacleEstimate | None,
        team_avoiding: bool,
        perception: Perception,
        now_s: float,
    ) -> tuple[float, float] | None:
        """Fig. 6 steps 3-17, or along the boundary while the team escapes a trap."""
        yaw = perception.yaw_rad
        if escape is not None and escape.active(now_s):
            return escape.proposal(
                obstacle,
                team_avoiding,
                self.team_yaw(yaw),
                self._scan_seen,
                yaw,
                perception.position_m,
                now_s,
            )
        return proposed_heading(goal, obstacle, team_avoiding, self.cfg, self.theta_social_rad)

    def step(
        self,
        perception: Perception,
        neighbours: Sequence[NeighbourState],
        now_s: float,
        teammates_heard: int | None = None,
        nearest_teammate_m: float | None = None,
    ) -> ControlOutput:
        """One control step: ``negotiate``, then ``drive``. With ``negotiation.rounds``
        > 1 the caller runs the relay rounds (``relay``) between the two."""
        self.negotiate(perception, neighbours, now_s, teammates_heard, nearest_teammate_m)
        return self.drive(now_s)

    def negotiate(
        self,
        perception: Perception,
        neighbours: Sequence[NeighbourState],
        now_s: float,
        teammates_heard: int | None = None,
        nearest_teammate_m: float | None = None,
    ) -> NeighbourState:
        """The control step's first negotiation round: perceive, propose, mediate with the
        neighbours; the message to publish. ``teammates_heard``: how many teammates this
        robot hears at all (``failure_tolerant_when``); ``nearest_teammate_m``: how far
        the nearest teammate heard is, from its messages (``sensing.blind_cover_m``)."""
        self._configured()
        cfg = self.cfg
        heard = select_neighbours(neighbours, cfg.negotiation.max_neighbours)
        blind, _ = blind_news(heard, self.range_stuck, nearest_teammate_m, self.cfg.sensing)
        # A blind teammate's side is seen only by the others: judge by the footprint.
        tolerant = self._tolerant(teammates_heard, now_s) or blind is not None
        team_yaw = self.team_yaw(perception.yaw_rad)
        goal, seen, obstacle = self._sense(perception, team_yaw, tolerant, now_s)
        if self.theta_social_rad is None:
            self.theta_social_rad = team_yaw
        # Backtracking (Fig. 4 steps 16-23, Fig. 6 steps 1-5): join the best-ranked
        # episode heard (its stall watch starts over: the robot is about to move), then
        # this robot's own reasons to start one.
        if cfg.negotiation.scheme != "none" and self.episodes.hear(heard, now_s):
            self.stall.reset()
        self._own_backtrack(seen, obstacle, perception, team_yaw, now_s, tolerant)
        # (3-17) the heading this robot proposes, blended into its own: along the
        # boundary while the team escapes a trap (coopnav.core.escape).
        hops = avoid_hops(obstacle, heard, cfg.negotiation.avoid_horizon_hops)
        escape = self._escape_watch(heard, perception, goal, hops is not None, now_s)
        proposal = self._proposal(escape, goal, obstacle, hops is not None, perception, now_s)
        theta = self.theta_social_rad
        if proposal is not None:
            theta_new, weight = proposal
            theta = blend(theta, theta_new, cfg.cooperative.alpha * weight)
        # (19) social mediation with the neighbours.
        # This tick's blind watch may have changed (its own sensor): the news it sends.
        blind_now, halt_now = blind_news(heard, self.range_stuck, nearest_teammate_m, cfg.sensing)
        me = NeighbourState(
            robot_id=self.robot_id,
            theta_social_rad=theta,
            d_obs_m=obstacle.d_obs_m if obstacle is not None else None,
            informed=obstacle is not None or goal is not None,
            **self._news(now_s, hops, blind_now, halt_now),
        )
        result = mediate(me, heard, cfg.negotiation, cfg.sensing.d_max_m, self._escaping(now_s))
        self.theta_social_rad = result.theta_social_rad
        self._sees_obstacle = obstacle is not None
        self._negotiated = (team_yaw, goal, obstacle, result.neighbours_used)
        message = dataclasses.replace(me, theta_social_rad=result.theta_social_rad)
        self._last_message = message
        return message

    def drive(self, now_s: float) -> ControlOutput:
        """The control step's end: the motion controller drives the heading the last
        negotiation round left, in the state (forward, backtracking) it left."""
        motion = self._configured()
        if self._negotiated is None or self._last_message is None:
            raise RuntimeError(f"robot {self.robot_id}: drive() before negotiate()")
        team_yaw, goal, obstacle, used = self._negotiated
        message, theta = self._last_message, self.theta_social_rad
        assert theta is not None
        state = message.state
        command, error = motion.command(
            theta, team_yaw, self.mounting.placement, state, self.episodes.direction
        )
        halted = message.halt_hops is not None
        command = restrained(command, self.gave_up, halted, self.cfg.sensing)
        escape = self.escape
        following = escape.state(now_s) if escape is not None else EscapeState()
        return ControlOutput(
            theta_social_rad=theta,
            state=state,
            command=command,
            message=message,
            heading_error_rad=error,
            goal_bearing_rad=goal,
            obstacle=obstacle,
            neighbours_used=used,
            escape_side=following.side,
            escape_for_s=following.for_s,
        )

    def _news(
        self, now_s: float, hops: int | None, blind: int | None, halt: int | None
    ) -> dict[str, Any]:
        """What a message relays: the episodes (backtrack, escape) and the hop counts."""
        episodes = self.episodes
        return {
            "state": MotionState.BACKTRACK if episodes.active(now_s) else MotionState.FORWARD,
            "backtrack_remaining_s": episodes.remaining_s(now_s),
            "backtrack_dir": episodes.direction,
            "episode_gen": episodes.gen,
            "episode_origin": episodes.origin,
            "avoid_hops": hops,
            "blind_hops": blind,
            "halt_hops": halt,
            **(self.escape.fields(now_s) if self.escape is not None else {}),
        }

    def relay(
        self,
        neighbours: Sequence[NeighbourState],
        now_s: float,
        nearest_teammate_m: float | None = None,
    ) -> NeighbourState | None:
        """One more negotiation round (``negotiation.rounds``), between ``negotiate`` and
        ``drive``: the neighbours' last round (heading, episodes, avoidance and blind news)
        mediated as ``negotiate`` does, without sensing or proposing again. The message to
        publish (None before the first ``negotiate``: nothing to relay yet)."""
        me = self._last_message
        if me is None:
            return None
        cfg, neg = self.cfg, self.cfg.negotiation
        heard = select_neighbours(neighbours, neg.max_neighbours)
        if neg.scheme != "none" and self.episodes.hear(heard, now_s):
            self.stall.reset()
        if neg.scheme != "none" and self.escape is not None and self.escape.hear(heard, now_s):
            self.giving_up.revive()
        hops = 0 if self._sees_obstacle else avoid_hops(None, heard, neg.avoid_horizon_hops)
        blind, halt = blind_news(heard, self.range_stuck, nearest_teammate_m, cfg.sensing)
        # A relay keeps d_obs and informed; along a boundary its heading (relay_escape_heading).
        theta, escaping = me.theta_social_rad, self._escaping(now_s)
        if not escaping or neg.relay_escape_heading:
            theta = mediate(me, heard, neg, cfg.sensing.d_max_m, escaping).theta_social_rad
        self.theta_social_rad = theta
        news = self._news(now_s, hops, blind, halt)
        self._last_message = dataclasses.replace(me, theta_social_rad=theta, **news)
        return self._last_message
