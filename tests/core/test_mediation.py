import math

import pytest

from coopnav.core import ControllerConfig, MotionState, NeighbourState
from coopnav.core.config import InfluenceTable, NegotiationConfig
from coopnav.core.geometry import angle_diff, circular_mean, circular_std
from coopnav.core.mediation import degree_of_influence, mediate

from .chain import Chain, perception

TABLE = InfluenceTable()


@pytest.mark.parametrize(
    ("w_self", "w_other", "expected"),
    [
        (0.5, 0.0, TABLE.ignore),  # I avoid, it sees nothing: not used
        (0.0, 0.6, TABLE.high),  # it is much nearer an obstacle
        (0.2, 0.7, TABLE.high),
        (0.7, 0.2, TABLE.low),  # I am much nearer
        (0.4, 0.5, TABLE.peer),
        (0.0, 0.0, TABLE.peer),
    ],
)
def test_rule_table(w_self, w_other, expected):
    assert degree_of_influence(w_self, w_other, 0.05, 0.2, TABLE) == expected


def test_influence_is_monotone_in_the_others_proximity():
    lams = [degree_of_influence(0.3, w / 20, 0.05, 0.2, TABLE) for w in range(21)]
    # Past the β gate, a neighbour nearer an obstacle never gets less influence.
    gated = [lam for w, lam in zip(range(21), lams, strict=True) if w / 20 >= 0.05]
    assert gated == sorted(gated)


def _n(i, theta, d=None, state=MotionState.FORWARD, remaining=0.0, informed=False, gen=0):
    return NeighbourState(
        i,
        theta,
        d,
        state,
        backtrack_remaining_s=remaining,
        episode_gen=gen,
        episode_origin=i if remaining > 0.0 else None,
        informed=informed,
    )


def test_only_max_neighbours_are_used():
    cfg = NegotiationConfig(scheme="average", max_neighbours=2)
    me = _n(0, 0.0)
    r = mediate(me, [_n(1, 0.3), _n(2, 0.3), _n(3, 3.0)], cfg, 1.5)
    assert r.neighbours_used == (1, 2)
    assert r.theta_social_rad == pytest.approx(circular_mean([0.0, 0.3, 0.3]), abs=1e-12)


def test_ferrante_stubborn_keeps_social_follows_stubborn():
    cfg = NegotiationConfig(scheme="ferrante")
    stubborn = mediate(_n(0, 0.0, informed=True), [_n(1, 1.0, informed=True)], cfg, 1.5)
    assert stubborn.theta_social_rad == 0.0
    social = mediate(_n(0, 0.0), [_n(1, 1.0, informed=True), _n(2, -1.0)], cfg, 1.5)
    assert social.theta_social_rad == pytest.approx(1.0)
    no_info = mediate(_n(0, 0.0), [_n(1, 0.4), _n(2, 0.2)], cfg, 1.5)
    assert no_info.theta_social_rad == pytest.approx(0.3, abs=1e-3)


def test_none_scheme_ignores_neighbours_and_backtracks():
    cfg = NegotiationConfig(scheme="none")
    backing = _n(1, 2.0, 0.1, MotionState.BACKTRACK, 5.0, gen=1)
    r = mediate(_n(0, 0.1), [backing], cfg, 1.5)
    assert r.theta_social_rad == 0.1
    robot = Chain(1, ControllerConfig(negotiation=cfg)).robots[0]
    assert robot.step(perception(), [backing], 0.0).state is MotionState.FORWARD
    robot = Chain(1, ControllerConfig()).robots[0]
    assert robot.step(perception(), [backing], 0.0).state is MotionState.BACKTRACK


