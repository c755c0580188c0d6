"""Escaping traps: the team follows the boundary of what holds it, as one team.

A reactive team that follows the light and its local view stops at the bottom of
a U-shaped trap, in front of a long wall or in a dead end: a local minimum. The
way out is the Bug family's (Lumelsky and Stepanov 1987; DistBug, Kamon and
Rivlin 1997): follow the obstacle's boundary on one side until the team is
nearer the goal than it has ever been, then head for the goal again. Done by a
team, the decision to follow, the side and the moment to leave must be one:

- **An escape episode** has an identity ``(gen, origin)`` like a backtrack
  episode (``coopnav.core.backtrack``): a Lamport generation one above every
  one heard, and the robot that started it. Every message carries the robot's
  current (or last) episode with its side and how long it still lasts on the
  sender's clock (0: it has ended). Of two reports, every robot keeps the one
  with the higher ``rank``: the higher generation, then the lower origin, then
  ended above running, so concurrent starts resolve to the lower-numbered
  robot's side, an ended episode is never taken up again, and a report of an
  older episode (late, or captured and replayed) changes nothing.
- **In a trap**: this robot's progress toward the goal has not set a record
  (by ``escape.progress_m``) for ``escape.stuck_after_s`` of the time it was
  measured while the team avoided an obstacle, and it sees its way to the goal
  blocked (a team that is only slow, as one dragging failed robots, is not
  trapped). Any robot may start the
  episode; the others join it as they hear it.
- **Wedged**: a payload centre that stays within ``escape.progress_m`` of one
  place for ``escape.wedged_after_s`` while following (a corner the payload cannot
  turn out of) starts a new episode on the other side (needs a position).
- **Out**: the robot that finds itself past its record at the start of the
  episode (by ``escape.leave_margin_m``), with its way to the goal clear, ends it
  for everyone; the end spreads
  as the episode did. An episode also ends after ``escape.max_s`` on each
  robot's own clock, so a silent or failed robot never holds the team in it;
  the next one, if the team is still held, follows the other side.
- **Progress** is measured by each robot alone, on its own clock: with a
  position from its HAL, the payload centre's displacement along the light's
  bearing as this robot last saw it (within ``cooperative.goal_memory_s``),
  summed (metres, the change in the distance to the goal; the located fix would
  let the sum drift); without
  one, the light's intensity (its logarithm, which grows as the goal nears),
  while the light is in view. A robot with neither cannot tell that the team is
  trapped, nor that it is out: it starts no episode and ends none, but it
  joins its teammates' episodes and leaves when they do (or at ``max_s``).

While following, a robot that sees the boundary proposes the direction along it
(θ_obs + side·90°), turned away from it when nearer than ``escape.follow_m`` and
toward it when farther; a robot that sees nothing follows the negotiation; when no
robot within the avoidance horizon sees anything (the team rounded a corner) the
robot proposes a turn toward the boundary's side. Backtracking still acts first.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coopnav.core.config import EscapeConfig
from coopnav.core.geometry import wrap
from coopnav.core.types import Mounting, NeighbourState, ObstacleEstimate, RangeScan

_NO_ORIGIN = 1 << 20  # ranks below every robot number
CORRECTION_MAX_RAD = math.radians(45.0)  # the largest turn away from or toward the boundary
# Looking ahead along the boundary: a return within this angle of the heading blocks it,
# and the heading turns away by steps of LOOK_STEP_RAD, at most LOOK_STEPS of them.
LOOK_HALF_WIDTH_RAD = math.radians(20.0)
LOOK_STEP_RAD = math.radians(15.0)
LOOK_STEPS = 7
# How long a robot that lost the boundary goes round the last return it saw (beyond,
# it turns toward its side): about the time to round a wall's end at a follow speed.
CONTACT_MEMORY_S = 15.0


def rank(gen: int, origin: int | None, ended: bool) -> tuple[int, int, bool]:
    """The order of escape reports: generation, then the lower origin, then ended."""
    return (gen, -(_NO_ORIGIN if origin is None else origin), ended)


@dataclass(frozen=True, slots=True)
class EscapeState:
    """What a robot's telemetry says of its escape: following on ``side`` (+1: the
    boundary on the team's right, it turns left; -1 the other way) for ``for_s``
    seconds of its own clock, or not following (``side`` None)."""

    side: int | None = None
    for_s: float | None = None
    gen: int = 0
    origin: int | None = None


class Progress:
    """This robot's progress toward the goal, measured on its own, and its record."""

    def __init__(self) -> None:
        self.value: float | None = None
        self.unit: str | None = None  # "m" (along the goal bearing) or "log_intensity"
        self._centre: tuple[float, float] | None = None
        self.goal_rad: float | None = None  # the goal bearing it last measured along
        self.best = -math.inf

    @property
    def centre(self) -> tuple[float, float] | None:
        """The payload centre last measured (None: no position)."""
        return self._centre

    def measure(
        self,
        centre_m: tuple[float, float] | None,
        goal_rad: float | None,
        intensity: float | None,
    ) -> bool:
        """Update from this step's payload centre (None: no position) and goal bearing,
        or the light's intensity; whether progress was measured this step."""
        if centre_m is not None:
            if self.unit != "m":
                self.unit, self.value, self.best, self._centre = "m", 0.0, 0.0, centre_m
                self.goal_rad = goal_rad
                return goal_rad is not None
            prev, self._centre = self._centre, centre_m
            if goal_rad is None or prev is None or self.value is None:
                return False
            self.goal_rad = goal_rad
            self.value += (centre_m[0] - prev[0]) * math.cos(goal_rad) + (
                centre_m[1] - prev[1]
            ) * math.sin(goal_rad)
        elif intensity is not None and intensity > 0.0:
            if self.unit != "log_intensity":
                self.unit, self.best = "log_intensity", -math.inf
            self.value = math.log(intensity)
        else:
            return False
        self.best = max(self.best, self.value)
        return True


