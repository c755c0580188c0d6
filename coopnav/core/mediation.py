"""Social mediation (the paper's Fig. 4, reconstructed) and the baseline schemes.

Each scheme maps (self, neighbours) to the robot's new θ_social. Backtrack
propagation (``coopnav.core.backtrack``) is shared by every scheme except
``none``: one robot's backtrack reaches the whole team within one hop per
round, resolves to one direction, and still ends.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from coopnav.core.behaviours import proximity_weight
from coopnav.core.config import InfluenceTable, NegotiationConfig
from coopnav.core.geometry import circular_mean
from coopnav.core.types import NeighbourState


def degree_of_influence(
    w_self: float, w_other: float, beta: float, gamma: float, table: InfluenceTable
) -> float:
    """Rule table for λ (Fig. 5, reconstructed), favouring robots nearer obstacles.

    1. I am avoiding (w_self >= β) and the other sees nothing of note (w_other < β):
       its angle is not used (λ = ignore).
    2. The other is nearer an obstacle than me by at least γ: λ = high.
    3. I am nearer an obstacle than the other by at least γ: λ = low.
    4. Otherwise we are peers: λ = peer (the same λ I give myself).
    """
    if w_self >= beta and w_other < beta:
        return table.ignore
    if w_other - w_self >= gamma:
        return table.high
    if w_self - w_other >= gamma:
        return table.low
    return table.peer


@dataclass(frozen=True, slots=True)
class MediationResult:
    theta_social_rad: float
    neighbours_used: tuple[int, ...]


def select_neighbours(
    neighbours: Sequence[NeighbourState], max_neighbours: int
) -> list[NeighbourState]:
    """At most ``max_neighbours``, in the order given (the bus sorts nearest first)."""
    return list(neighbours[:max_neighbours])


def _paper(
    me: NeighbourState, others: list[NeighbourState], cfg: NegotiationConfig, d_max_m: float
) -> tuple[float, tuple[int, ...]]:
    w_self = proximity_weight(me.d_obs_m, d_max_m)
    angles = [me.theta_social_rad]
    weights = [cfg.influence.peer]
    used = []
    for n in others:
        lam = degree_of_influence(
            w_self, proximity_weight(n.d_obs_m, d_max_m), cfg.beta, cfg.gamma, cfg.influence
        )
        if lam > 0.0:
            angles.append(n.theta_social_rad)
            weights.append(lam)
            used.append(n.robot_id)
    return circular_mean(angles, weights), tuple(used)


def _average(
    me: NeighbourState, others: list[NeighbourState], cfg: NegotiationConfig, d_max_m: float
) -> tuple[float, tuple[int, ...]]:
    angles = [me.theta_social_rad] + [n.theta_social_rad for n in others]
    return circular_mean(angles), tuple(n.robot_id for n in others)


def _ferrante(
    me: NeighbourState, others: list[NeighbourState], cfg: NegotiationConfig, d_max_m: float
) -> tuple[float, tuple[int, ...]]:
    # Ferrante et al. (2010): an informed (stubborn) robot keeps its own
    # preference; a social robot adopts the mean of its stubborn neighbours,
    # or of all its neighbours when none is stubborn (so information spreads).
    if me.informed or not others:
        return me.theta_social_rad, ()
    stubborn = [n for n in others if n.informed]
    chosen = stubborn or others
    return circular_mean([n.theta_social_rad for n in chosen]), tuple(n.robot_id for n in chosen)


def _none(
    me: NeighbourState, others: list[NeighbourState], cfg: NegotiationConfig, d_max_m: float
) -> tuple[float, tuple[int, ...]]:
    return me.theta_social_rad, ()


Scheme = Callable[
    [NeighbourState, list[NeighbourState], NegotiationConfig, float], tuple[float, tuple[int, ...]]
]
SCHEMES: dict[str, Scheme] = {
    "paper": _paper,
    "average": _average,
    "ferrante": _ferrante,
    "none": _none,
}


def mediate(
    me: NeighbourState,
    neighbours: Sequence[NeighbourState],
    cfg: NegotiationConfig,
    d_max_m: float,
    escaping: bool = False,
) -> MediationResult:
    """One round of social mediation of the heading for the robot whose own state is
    ``me`` (Fig. 4 steps 1-15). Backtrack episodes (steps 16-23) are
    ``coopnav.core.backtrack``'s.

    ``escaping``: the robot follows a trap's boundary; it mediates with at most
    ``cfg.escape_max_neighbours`` (the nearest). Mediated with many, the robots'
    headings become one: the differences between them, which turn a rigid payload out
    of a concave corner, are averaged away (docs/algorithm.md, 'Rounds within a
    period')."""
    limit = cfg.max_neighbours
    if escaping and cfg.escape_max_neighbours:
        limit = min(limit, cfg.escape_max_neighbours)
    others = select_neighbours(neighbours, limit)
    theta, used = SCHEMES[cfg.scheme](me, others, cfg, d_max_m)
    return MediationResult(theta, used)