def test_chain_of_three_one_sees_obstacle_biases_heading_toward_its_avoidance():
    # Robot 0 sees an obstacle ahead-right at 0.8 m; all see the goal straight ahead.
    cfg = ControllerConfig()
    chain = Chain(3, cfg)
    obstacle_rel = -0.4
    p_avoider = perception(goal_rel=0.0, obstacle_rel=obstacle_rel, d_obs=0.8)
    p_free = perception(goal_rel=0.0)
    rounds_to_converge = None
    for k in range(120):
        chain.round([p_avoider, p_free, p_free])
        if circular_std(chain.headings) < math.radians(5.0) and rounds_to_converge is None:
            rounds_to_converge = k + 1
    assert rounds_to_converge is not None and rounds_to_converge <= 60
    avoider_target = chain.outputs[0].theta_social_rad
    # The avoider turns left, away from an obstacle on its right.
    assert avoider_target > math.radians(10)
    for h in chain.headings:
        # Everyone is closer to the avoider's direction than to the goal's (0 rad).
        assert abs(angle_diff(h, avoider_target)) < abs(angle_diff(h, 0.0))
    assert circular_std(chain.headings) < math.radians(5.0)


@pytest.mark.parametrize("scheme", ["paper", "average", "ferrante"])
def test_backtrack_reaches_every_robot_of_a_chain_of_15(scheme):
    cfg = ControllerConfig(negotiation=NegotiationConfig(scheme=scheme))
    chain = Chain(15, cfg)
    free = perception(goal_rel=0.0)
    chain.round([free] * 15)
    too_close = perception(goal_rel=0.0, obstacle_rel=0.0, d_obs=0.1)
    reached = set()
    states_per_round = []
    for k in range(40):
        ps = [too_close if k == 0 else free] + [free] * 14
        outs = chain.round(ps)
        states_per_round.append([o.state for o in outs])
        reached |= {i for i, o in enumerate(outs) if o.state is MotionState.BACKTRACK}
    assert reached == set(range(15))
    # One hop per round: robot i starts backtracking in round i.
    first = [
        next(k for k, s in enumerate(states_per_round) if s[i] is MotionState.BACKTRACK)
        for i in range(15)
    ]
    assert first == list(range(15))
    # And it ends: the episode's end time propagates, nobody re-triggers it.
    for _ in range(int(cfg.backtrack.duration_s * 60) + 5):
        outs = chain.round([free] * 15)
    assert all(o.state is MotionState.FORWARD for o in outs)
    # Everyone drives the same way as the robot that saw the obstacle (away from it).
    assert {r.episodes.direction for r in chain.robots} == {-1}


def test_no_obstacle_conflicting_goals_converge_to_their_mean():
    # Nobody sees the light; three robots start with different headings.
    starts = [math.radians(-30), math.radians(10), math.radians(50)]
    chain = Chain(3, ControllerConfig(), initial_headings=starts)
    blind = perception()
    for _ in range(200):
        chain.round([blind] * 3)
    assert circular_std(chain.headings) < math.radians(0.5)
    # The chain's mean (robot 1 weighs in twice as often) lies between the extremes,
    # near the plain mean of the starts.
    mean = chain.headings[1]
    assert math.radians(-30) < mean < math.radians(50)
    assert abs(angle_diff(mean, math.radians(10))) < math.radians(8)


def test_conflicting_goal_bearings_settle_between_them():
    # Each robot sees the light at a different bearing (noisy sensors).
    chain = Chain(3, ControllerConfig())
    bearings = [math.radians(-20), 0.0, math.radians(20)]
    for _ in range(300):
        chain.round([perception(goal_rel=b) for b in bearings])
    assert abs(angle_diff(chain.headings[1], 0.0)) < math.radians(1)
    assert circular_std(chain.headings) < math.radians(12)


def test_headings_converge_across_the_wrap():
    # 170, -170 and 178 deg: 20 deg apart across +-180. The negotiation brings them
    # together there (a mean through 0 deg would be the wrong way round).
    starts = [math.radians(170), math.radians(-170), math.radians(178)]
    chain = Chain(3, ControllerConfig(), initial_headings=starts)
    for _ in range(200):
        chain.round([perception()] * 3)
    assert circular_std(chain.headings) < math.radians(0.5)
    for h in chain.headings:
        assert abs(angle_diff(h, math.pi)) < math.radians(10)
    # Without negotiation the spread stays what it was.
    alone = Chain(3, ControllerConfig(negotiation=NegotiationConfig(scheme="none")), starts)
    for _ in range(200):
        alone.round([perception()] * 3)
    assert circular_std(alone.headings) > math.radians(8)
