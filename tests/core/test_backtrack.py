"""Uniform backtracking (the paper: "if one team member backtracks, all members will also
backtrack"): concurrent episodes resolve to one direction, a robot's own reading of an
obstacle in the way is acted on during an adopted episode, and adopting an episode
starts the stall watch over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav.core import ControllerConfig, LightReading, MotionState, Perception, RangeScan
from coopnav.core.backtrack import Backtracking, rank
from coopnav.core.types import NeighbourState

from .chain import Chain

ANGLES = np.linspace(-math.pi, math.pi, 73)[:-1]  # all round, 5 degrees apart


def _scan(bearing_rad: float | None = None, d_m: float = 1.0) -> RangeScan:
    ranges = np.full(ANGLES.shape, np.inf)
    if bearing_rad is not None:
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (ANGLES - bearing_rad))))))
        ranges[i] = d_m
    return RangeScan(ANGLES, ranges)


def _p(bearing_rad: float | None = None, d_m: float = 1.0, xy=None) -> Perception:
    return Perception(0.0, _scan(bearing_rad, d_m), LightReading(0.0), xy)


FREE = _p()
AHEAD_CLOSE = _p(0.0, 0.1)  # front robot: an obstacle 10 cm ahead
BEHIND_CLOSE = _p(math.pi, 0.05)  # rear robot: an obstacle 5 cm behind


def _dirs(chain: Chain) -> list[int | None]:
    """Each robot's episode direction, None where it is not backtracking."""
    return [
        o.message.backtrack_dir if o.state is MotionState.BACKTRACK else None for o in chain.outputs
    ]


def test_concurrent_episodes_resolve_to_one_direction_for_the_whole_team() -> None:
    # Case 1: in the same round the front robot sees an obstacle ahead (reverse) and the
    # rear robot one behind (forward). Both episodes have the same generation; the rule
    # every robot computes alike (reversing first) picks one for the whole team.
    chain = Chain(3)
    chain.round([FREE] * 3)
    chain.round([AHEAD_CLOSE, FREE, BEHIND_CLOSE])
    assert _dirs(chain) == [-1, None, 1]
    seen = []
    for _ in range(int(60 * chain.cfg.backtrack.duration_s) + 10):
        chain.round([FREE] * 3)
        seen.append(_dirs(chain))
    # After the news has crossed the team (two hops), every robot reverses, to the end.
    backing = [d for d in seen[2:] if any(x is not None for x in d)]
    assert len(backing) >= 55
    assert all(d == [-1, -1, -1] for d in backing[:-3]), backing[:5]
    assert seen[-1] == [None, None, None]  # and the episode ends
    assert {r.episodes.origin for r in chain.robots} == {0}


def test_the_rule_is_the_same_whoever_computes_it() -> None:
    a = rank(3, -1, 0)
    assert rank(4, 1, 9) > a  # a later generation wins whatever its direction
    assert a > rank(3, 1, 0)  # at equal generations, reversing
    assert rank(3, -1, 1) < a  # then the lower origin
    mine = Backtracking(2)
    heard = [
        NeighbourState(
            0,
            0.0,
            state=MotionState.BACKTRACK,
            backtrack_remaining_s=0.5,
            backtrack_dir=1,
            episode_gen=3,
            episode_origin=0,
        ),
        NeighbourState(
            1,
            0.0,
            state=MotionState.BACKTRACK,
            backtrack_remaining_s=0.9,
            backtrack_dir=-1,
            episode_gen=3,
            episode_origin=1,
        ),
    ]
    for order in (heard, heard[::-1]):
        b = Backtracking(2)
        assert b.hear(order, now_s=10.0)
        assert (b.origin, b.direction, b.gen) == (1, -1, 3)
        assert b.until_s == pytest.approx(10.9)  # the remaining duration, from receipt
    # The episode it is in is never adopted again (no ping-pong between neighbours).
    assert mine.hear(heard, 0.0)
    assert not mine.hear(heard, 0.5)


def test_an_obstacle_in_the_way_during_an_adopted_episode_turns_the_team_round() -> None:
    # Case 2: the team reverses on the front robot's episode; 10 rounds in, the rear
    # robot finds an obstacle 5 cm behind it. It acts on it at once (driving on would
    # push it in): the whole team drives forward within two hops.
    chain = Chain(3)
    chain.round([FREE] * 3)
    chain.round([AHEAD_CLOSE, FREE, FREE])
    for _ in range(10):
        chain.round([FREE] * 3)
    assert _dirs(chain) == [-1, -1, -1]
    chain.round([FREE, FREE, BEHIND_CLOSE])
    assert _dirs(chain)[2] == 1
    chain.round([FREE] * 3)
    chain.round([FREE] * 3)
    assert _dirs(chain) == [1, 1, 1]
    # An obstacle beside (not in the way of) the episode changes nothing.
    side = _p(math.pi / 2, 0.1)
    chain.round([side, FREE, FREE])
    assert _dirs(chain) == [1, 1, 1]


def test_a_team_between_two_obstacles_does_not_turn_round_at_every_reading() -> None:
    # The front robot backs off an obstacle ahead; the rear one sees another 0.2 m behind
    # (too close, but not about to be hit): the team goes on with the episode rather
    # than turning round and back every few rounds.
    chain = Chain(3)
    chain.round([FREE] * 3)
    chain.round([AHEAD_CLOSE, FREE, FREE])
    behind = _p(math.pi, 0.2)
    seen = []
    for _ in range(150):  # both readings stay: 2.5 s, episodes come and go
        chain.round([AHEAD_CLOSE, FREE, behind])
        seen.append(_dirs(chain))
    # The rear robot's own concurrent episode (forward) loses to the reversing one
    # within the two hops the news takes; from then on the team reverses as one.
    assert all(d == [-1, -1, -1] for d in seen[3:]), seen[:6]


def test_adopting_an_episode_starts_the_stall_watch_over() -> None:
    # Case 3: robot 1 drives but does not move (pinned) and hears robot 0's episode 2.5 s
    # in. Its position history from before the episode must not make it start a reverse
    # of its own (which its neighbours would adopt) as soon as the episode is over.
    cfg = ControllerConfig()
    window = cfg.backtrack.stall_window_s
    chain = Chain(2, cfg)
    pinned = _p(xy=(0.0, 0.0))
    k_adopt = int(2.5 * 60)
    own = []
    for k in range(int(7.0 * 60)):
        moving = (0.5 + 0.01 * k, 0.0)  # robot 0 is not stuck
        front = _p(0.0, 0.1, moving) if k == k_adopt else _p(xy=moving)
        chain.round([front, pinned])
        r = chain.robots[1]
        if r.episodes.origin == 1 and not own:
            own.append(k / 60)
    adopted_at = (k_adopt + 1) / 60
    # Robot 1 adopted robot 0's episode; its own stall reverse comes only after a whole
    # watch of not moving counted from then (not from t = 0).
    assert own, "a pinned robot must still notice that it is stuck"
    assert own[0] >= adopted_at + 0.9 * window - 1e-9, (own, adopted_at)


def test_an_episode_is_heard_as_remaining_duration_not_as_a_time() -> None:
    # Two robots whose clocks differ by 1000 s: the second still backtracks for the
    # episode's remaining duration on its own clock.
    b = Backtracking(1)
    n = NeighbourState(
        0,
        0.0,
        state=MotionState.BACKTRACK,
        backtrack_remaining_s=0.8,
        backtrack_dir=-1,
        episode_gen=1,
        episode_origin=0,
    )
    assert b.hear([n], now_s=-1000.0)
    assert b.active(-999.3) and not b.active(-999.2 + 1e-9)
