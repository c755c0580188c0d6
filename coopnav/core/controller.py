"""One robot's controller: cooperative transport behaviour + motion controller.

Deterministic given its inputs: no clock (the caller passes ``now_s``), no I/O.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from coopnav.core.behaviours import (
    goal_bearing,
    nearest_return,
    obstacle_estimate,
    proximity_weight,
)
from coopnav.core.config import ControllerConfig
from coopnav.core.cooperative import avoid_hops, proposed_heading
from coopnav.core.geometry import blend, wrap
from coopnav.core.mediation import mediate, select_neighbours
from coopnav.core.motion import MotionController
from coopnav.core.types import (
    ControlOutput,
    MotionState,
    Mounting,
    NeighbourState,
    ObstacleEstimate,
    Perception,
    RangeScan,
)

GOAL_BEARING_SIGMA_DEG = 3.0  # light bearing noise allowed for in the goal fix


class RobotController:
    """The per-robot algorithm. Call ``step`` once per control period."""

    def __init__(
        self,
        robot_id: int,
        mounting: Mounting,
        cfg: ControllerConfig | None = None,
        initial_heading_rad: float | None = None,
    ) -> None:
        self.robot_id = robot_id
        self.mounting = mounting
        self.cfg = cfg or ControllerConfig()
        if self.cfg.sensing.footprint_clearance and mounting.half_width_m is None:
            raise ValueError(
                "sensing.footprint_clearance needs the payload's half width in the robot's "
                "mounting (half_width_m)"
            )
        if self.cfg.failure_tolerant_when == "teammate_silent" and self.cfg.team_size is None:
            raise ValueError("failure_tolerant_when = 'teammate_silent' needs team_size")
        self.motion = MotionController(self.cfg.motion, self.cfg.backtrack.force_fraction)
        self.theta_social_rad: float | None = initial_heading_rad
        self.backtrack_until_s = -math.inf
        self.backtrack_dir = -1
        self._last_message: NeighbourState | None = None
        self._goal_seen: tuple[float, float] | None = None  # (world bearing, time)
        # Light sightings (x, y, unit bearing) for locating the goal, and the fix.
        self._sights: deque[tuple[float, float, float, float]] = deque(maxlen=40)
        self._fix_cache: tuple[tuple[float, float] | None] | None = None
        # (time, position) samples while driving forward, for stall detection.
        self._track: deque[tuple[float, tuple[float, float]]] = deque()
        # (time, |heading error| in degrees) while turning forward, for turn-stall detection.
        self._turn_track: deque[tuple[float, float]] = deque()
        # The last scan seen and its nearest return (sensor frame).
        self._scan_seen: RangeScan | None = None
        self._nearest: tuple[float, float] | None = None

    def team_yaw(self, robot_yaw_rad: float) -> float:
        return wrap(robot_yaw_rad - self.mounting.yaw_rad)

    def _backtrack_direction(self, obstacle: ObstacleEstimate, team_yaw_rad: float) -> int:
        """Drive away from the obstacle: reverse (-1) when it is ahead of the payload
        centre, forward (+1) when it is behind."""
        ahead_of_robot = obstacle.d_obs_m * math.cos(obstacle.theta_obs_rad - team_yaw_rad)
        return -1 if self.mounting.x_m + ahead_of_robot > 0.0 else 1

    def _start_backtrack(
        self, now_s: float, direction: int, duration_s: float | None = None
    ) -> None:
        self.backtrack_until_s = now_s + (
            self.cfg.backtrack.duration_s if duration_s is None else duration_s
        )
        self.backtrack_dir = direction
        self._track.clear()
        self._turn_track.clear()

    def _turn_stalled(self, error_rad: float, now_s: float) -> bool:
        """Driving forward with a large heading error that is not shrinking: this team
        does not turn forward (failed robots dragging on one side turn it the other way)."""
        cfg = self.cfg.backtrack
        window = cfg.turn_stall_window_s
        err = abs(math.degrees(error_rad))
        track = self._turn_track
        if window <= 0.0 or err < cfg.turn_stall_error_deg:
            track.clear()
            return False
        if track and now_s - track[-1][0] > 0.25:
            track.clear()  # not watched meanwhile (backtracking): start over
        track.append((now_s, err))
        while now_s - track[0][0] > window:
            track.popleft()
        t0, e0 = track[0]
        return now_s - t0 >= 0.9 * window and e0 - err < cfg.turn_stall_progress_deg

    def _stalled(self, position_m: tuple[float, float] | None, now_s: float) -> bool:
        window = self.cfg.backtrack.stall_window_s
        if position_m is None or window <= 0.0:
            return False
        track = self._track
        track.append((now_s, position_m))
        while track and now_s - track[0][0] > window:
            track.popleft()
        t0, p0 = track[0]
        if now_s - t0 < 0.9 * window:
            return False  # not watched long enough yet
        moved = math.hypot(position_m[0] - p0[0], position_m[1] - p0[1])
        return moved < self.cfg.backtrack.stall_distance_m

    def _sighting(self, pos: tuple[float, float], bearing: float) -> None:
        """Keep the light's bearing as seen from here (one sighting per 0.25 m moved)."""
        sights = self._sights
        if sights and math.hypot(pos[0] - sights[-1][0], pos[1] - sights[-1][1]) < 0.25:
            return
        sights.append((pos[0], pos[1], math.cos(bearing), math.sin(bearing)))
        self._fix_cache = None

    def _goal_fix(self) -> tuple[float, float] | None:
        """Where the sighting lines meet (weighted least squares), if that is known to
        within ``goal_fix_max_std_m`` and lies ahead of every sighting.

        Each line's sideways uncertainty grows with the distance from where it was
        seen (bearing noise × distance), so near-parallel lines or short baselines
        give a long uncertainty ellipse and no fix."""
        if self._fix_cache is not None:
            return self._fix_cache[0]
        fix = None
        if len(self._sights) >= 3:
            sights = np.array(self._sights)  # (n, 4): x, y, ux, uy
            p, u = sights[:, :2], sights[:, 2:]
            # Projectors onto each line's normal: I - u uᵀ.
            m = np.eye(2)[None] - u[:, :, None] * u[:, None, :]
            sigma = math.radians(GOAL_BEARING_SIGMA_DEG)
            w = np.ones(len(p))
            g = None
            for _ in range(2):  # unweighted, then weighted by the distances it implies
                a = np.einsum("n,nij->ij", w, m)
                b = np.einsum("n,nij,nj->i", w, m, p)
                if np.linalg.cond(a) > 1e8:
                    break
                g = np.linalg.solve(a, b)
                d = np.maximum(np.hypot(*(g - p).T), 0.5)
                w = 1.0 / (sigma * d) ** 2
            if g is not None:
                cov = np.linalg.inv(np.einsum("n,nij->ij", w, m))
                std = math.sqrt(max(float(np.linalg.eigvalsh(cov)[-1]), 0.0))
                ahead = np.all(np.einsum("ni,ni->n", g - p, u) > 0.0)
                if std <= self.cfg.transport.goal_fix_max_std_m and ahead:
                    fix = (float(g[0]), float(g[1]))
        self._fix_cache = (fix,)
        return fix

    @property
    def message(self) -> NeighbourState | None:
        """The state last published to neighbours (None before the first step)."""
        return self._last_message

    def _tolerant(self, teammates_heard: int | None) -> bool:
        """Whether the failure-tolerant options act now (they may wait for a silent
        teammate: fewer heard than the team has)."""
        cfg = self.cfg
        if cfg.failure_tolerant_when == "always":
            return True
        assert cfg.team_size is not None
        return teammates_heard is not None and teammates_heard < cfg.team_size - 1

    def step(
        self,
        perception: Perception,
        neighbours: Sequence[NeighbourState],
        now_s: float,
        teammates_heard: int | None = None,
    ) -> ControlOutput:
        """One control step. ``teammates_heard``: how many other robots of the team this
        robot hears at all (its bus knows; used by ``failure_tolerant_when``)."""
        cfg = self.cfg
        tolerant = self._tolerant(teammates_heard)
        team_yaw = self.team_yaw(perception.yaw_rad)
        scan = perception.scan
        if scan is not self._scan_seen:  # a slower range sensor repeats its last scan
            self._scan_seen = scan
            self._nearest = nearest_return(scan, cfg.sensing.d_max_m)
        obstacle = obstacle_estimate(
            self._nearest, perception.yaw_rad, cfg.sensing.d_max_m, cfg.sensing.d_safe_m
        )
        seen = obstacle  # where the sensor saw it (the backtrack direction needs that)
        if obstacle is not None and cfg.sensing.footprint_clearance and tolerant:
            gap = self.mounting.clearance_m(
                obstacle.theta_obs_rad - team_yaw, obstacle.d_obs_m, cfg.sensing.footprint_margin_m
            )
            if gap is not None:
                # How near the team is to it, whichever part is nearest, is what counts.
                gap = max(0.0, min(gap, obstacle.d_obs_m))
                obstacle = dataclasses.replace(
                    obstacle,
                    d_obs_m=gap,
                    weight=proximity_weight(gap, cfg.sensing.d_max_m),
                    too_close=gap < cfg.sensing.d_safe_m,
                )
        goal = goal_bearing(perception.light, perception.yaw_rad)
        pos = perception.position_m
        if goal is not None:
            self._goal_seen = (goal, now_s)
            if cfg.transport.goal_fix and pos is not None:
                self._sighting(pos, goal)
        elif (
            cfg.transport.goal_fix
            and pos is not None
            and self._goal_seen is not None
            and now_s - self._goal_seen[1] <= cfg.transport.goal_fix_memory_s
            and self._sights
            and math.hypot(pos[0] - self._sights[-1][0], pos[1] - self._sights[-1][1])
            > cfg.transport.goal_fix_after_m
            and (fix := self._goal_fix()) is not None
        ):
            # Out of sight and moved on, so the last bearing is stale: steer toward
            # where the bearings seen so far meet.
            goal = math.atan2(fix[1] - pos[1], fix[0] - pos[0])
        elif (
            self._goal_seen is not None
            and now_s - self._goal_seen[1] <= cfg.transport.goal_memory_s
        ):
            # Occluded for a moment: the last world bearing of the light is still
            # the best estimate of where the goal is.
            goal = self._goal_seen[0]
        if self.theta_social_rad is None:
            self.theta_social_rad = team_yaw

        # Avoid obstacle: too close starts an episode of our own (never because
        # of a neighbour; mediation adopts neighbours' episodes).
        if now_s >= self.backtrack_until_s:
            if obstacle is not None and obstacle.too_close:
                assert seen is not None
                self._start_backtrack(now_s, self._backtrack_direction(seen, team_yaw))
            elif self._stalled(perception.position_m, now_s):
                # Driving but not moving: pressed against something no working
                # sensor sees (a failed robot's side is blind). Back off.
                self._start_backtrack(now_s, -1)
            elif tolerant and self._turn_stalled(wrap(self.theta_social_rad - team_yaw), now_s):
                self._start_backtrack(now_s, -1, cfg.backtrack.turn_reverse_s)

        heard = select_neighbours(neighbours, cfg.negotiation.max_neighbours)
        hops = avoid_hops(obstacle, heard, cfg.negotiation.avoid_horizon_hops)
        proposal = proposed_heading(goal, obstacle, hops is not None, cfg, self.theta_social_rad)
        theta = self.theta_social_rad
        if proposal is not None:
            theta_new, weight = proposal
            theta = blend(theta, theta_new, cfg.transport.alpha * weight)

        own_state = MotionState.BACKTRACK if self.backtrack_until_s > now_s else MotionState.FORWARD
        me = NeighbourState(
            robot_id=self.robot_id,
            theta_social_rad=theta,
            d_obs_m=obstacle.d_obs_m if obstacle is not None else None,
            state=own_state,
            backtrack_until_s=self.backtrack_until_s,
            backtrack_dir=self.backtrack_dir,
            informed=obstacle is not None or goal is not None,
            avoid_hops=hops,
        )
        result = mediate(me, neighbours, cfg.negotiation, cfg.sensing.d_max_m, now_s)
        self.theta_social_rad = result.theta_social_rad
        self.backtrack_until_s = result.backtrack_until_s
        self.backtrack_dir = result.backtrack_dir

        command, error = self.motion.command(
            result.theta_social_rad,
            team_yaw,
            self.mounting.placement,
            result.state,
            result.backtrack_dir,
        )
        message = NeighbourState(
            robot_id=self.robot_id,
            theta_social_rad=result.theta_social_rad,
            d_obs_m=me.d_obs_m,
            state=result.state,
            backtrack_until_s=result.backtrack_until_s,
            backtrack_dir=result.backtrack_dir,
            informed=me.informed,
            avoid_hops=hops,
        )
        self._last_message = message
        return ControlOutput(
            theta_social_rad=result.theta_social_rad,
            state=result.state,
            command=command,
            message=message,
            heading_error_rad=error,
            goal_bearing_rad=goal,
            obstacle=obstacle,
            neighbours_used=result.neighbours_used,
        )
