"""Backtrack episodes: one robot's own, and those it adopts from its neighbours.

The paper (Fig. 4, steps 16-23): "if one team member backtracks, all members
will also backtrack". A flag would never clear (neighbours re-trigger each
other), so an episode is a thing with an identity, a direction and a length:

- **Identity** ``(gen, origin)``: a robot starting an episode gives it the
  generation one above every generation it has heard (a Lamport counter), and
  its own robot number as origin. Every message carries the robot's current
  (or last) episode, active or not, so generations keep growing team-wide.
- **One rule, computed alike by every robot**: of two episodes, the one with
  the higher ``rank`` wins — the higher generation; at equal generations (two
  robots started one in the same round, e.g. the front robot seeing an
  obstacle ahead and the rear robot one behind) the reversing one; then the
  lower origin. A robot adopts a neighbour's active episode only if it ranks
  above the episode it is in or was last in, so an episode is never adopted
  twice and the team converges on one direction.
- **Length as a remaining duration**: a message says how long the episode
  still lasts; the receiver ends it that long after it received the message,
  on its own clock. No robot compares another's clock with its own.

During an episode adopted from a neighbour, a robot's own reading of an
obstacle about to be hit in the direction the episode drives starts an
episode of its own the other way (the next generation, so it wins;
``RobotController`` decides when).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from coopnav.core.types import MotionState, Mounting, NeighbourState, ObstacleEstimate

_NO_ORIGIN = 1 << 20  # ranks below every robot number


def rank(gen: int, direction: int, origin: int | None) -> tuple[int, bool, int]:
    """The order of episodes: generation, then reversing first, then the lower origin."""
    return (gen, direction < 0, -(_NO_ORIGIN if origin is None else origin))


def away_from(
    obstacle: ObstacleEstimate, team_yaw_rad: float, mounting: Mounting, mode: str
) -> int:
    """The direction of an episode that drives away from ``obstacle``: reverse (-1) when
    it is ahead of the payload centre, forward (+1) when it is behind
    (``backtrack.direction = "away_from_obstacle"``; the paper's ``"reverse"`` is -1)."""
    if mode == "reverse":
        return -1
    ahead_of_robot = obstacle.d_obs_m * math.cos(obstacle.theta_obs_rad - team_yaw_rad)
    return -1 if mounting.x_m + ahead_of_robot > 0.0 else 1


class Backtracking:
    """This robot's backtrack episode (own or adopted), on its own clock."""

    def __init__(self, robot_id: int) -> None:
        self.robot_id = robot_id
        self.until_s = -math.inf  # this robot's clock
        self.direction = -1
        self.gen = 0  # the episode it is in, or was in last
        self.origin: int | None = None
        self.known_gen = 0  # the highest generation heard from anyone

    def active(self, now_s: float) -> bool:
        return now_s < self.until_s

    def remaining_s(self, now_s: float) -> float:
        return max(0.0, self.until_s - now_s)

    @property
    def own(self) -> bool:
        """The current (or last) episode is one this robot started."""
        return self.origin == self.robot_id

    def rank(self) -> tuple[int, bool, int]:
        return rank(self.gen, self.direction, self.origin)

    def start(self, now_s: float, direction: int, duration_s: float) -> None:
        """Start an episode of this robot's own, ranked above every one it has heard of."""
        self.known_gen = max(self.known_gen, self.gen) + 1
        self.gen = self.known_gen
        self.origin = self.robot_id
        self.direction = direction
        self.until_s = now_s + duration_s

    def hear(self, neighbours: Sequence[NeighbourState], now_s: float) -> bool:
        """Learn the neighbours' generations and adopt the best-ranked active episode
        among them if it ranks above this robot's; whether it adopted one."""
        best: NeighbourState | None = None
        best_rank = self.rank()
        for n in neighbours:
            if n.episode_gen > self.known_gen:
                self.known_gen = n.episode_gen
            if (
                n.state is MotionState.BACKTRACK
                and n.backtrack_remaining_s > 0.0
                and n.episode_origin is not None
            ):
                r = rank(n.episode_gen, n.backtrack_dir, n.episode_origin)
                if r > best_rank:
                    best, best_rank = n, r
        if best is None:
            return False
        self.gen = best.episode_gen
        self.origin = best.episode_origin
        self.direction = best.backtrack_dir
        self.until_s = now_s + best.backtrack_remaining_s
        return True
