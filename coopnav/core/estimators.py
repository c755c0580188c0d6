"""The controller's memory between steps, each behind its own switch.

- ``GoalEstimator``: where the goal is when the light is not in sight (the
  last seen bearing for ``cooperative.goal_memory_s``; a least-squares fix of
  the light from bearings seen at different places, ``cooperative.goal_fix``).
  The paper's go-to-goal uses the light only while it is seen.
- ``StallDetector``: a robot that drives but does not move
  (``backtrack.stall_window_s``), or turns forward without the heading error
  shrinking (``backtrack.turn_stall_window_s``). The paper has neither.
- ``GiveUp``: stuck again and again, the team cannot get past: stop driving
  (``backtrack.give_up_after_stalls``).

All are the project's additions (docs/algorithm.md); with their switches off
they hold no state and change nothing.
"""

from __future__ import annotations

import logging
import math
from collections import deque

import numpy as np

from coopnav.core.config import BacktrackConfig, CooperativeConfig

GOAL_BEARING_SIGMA_DEG = 3.0  # light bearing noise allowed for in the goal fix

log = logging.getLogger(__name__)


class GoalEstimator:
    """The goal's world bearing from here: seen, remembered, or located."""

    def __init__(self, cfg: CooperativeConfig) -> None:
        self.cfg = cfg
        self._seen: tuple[float, float] | None = None  # (world bearing, time)
        # Light sightings (x, y, unit bearing) for locating the goal, and the fix.
        self._sights: deque[tuple[float, float, float, float]] = deque(maxlen=40)
        self._fix_cache: tuple[tuple[float, float] | None] | None = None

    def bearing(
        self,
        seen_rad: float | None,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> float | None:
        """The goal bearing to steer by: ``seen_rad`` (the light's world bearing now, or
        None when it is not seen) or, out of sight, the fix or the remembered bearing.
        With ``goal_from_centre`` and a fix, the fix's bearing from ``centre_m`` (the
        payload centre), seen or not."""
        cfg = self.cfg
        pos = position_m
        if seen_rad is not None:
            self._seen = (seen_rad, now_s)
            if cfg.goal_fix and pos is not None:
                self._sighting(pos, seen_rad)
                if cfg.goal_from_centre and centre_m is not None and (fix := self.fix()):
                    return math.atan2(fix[1] - centre_m[1], fix[0] - centre_m[0])
            return seen_rad
        if self._seen is None:
            return None
        if (
            cfg.goal_fix
            and pos is not None
            and now_s - self._seen[1] <= cfg.goal_fix_memory_s
            and self._sights
            and math.hypot(pos[0] - self._sights[-1][0], pos[1] - self._sights[-1][1])
            > cfg.goal_fix_after_m
            and (fix := self.fix()) is not None
        ):
            # Out of sight and moved on, so the last bearing is stale: steer toward
            # where the bearings seen so far meet.
            at = centre_m if cfg.goal_from_centre and centre_m is not None else pos
            return math.atan2(fix[1] - at[1], fix[0] - at[0])
        if now_s - self._seen[1] <= cfg.goal_memory_s:
            # Occluded for a moment: the last world bearing of the light is still
            # the best estimate of where the goal is.
            return self._seen[0]
        return None

    def remembered(self, now_s: float) -> float | None:
        """The light's world bearing as last seen, if within ``goal_memory_s`` (not the
        located fix: a bearing this robot saw itself)."""
        if self._seen is None or now_s - self._seen[1] > self.cfg.goal_memory_s:
            return None
        return self._seen[0]

    def _sighting(self, pos: tuple[float, float], bearing: float) -> None:
        """Keep the light's bearing as seen from here (one sighting per 0.25 m moved)."""
        sights = self._sights
        if sights and math.hypot(pos[0] - sights[-1][0], pos[1] - sights[-1][1]) < 0.25:
            return
        sights.append((pos[0], pos[1], math.cos(bearing), math.sin(bearing)))
        self._fix_cache = None

    def fix(self) -> tuple[float, float] | None:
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
                if std <= self.cfg.goal_fix_max_std_m and ahead:
                    fix = (float(g[0]), float(g[1]))
        self._fix_cache = (fix,)
        return fix


class StallDetector:
    """Driving without getting anywhere: not moving, or turning without turning."""

    def __init__(self, cfg: BacktrackConfig) -> None:
        self.cfg = cfg
        # (time, position) samples while driving forward, for stall detection.
        self._track: deque[tuple[float, tuple[float, float]]] = deque()
        # (time, |heading error| in degrees) while turning forward, for turn-stall detection.
        self._turn_track: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        """Forget what was watched (a backtrack episode starts: the robot moves again)."""
        self._track.clear()
        self._turn_track.clear()

    def stalled(self, position_m: tuple[float, float] | None, now_s: float) -> bool:
        """Moved less than ``stall_distance_m`` over the last ``stall_window_s``."""
        window = self.cfg.stall_window_s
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
        return moved < self.cfg.stall_distance_m

    def turn_stalled(self, error_rad: float, now_s: float) -> bool:
        """Driving forward with a large heading error that is not shrinking: this team
        does not turn forward (failed robots dragging on one side turn it the other way)."""
        cfg = self.cfg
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


class GiveUp:
    """Stuck again and again: after ``give_up_after_stalls`` stalls within
    ``give_up_window_s`` the team cannot get past what holds it, and pushing on only
    presses it into an obstacle again: the robot stops driving for good (until a way
    past is found, ``revive``)."""

    def __init__(self, robot_id: int, cfg: BacktrackConfig) -> None:
        self.robot_id = robot_id
        self.cfg = cfg
        self.gave_up = False
        self._stalls: deque[float] = deque()

    def stalled(self, now_s: float) -> None:
        """Count one more stall, at ``now_s``."""
        cfg = self.cfg
        if not cfg.give_up_after_stalls or self.gave_up:
            return
        stalls = self._stalls
        stalls.append(now_s)
        while stalls and now_s - stalls[0] > cfg.give_up_window_s:
            stalls.popleft()
        if len(stalls) >= cfg.give_up_after_stalls:
            self.gave_up = True
            log.warning(
                "robot %d: stuck %d times in %.0f s: the team cannot get past here; "
                "stopping (drive 0) rather than pushing on",
                self.robot_id,
                len(stalls),
                now_s - stalls[0],
            )

    def revive(self) -> None:
        """The team follows a boundary out of the trap (coopnav.core.escape): drive again."""
        if self.gave_up:
            self.gave_up = False
            self._stalls.clear()
            log.warning("robot %d: following the boundary out of the trap", self.robot_id)
