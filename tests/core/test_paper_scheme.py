"""The paper's scheme, part by part, against values worked out by hand in the test:
social mediation (Fig. 4-5), the repulsion of Eq. 2, and the fuzzy controller (Fig. 8-10)
against a reference written here from the rule table and membership functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav.config_files import load_config
from coopnav.core import ControllerConfig, MotionState, NeighbourState
from coopnav.core.config import NegotiationConfig
from coopnav.core.fuzzy import FuzzyInference
from coopnav.core.fuzzy_rules import FuzzyConfig
from coopnav.core.mediation import mediate

from .chain import Chain, perception

D_MAX = 1.5  # w = 1 - d / 1.5
CFG = NegotiationConfig(scheme="paper", max_neighbours=4)  # beta 0.05, gamma 0.2


def _n(i: int, theta: float, d: float | None) -> NeighbourState:
    return NeighbourState(i, theta, d, MotionState.FORWARD)


def _mean(angles: list[float], weights: list[float]) -> float:
    """The weighted circular mean, by hand."""
    x = sum(w * math.cos(a) for a, w in zip(angles, weights, strict=True))
    y = sum(w * math.sin(a) for a, w in zip(angles, weights, strict=True))
    return math.atan2(y, x)


def test_mediation_weighs_each_neighbour_by_the_rule_table() -> None:
    # Me: an obstacle 0.9 m away, w = 0.4 >= beta: I am avoiding.
    me = _n(0, 0.0, 0.9)
    others = [
        _n(1, 0.5, None),  # sees nothing (w = 0 < beta): not used while I avoid
        _n(2, 1.0, 0.45),  # w = 0.7, 0.3 nearer than me (>= gamma): high, 4
        _n(3, -0.6, 1.3),  # w = 0.133, 0.267 farther (>= gamma): low, 0.25
        _n(4, 0.2, 0.8),  # w = 0.467, 0.067 nearer (< gamma): peer, 1
    ]
    r = mediate(me, others, CFG, D_MAX)
    assert r.neighbours_used == (2, 3, 4)
    expect = _mean([0.0, 1.0, -0.6, 0.2], [1.0, 4.0, 0.25, 1.0])
    assert r.theta_social_rad == pytest.approx(expect, abs=1e-12)


@pytest.mark.parametrize(
    ("d_self", "d_other", "weight"),
    [
        # beta: a neighbour that sees nothing of note (w < 0.05) is ignored only while
        # I avoid (w_self >= 0.05).
        (1.41, None, 0.0),  # w_self = 0.06: avoiding; it sees nothing
        (1.41, 1.44, 0.0),  # it sees something, barely: w = 0.04 < beta
        (1.41, 1.42, 1.0),  # w = 0.053 >= beta: used, a peer
        (1.44, None, 1.0),  # w_self = 0.04: not avoiding, so a peer
        # gamma: 0.2 of weight (0.3 m) separates "much nearer" from a peer.
        (1.2, 0.86, 4.0),  # 0.2 vs 0.427: 0.227 nearer: high
        (1.2, 0.93, 1.0),  # 0.2 vs 0.38: 0.18 nearer: peer
        (0.86, 1.2, 0.25),  # I am 0.227 nearer: low
        (0.93, 1.2, 1.0),  # I am 0.18 nearer: peer
    ],
)
def test_beta_and_gamma_on_both_sides(d_self, d_other, weight) -> None:
    r = mediate(_n(0, 0.0, d_self), [_n(1, 1.2, d_other)], CFG, D_MAX)
    if weight == 0.0:
        assert r.neighbours_used == () and r.theta_social_rad == 0.0
    else:
        assert r.neighbours_used == (1,)
        expect = _mean([0.0, 1.2], [1.0, weight])
        assert r.theta_social_rad == pytest.approx(expect, abs=1e-12)


def test_opposite_headings_that_cancel_keep_the_most_influential() -> None:
    # Two peers exactly opposite: the vectors cancel; the mean keeps the first (mine).
    assert mediate(_n(0, 0.0, None), [_n(1, math.pi, None)], CFG, D_MAX).theta_social_rad == 0.0
    # A neighbour much nearer an obstacle (high influence) outweighs me.
    me = _n(0, 0.0, None)
    near = _n(1, math.pi / 2, 0.3)
    r = mediate(me, [near], CFG, D_MAX)
    assert r.theta_social_rad == pytest.approx(_mean([0.0, math.pi / 2], [1.0, 4.0]))
    r = mediate(_n(0, 0.0, 0.3), [_n(1, math.pi, 0.3), _n(2, 0.0, None)], CFG, D_MAX)
    # Me (w 0.8) and robot 1 (w 0.8, a peer) cancel; robot 2 sees nothing: ignored. The
    # mean falls back to the most influential heading, mine (the first of equals).
    assert r.neighbours_used == (1,)
    assert r.theta_social_rad == 0.0


def test_opposite_repulsion_through_the_controller() -> None:
    # The goal straight ahead, an obstacle 30 deg to the left at 0.75 m (w = 0.5): Eq. 2
    # blends the goal with theta_obs + pi (the paper's repulsion) as unit vectors.
    cfg = ControllerConfig.model_validate({"cooperative": {"repulsion": "opposite"}})
    robot = Chain(1, cfg).robots[0]
    obs = math.radians(30.0)
    out = robot.step(perception(goal_rel=0.0, obstacle_rel=obs, d_obs=0.75), [], 0.0)
    away = obs + math.pi
    w = 0.5
    theta_new = math.atan2(w * math.sin(away), (1 - w) + w * math.cos(away))
    alpha = cfg.cooperative.alpha
    expect = math.atan2(alpha * math.sin(theta_new), (1 - alpha) + alpha * math.cos(theta_new))
    assert out.theta_social_rad == pytest.approx(expect, abs=1e-9)
    assert expect < math.radians(-5.0)  # turned right, away from the obstacle
    # The tangent repulsion (the default) turns away less: toward the goal's side.
    tangent = Chain(1, ControllerConfig()).robots[0]
    out_t = tangent.step(perception(goal_rel=0.0, obstacle_rel=obs, d_obs=0.75), [], 0.0)
    assert expect < out_t.theta_social_rad


# -- the fuzzy controller against a reference written from the rules ------------------


def _mu(points: tuple[float, ...], x: float) -> float:
    """A triangle or trapezoid; a vertical edge (equal points) is a shoulder."""
    if len(points) == 3:
        a, b, d = points
        c = b
    else:
        a, b, c, d = points
    if x < a or x > d:
        return 0.0
    if x < b:
        return (x - a) / (b - a)
    if x <= c:
        return 1.0
    return (d - x) / (d - c) if d > c else 1.0


def _reference(cfg: FuzzyConfig, error_deg: float, placement: float) -> tuple[float, float]:
    """(steering, force) by the book: fire each rule, shape its consequent, aggregate
    over the sampled output universe, take the centroid."""
    additive = cfg.inference == "additive"

    def infer(rules: list[tuple[float, str]], sets: dict) -> float:
        lo = min(mf.points[0] for mf in sets.values())
        hi = max(mf.points[-1] for mf in sets.values())
        ys = [lo + (hi - lo) * k / (cfg.resolution - 1) for k in range(cfg.resolution)]
        agg = []
        for y in ys:
            shaped = [
                f * _mu(sets[out].points, y) if additive else min(f, _mu(sets[out].points, y))
                for f, out in rules
            ]
            agg.append(sum(shaped) if additive else max(shaped))
        area = sum(agg)
        if area == 0.0:
            return 0.5 * (lo + hi)
        return sum(y * a for y, a in zip(ys, agg, strict=True)) / area

    mu_e = {k: _mu(mf.points, error_deg) for k, mf in cfg.heading_error_deg.items()}
    mu_p = {k: _mu(mf.points, placement) for k, mf in cfg.placement.items()}
    steering_rules = [
        (mu_p[p] * mu_e[e] if additive else min(mu_p[p], mu_e[e]), out)
        for p, row in cfg.steering_rules.items()
        for e, out in row.items()
    ]
    force_rules = [(mu_e[e], out) for e, out in cfg.force_rules.items()]
    return infer(steering_rules, cfg.steering), infer(force_rules, cfg.force)


@pytest.mark.parametrize(
    "fuzzy",
    [
        FuzzyConfig(),  # additive, with MID (the defaults)
        FuzzyConfig(inference="mamdani"),
        load_config("configs/paper.toml").motion.fuzzy,  # mamdani, leading or trailing
    ],
    ids=["additive", "mamdani", "paper"],
)
def test_fuzzy_inference_matches_the_rule_table_worked_by_hand(fuzzy: FuzzyConfig) -> None:
    exact = FuzzyInference(fuzzy)
    errors = [-170.0, -75.0, -40.0, -20.0, -7.5, 0.0, 3.0, 20.0, 33.0, 60.0, 140.0]
    placements = [-1.0, -0.7, -0.3, 0.0, 0.25, 0.6, 1.0]
    grid = [(e, p) for e in errors for p in placements]
    s, f = exact.infer(np.radians([e for e, _ in grid]), np.array([p for _, p in grid]))
    for k, (e, p) in enumerate(grid):
        ref_s, ref_f = _reference(fuzzy, e, p)
        assert s[k] == pytest.approx(ref_s, abs=1e-9), (e, p)
        assert f[k] == pytest.approx(ref_f, abs=1e-9), (e, p)
    # And the rule table's meaning: a leading robot steers toward the heading, a
    # trailing one away, at full force when aligned.
    lead, _ = _reference(fuzzy, 40.0, 1.0)
    trail, _ = _reference(fuzzy, 40.0, -1.0)
    assert lead > 0.2 and trail < -0.2
    assert _reference(fuzzy, 0.0, 1.0)[1] > 0.85