class Escape:
    """This robot's escape episode (own or joined), on its own clock."""

    def __init__(self, robot_id: int, cfg: EscapeConfig, d_max_m: float = 1.5) -> None:
        self.robot_id = robot_id
        self.cfg = cfg
        self.d_max_m = d_max_m  # the range that counts (sensing.d_max_m)
        self.gen = 0  # the episode it is in, or was in last
        self.origin: int | None = None
        self.side = 1
        self.until_s = -math.inf
        self.known_gen = 0
        self.expired = False  # the last episode ran out of time (not left by progress)
        self.progress = Progress()
        self._since_s: float | None = None  # when it began following (own clock)
        self._hit: float | None = None  # its record when it began
        self._mark: float | None = None  # the best progress at the last record
        # Where the payload centre was then, and the goal bearing there (a position only).
        self._mark_at: tuple[tuple[float, float], float] | None = None
        self._stuck_s = 0.0  # time measured while avoiding since then
        self._last_s: float | None = None
        self._anchor: tuple[tuple[float, float], float] | None = None  # (centre, since)
        # The nearest return it last saw while following: (world position, when).
        self._contact: tuple[tuple[float, float], float] | None = None

    def active(self, now_s: float) -> bool:
        return now_s < self.until_s

    def remaining_s(self, now_s: float) -> float:
        return max(0.0, self.until_s - now_s)

    def rank(self, now_s: float) -> tuple[int, int, bool]:
        return rank(self.gen, self.origin, not self.active(now_s))

    def state(self, now_s: float) -> EscapeState:
        if not self.active(now_s) or self._since_s is None:
            return EscapeState(gen=self.gen, origin=self.origin)
        return EscapeState(self.side, now_s - self._since_s, self.gen, self.origin)

    def fields(self, now_s: float) -> dict[str, Any]:
        """This robot's escape in its message (``NeighbourState``'s escape fields; none
        before its first episode)."""
        if self.origin is None:
            return {}
        return {
            "escape_gen": self.gen,
            "escape_origin": self.origin,
            "escape_side": self.side,
            "escape_remaining_s": self.remaining_s(now_s),
        }

    def _begin(self, now_s: float) -> None:
        self._since_s = now_s
        self._anchor = None
        self._hit = self.progress.best if self.progress.value is not None else None
        self._restart_watch()

    def _restart_watch(self) -> None:
        p = self.progress
        self._mark = None if p.value is None else p.best
        at = p.centre
        self._mark_at = None if at is None or p.goal_rad is None else (at, p.goal_rad)
        self._stuck_s = 0.0

    def _advanced(self) -> bool:
        """Whether progress grew by ``progress_m`` past the record at the watch's mark.
        With a position, the payload centre must also have moved that far from where it
        was then, along the goal bearing there: one fixed direction, so a team circling
        at the bottom of a trap (where its summed progress drifts, the light's bearing
        stale while the walls hide it) is not advancing."""
        p, mark, margin = self.progress, self._mark, self.cfg.progress_m
        if mark is None or p.value is None or p.value <= mark + self._margin(margin):
            return False
        if p.unit != "m" or self._mark_at is None or p.centre is None:
            return True
        (x0, y0), g = self._mark_at
        x, y = p.centre
        return (x - x0) * math.cos(g) + (y - y0) * math.sin(g) > margin

    def _end(self) -> None:
        self.until_s = -math.inf
        self._since_s = None
        self._restart_watch()

    def hear(self, neighbours: Sequence[NeighbourState], now_s: float) -> bool:
        """Take the best-ranked escape report heard if it ranks above this robot's own:
        join a running episode, or end (or skip) one the team has ended. Whether this
        robot now follows an episode it did not follow before."""
        was = self.active(now_s)
        best: NeighbourState | None = None
        best_rank = self.rank(now_s)
        for n in neighbours:
            if n.escape_gen > self.known_gen:
                self.known_gen = n.escape_gen
            if n.escape_origin is None:
                continue
            r = rank(n.escape_gen, n.escape_origin, n.escape_remaining_s <= 0.0)
            if r > best_rank:
                best, best_rank = n, r
        if best is None:
            return False
        self.gen, self.origin, self.side = best.escape_gen, best.escape_origin, best.escape_side
        if best.escape_remaining_s > 0.0:
            self.until_s = now_s + best.escape_remaining_s
            self.expired = False
            if not was:
                self._begin(now_s)
            return not was
        self._end()
        self.expired = False
        return False

    def watch(
        self,
        measured: bool,
        avoiding: bool,
        now_s: float,
        side_hint: int,
        way: Callable[[], bool | None] | None = None,
    ) -> bool:
        """This robot's own decisions, once per step after ``hear``: end the episode it
        follows when it is past its record and its way to the goal is clear (no return
        that way within reach; or the episode's time is up), or start one when it is
        trapped and sees its way to the goal blocked (a return that way within reach; a
        team that is only slow is not trapped). ``way``: what it sees of that way (True
        clear, False blocked, None not known, as ``way_to_goal``), asked only when a
        decision needs it; None: taken as clear and as blocked. ``side_hint``: the side
        it would choose (+1 left, -1 right). Whether it started one."""
        dt = 0.0 if self._last_s is None else max(0.0, now_s - self._last_s)
        self._last_s = now_s
        p = self.progress
        if self._since_s is not None and not self.active(now_s):
            self.expired = True  # ran out of time: the next episode takes the other side
            self._end()
        if self.active(now_s):
            if self._hit is None and p.value is not None:
                self._hit = p.best  # joined before it measured anything: from now
            hit, value = self._hit, p.value
            out = hit is not None and value is not None
            past = out and value > hit + self._margin(self.cfg.leave_margin_m)  # type: ignore[operator]
            if measured and past and (way is None or way() is True):
                self._end()
                self.expired = False
                return False
            if not self._wedged(now_s):
                return False
            # Wedged (in a corner the payload cannot turn out of): the other side, as
            # a new episode, so the whole team turns with it.
            self.side = -self.side
            self._start(now_s, self.side)
            return True
        if not measured or p.value is None:
            return False
        if self._mark is None or self._advanced():
            self._restart_watch()
            return False
        if avoiding:
            self._stuck_s += dt
        if self._stuck_s < self.cfg.stuck_after_s or not (way is None or way() is False):
            return False
        self._start(now_s, -self.side if self.expired else side_hint)
        return True

    def _start(self, now_s: float, side: int) -> None:
        self.known_gen = max(self.known_gen, self.gen) + 1
        self.gen, self.origin = self.known_gen, self.robot_id
        self.side = side
        self.expired = False
        self.until_s = now_s + self.cfg.max_s
        self._begin(now_s)

    def _wedged(self, now_s: float) -> bool:
        """The payload centre has stayed within ``progress_m`` of one place for
        ``wedged_after_s`` while following (needs a position)."""
        centre = self.progress.centre
        if centre is None:
            return False
        anchor = self._anchor
        if anchor is None or math.dist(anchor[0], centre) > self.cfg.progress_m:
            self._anchor = (centre, now_s)
            return False
        return now_s - anchor[1] > self.cfg.wedged_after_s

    def _along(self, theta_obs_rad: float, d_obs_m: float) -> float:
        """The tangent to a boundary at ``d_obs_m`` in world direction ``theta_obs_rad``,
        on this episode's side, turned away from it when nearer than ``follow_m`` and
        toward it when farther (by up to ``CORRECTION_MAX_RAD``)."""
        error = (self.cfg.follow_m - d_obs_m) / self.cfg.follow_m
        turn = max(-CORRECTION_MAX_RAD, min(CORRECTION_MAX_RAD, error * CORRECTION_MAX_RAD))
        return theta_obs_rad + self.side * (math.pi / 2 + turn)

    def _margin(self, metres: float) -> float:
        """A distance in the progress measure's unit (the log of the light's intensity
        changes by about ``log_intensity_per_m`` per metre)."""
        if self.progress.unit == "log_intensity":
            return metres * self.cfg.log_intensity_per_m
        return metres

    def proposal(
        self,
        obstacle: ObstacleEstimate | None,
        team_avoiding: bool,
        team_yaw_rad: float,
        scan: RangeScan | None = None,
        yaw_rad: float = 0.0,
        position_m: tuple[float, float] | None = None,
        now_s: float = 0.0,
    ) -> tuple[float, float] | None:
        """(θ_new, weight) while following: along the boundary this robot sees, nothing
        when only teammates see it, and when none does, round the last return this robot
        saw (with a position: ``position_m``, within ``CONTACT_MEMORY_S``) or a turn
        toward its side. Along the boundary is the tangent at the nearest return, turned
        away when nearer than ``follow_m`` and toward it when farther, then turned
        further from the boundary while this robot's ``scan`` (body frame; ``yaw_rad``
        its heading) has a return within ``look_ahead_m`` that way: a payload turns
        early at a concave corner."""
        cfg = self.cfg
        s = self.side
        if obstacle is None:
            if team_avoiding:
                return None
            contact = self._contact
            if position_m is None or contact is None or now_s - contact[1] > CONTACT_MEMORY_S:
                return wrap(team_yaw_rad - s * math.radians(cfg.lost_turn_deg)), 1.0
            # Round the end of what it followed: the last return seen, as a boundary.
            dx, dy = contact[0][0] - position_m[0], contact[0][1] - position_m[1]
            return self._along(math.atan2(dy, dx), math.hypot(dx, dy)), 1.0
        if position_m is not None:
            theta, d = obstacle.theta_obs_rad, obstacle.d_obs_m
            where = (position_m[0] + d * math.cos(theta), position_m[1] + d * math.sin(theta))
            self._contact = (where, now_s)
        heading = self._along(obstacle.theta_obs_rad, obstacle.d_obs_m)
        if scan is not None and scan.ranges_m.size:
            near = scan.ranges_m < min(self.d_max_m, cfg.look_ahead_m)
            bearings = yaw_rad + scan.angles_rad[near]
            for _ in range(LOOK_STEPS):
                off = np.abs(np.angle(np.exp(1j * (bearings - heading))))
                if not (off < LOOK_HALF_WIDTH_RAD).any():
                    break
                heading += s * LOOK_STEP_RAD
        return wrap(heading), 1.0


