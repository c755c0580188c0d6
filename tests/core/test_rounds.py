"""Rounds within a control period (``negotiation.rounds``): news crosses that many hops a
period, the paper's single round stays the default of configs/paper.toml."""

from __future__ import annotations

import math

import pytest

from coopnav.config_files import load_config
from coopnav.core import ControllerConfig, MotionState, NeighbourState
from coopnav.core.config import NegotiationConfig
from coopnav.core.geometry import circular_std
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.messages import Envelope

from .chain import Chain, perception


def _chain(n: int, rounds: int, **negotiation) -> Chain:
    return Chain(n, ControllerConfig(negotiation=NegotiationConfig(rounds=rounds, **negotiation)))


@pytest.mark.parametrize("rounds", [1, 4, 8])
def test_a_backtrack_crosses_as_many_hops_a_period_as_there_are_rounds(rounds):
    chain = _chain(30, rounds)
    free = perception(goal_rel=0.0)
    chain.round([free] * 30)
    too_close = perception(goal_rel=0.0, obstacle_rel=0.0, d_obs=0.1)
    first: dict[int, int] = {}
    for k in range(40):
        outs = chain.round([too_close if k == 0 else free] + [free] * 29)
        for i, o in enumerate(outs):
            if o.state is MotionState.BACKTRACK:
                first.setdefault(i, k)
    # Robot 0 starts it in period 0 and each period carries it `rounds` hops: the robots
    # drive the state their period's last round left.
    assert [first[i] for i in range(30)] == [i // rounds for i in range(30)]
    for _ in range(int(chain.cfg.backtrack.duration_s * 20) + 40):
        outs = chain.round([free] * 30)
    assert all(o.state is MotionState.FORWARD for o in outs)  # and it still ends


def test_heading_news_reaches_the_far_end_of_a_chain_sooner_and_the_chain_agrees_better():
    # Robot 0 sees an obstacle ahead-right; the others see only the goal straight ahead.
    avoider = perception(goal_rel=0.0, obstacle_rel=-0.4, d_obs=0.8)
    free = perception(goal_rel=0.0)
    spread = {}
    for rounds in (1, 8):
        chain = _chain(12, rounds)
        for _ in range(5):
            chain.round([avoider] + [free] * 11)
        far = chain.headings[-1]
        if rounds == 1:
            assert far == 0.0  # 5 periods: 5 hops of 11, robot 11 has heard nothing
        else:
            assert far > math.radians(0.3)  # 40 hops: turned toward the avoider's side
        for _ in range(60):
            chain.round([avoider] + [free] * 11)
        spread[rounds] = circular_std(chain.headings)
    assert spread[8] < 0.6 * spread[1]


def test_relay_before_the_first_round_sends_nothing_and_drive_takes_the_last_round():
    chain = _chain(2, 2)
    robot = chain.robots[0]
    assert robot.relay([], 0.0) is None
    with pytest.raises(RuntimeError, match="drive"):
        robot.drive(0.0)
    first = robot.negotiate(perception(goal_rel=0.0, obstacle_rel=0.0, d_obs=0.5), [], 0.0)
    relayed = robot.relay([], 0.0)
    assert relayed is not None and relayed.avoid_hops == 0  # it still sees its obstacle
    assert relayed.d_obs_m == first.d_obs_m and relayed.informed
    # A neighbour's backtrack is adopted in a relay round, its heading mediated, and the
    # robot drives what the last round left: backtracking, toward the mediated heading.
    other = chain.robots[1]
    backing = NeighbourState(
        0, 1.0, 0.1, MotionState.BACKTRACK, 2.0, -1, episode_gen=5, episode_origin=0
    )
    alone = other.negotiate(perception(goal_rel=0.0), [], 0.0)
    assert alone.state is MotionState.FORWARD
    got = other.relay([backing], 0.0)
    assert got is not None and got.state is MotionState.BACKTRACK and got.episode_gen == 5
    assert got.theta_social_rad != alone.theta_social_rad
    out = other.drive(0.0)
    assert out.state is MotionState.BACKTRACK and out.message == got
    assert out.theta_social_rad == got.theta_social_rad
    assert other.relay([], 0.0).avoid_hops is None  # sees nothing, hears no avoider


def test_the_paper_has_one_round_and_rounds_are_bounded():
    assert load_config("configs/paper.toml").negotiation.rounds == 1
    for bad in (0, 17):
        with pytest.raises(ValueError, match="rounds"):
            NegotiationConfig(rounds=bad)


def _env(seq: int) -> Envelope:
    return Envelope("t", 1, seq, 0.0, NeighbourState(0, 0.0, None), (0.0, 0.0))


@pytest.mark.parametrize(
    ("latency", "rounds", "after"), [(1, 1, 1), (1, 4, 1), (2, 4, 5), (0, 4, 0)]
)
def test_in_memory_latency_is_the_next_round_then_whole_ticks(latency, rounds, after):
    net = InMemoryNetwork("t", 2, latency_ticks=latency, rounds=rounds)
    rx = net.endpoint(1)
    net.endpoint(0).publish(_env(1))
    for k in range(after + 1):
        got = rx.heard(None, 0.0)
        assert bool(got) == (k >= after), (k, got)
        net.step()
    with pytest.raises(ValueError, match="rounds"):
        InMemoryNetwork("t", 2, rounds=0)


@pytest.mark.parametrize("relay_escape_heading", [False, True])
def test_a_relay_during_an_escape_keeps_the_first_rounds_heading_unless_asked(
    relay_escape_heading,
):
    chain = _chain(2, 4, relay_escape_heading=relay_escape_heading)
    robot = chain.robots[1]
    first = robot.negotiate(perception(goal_rel=0.0), [], 0.0)
    turned = NeighbourState(0, 1.2, None)
    # A neighbour far off its heading and in an escape episode: the robot joins the
    # episode in the relay round (its news is relayed either way).
    escaping = NeighbourState(
        0, 1.2, None, escape_gen=1, escape_origin=0, escape_side=1, escape_remaining_s=5.0
    )
    got = robot.relay([escaping], 0.0)
    assert got is not None and got.escape_gen == 1 and got.escape_remaining_s > 0.0
    if relay_escape_heading:
        assert got.theta_social_rad != pytest.approx(first.theta_social_rad)
    else:
        assert got.theta_social_rad == first.theta_social_rad
    assert robot.drive(0.0).theta_social_rad == got.theta_social_rad
    # Outside an episode a relay mediates the heading as before.
    other = _chain(2, 4, relay_escape_heading=relay_escape_heading).robots[1]
    alone = other.negotiate(perception(goal_rel=0.0), [], 0.0)
    assert other.relay([turned], 0.0).theta_social_rad != pytest.approx(alone.theta_social_rad)


@pytest.mark.parametrize("escaping", [True, False])
def test_while_escaping_the_heading_is_mediated_with_the_nearest_few(escaping):
    episode = (
        {"escape_gen": 1, "escape_origin": 0, "escape_side": 1, "escape_remaining_s": 5.0}
        if escaping
        else {}
    )
    # Four neighbours heard, nearest first: the two nearest along the robot's own
    # heading, the two farther ones far off it.
    heard = [NeighbourState(1, 0.0, None, **episode), NeighbourState(2, 0.0, None)]
    heard += [NeighbourState(3, 1.2, None), NeighbourState(4, 1.2, None)]
    theta = {}
    for k in (0, 2):
        robot = _chain(5, 1, max_neighbours=4, escape_max_neighbours=k).robots[0]
        out = robot.negotiate(perception(goal_rel=0.0), heard, 0.0)
        assert (out.escape_gen == 1) is escaping  # the episode is joined either way
        theta[k] = out.theta_social_rad
    if escaping:
        # With the nearest two only, the far-off pair does not pull the heading.
        assert abs(theta[2]) < 0.5 * abs(theta[0])
    else:
        assert theta[2] == theta[0]


def test_the_escape_limits_are_bounded():
    for bad in (-1, 17):
        with pytest.raises(ValueError, match="escape_max_neighbours"):
            NegotiationConfig(escape_max_neighbours=bad)
