"""Cooperative transport behaviour (the paper's Fig. 6, reconstructed).

Combines go-to-goal, avoid-obstacle and social mediation by subsumption into
the heading the robot proposes before negotiating (``proposed_heading``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from coopnav.core.behaviours import obstacle_avoid_angle, repulsion_angle
from coopnav.core.config import ControllerConfig
from coopnav.core.types import NeighbourState, ObstacleEstimate


def avoid_hops(
    obstacle: ObstacleEstimate | None, neighbours: Sequence[NeighbourState], horizon_hops: int
) -> int | None:
    """Hops to the nearest robot that sees an obstacle (0 = me), None beyond the horizon.

    A distance-vector count: when the avoider stops seeing its obstacle, stale
    counts keep growing by one per round until they pass the horizon, so the
    news always expires.
    """
    if obstacle is not None:
        return 0
    heard = [n.avoid_hops for n in neighbours if n.avoid_hops is not None]
    if not heard:
        return None
    hops = min(heard) + 1
    return hops if hops <= horizon_hops else None


def proposed_heading(
    goal_rad: float | None,
    obstacle: ObstacleEstimate | None,
    team_avoiding: bool,
    cfg: ControllerConfig,
    current_rad: float | None = None,
) -> tuple[float, float] | None:
    """(θ_new, weight) of Fig. 6, or ``None`` when this robot has nothing to add.

    The caller updates ``θ_social ← blend(θ_social, θ_new, α·weight)``.

    - obstacle and goal (steps 8-11): Eq. 2, goal blended with the repulsion
      direction by proximity weight;
    - obstacle, no goal (step 13): away from the obstacle, θ_obs + π (turned
      toward the side of the current heading ``current_rad`` with tangent
      repulsion), with the update weighted by the proximity weight
      (``cooperative.away_update_weighted``): a barely-seen obstacle turns the
      team slowly, a close one quickly. (The paper turns straight to
      θ_obs + π, which sends a team that glimpses an obstacle at the edge of
      its range into a U-turn.);
    - goal, no obstacle (steps 3-7, 17): the goal bearing — misalignment
      correction — unless the team is avoiding an obstacle (a robot within the
      avoidance horizon sees one), because obstacle avoidance takes precedence
      over misalignment correction;
    - neither: nothing; the robot follows the negotiation.
    """
    tangent = (
        math.radians(cfg.cooperative.tangent_deg) if cfg.cooperative.repulsion == "tangent" else 0.0
    )
    if obstacle is not None:
        if goal_rad is None:
            away = repulsion_angle(obstacle.theta_obs_rad, current_rad, tangent)
            return away, obstacle.weight if cfg.cooperative.away_update_weighted else 1.0
        away = repulsion_angle(obstacle.theta_obs_rad, goal_rad, tangent)
        return obstacle_avoid_angle(goal_rad, away, obstacle.weight), 1.0
    if goal_rad is not None and not team_avoiding:
        return goal_rad, 1.0
    return None