def side_toward(goal_rad: float | None, heading_rad: float) -> int:
    """The side a robot starting an episode picks: the way the goal lies from the
    team's heading (+1 left, -1 right; left when it is dead ahead or unknown)."""
    if goal_rad is None:
        return 1
    return 1 if wrap(goal_rad - heading_rad) >= 0.0 else -1


def payload_centre(
    position_m: tuple[float, float] | None, team_yaw_rad: float, mounting: Mounting
) -> tuple[float, float] | None:
    """The payload centre, from this robot's position (None: its HAL reports none), the
    team's heading and where the robot is mounted."""
    if position_m is None:
        return None
    c, s = math.cos(team_yaw_rad), math.sin(team_yaw_rad)
    x, y = mounting.x_m, mounting.y_m
    return (position_m[0] - c * x + s * y, position_m[1] - s * x - c * y)


CLEAR_HALF_WIDTH_RAD = math.radians(30.0)  # the way to the goal: this either side of it


def way_to_goal(
    scan: RangeScan | None, yaw_rad: float, goal_rad: float | None, reach_m: float
) -> bool | None:
    """What this robot sees of the way to the goal (world bearing ``goal_rad``): True
    clear, False blocked (a return nearer than ``reach_m`` within 30° of it: DistBug's
    free-range test), None when its ``scan`` (body frame; ``yaw_rad`` its heading)
    does not cover that bearing or the goal is not known."""
    if scan is None or goal_rad is None or not scan.angles_rad.size:
        return None
    rel = np.angle(np.exp(1j * (goal_rad - yaw_rad)))
    lo, hi = float(scan.angles_rad.min()), float(scan.angles_rad.max())
    if not lo - 1e-9 <= rel <= hi + 1e-9:
        return None
    off = np.abs(np.angle(np.exp(1j * (scan.angles_rad - rel))))
    return not bool(((off < CLEAR_HALF_WIDTH_RAD) & (scan.ranges_m < reach_m)).any())
