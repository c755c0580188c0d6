"""Escaping traps as one team (coopnav.core.escape), with the pure controller and no
physics: one side and one moment for every robot, whoever starts, joins late, falls
silent or replays an old report; progress measured with a position, with the light's
intensity alone, and with neither."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coopnav.config_files import PAPER_CONFIG, load_config
from coopnav.core import ControllerConfig, LightReading, Perception, RangeScan
from coopnav.core.config import EscapeConfig
from coopnav.core.controller import RobotController
from coopnav.core.escape import (
    CONTACT_MEMORY_S,
    Escape,
    Progress,
    rank,
    side_toward,
    way_to_goal,
)
from coopnav.core.model import ConfigError
from coopnav.core.types import ActuatorLimits, Mounting, NeighbourState, ObstacleEstimate

CFG = EscapeConfig(stuck_after_s=5.0, max_s=30.0)
DT = 0.1


def report(e: Escape, now_s: float) -> NeighbourState:
    """What robot ``e`` tells its neighbours of its escape at ``now_s``."""
    return NeighbourState(
        robot_id=e.robot_id,
        theta_social_rad=0.0,
        escape_gen=e.gen,
        escape_origin=e.origin,
        escape_side=e.side,  # type: ignore[arg-type]
        escape_remaining_s=e.remaining_s(now_s),
    )


def trapped(e: Escape, now_s: float, side: int) -> bool:
    """One step of a robot that sees an obstacle and has gone nowhere (its centre
    stays at the origin, the goal ahead)."""
    measured = e.progress.measure((0.0, 0.0), 0.0, None)
    return e.watch(measured, True, now_s, side)


def held(e: Escape, now_s: float, side: int) -> None:
    """Robot ``e`` has been held (no progress while avoiding) long enough: it starts an
    episode at ``now_s`` on ``side``."""
    if e.progress.value is None:
        e.progress.measure((0.0, 0.0), 0.0, None)
    e._mark, e._stuck_s = e.progress.best, CFG.stuck_after_s
    assert trapped(e, now_s, side)


def ring_round(robots: list[Escape], now_s: float, silent: set[int] = frozenset()) -> None:
    """Each robot hears its two ring neighbours' reports of the last round."""
    reports = {e.robot_id: report(e, now_s) for e in robots}
    n = len(robots)
    for k, e in enumerate(robots):
        heard = [
            reports[robots[j].robot_id]
            for j in ((k - 1) % n, (k + 1) % n)
            if robots[j].robot_id not in silent and j != k
        ]
        if e.robot_id not in silent:
            e.hear(heard, now_s)


def test_a_robot_that_makes_no_progress_while_avoiding_starts_an_episode() -> None:
    e = Escape(0, CFG)
    t = 0.0
    while t < CFG.stuck_after_s - DT:
        assert not trapped(e, t, -1)
        t += DT
    t += 2 * DT
    assert trapped(e, t, -1)
    assert e.active(t) and e.side == -1 and e.origin == 0 and e.gen == 1
    assert e.state(t).side == -1 and e.state(t).for_s == 0.0


def test_progress_or_a_clear_way_keeps_a_robot_out_of_the_escape() -> None:
    moving, clear = Escape(0, CFG), Escape(1, CFG)
    for k in range(200):
        t = k * DT
        # One drives toward the goal at 0.2 m/s among obstacles; the other stands in the
        # open (nothing to follow: that is no trap).
        assert not moving.watch(moving.progress.measure((0.02 * k, 0.0), 0.0, None), True, t, 1)
        assert not clear.watch(clear.progress.measure((0.0, 0.0), 0.0, None), False, t, 1)
    assert not moving.active(20.0) and not clear.active(20.0)


def test_a_team_circling_in_a_trap_is_stuck_though_its_summed_progress_drifts() -> None:
    """At the bottom of a trap the walls hide the light, so each step's displacement is
    taken along a stale bearing: here, at worst, along the team's own motion round a
    circle 0.4 m across, so the summed progress grows every step. The payload centre
    never gets ``progress_m`` (0.5 m) further from where the watch's mark was set, along
    the bearing there: the robot is stuck and starts an episode."""
    e = Escape(0, CFG)
    r, w = 0.2, 1.0  # radius (m), turn rate (rad/s)
    started = None
    for k in range(200):
        t = k * DT
        a = w * t
        centre = (r * math.cos(a), r * math.sin(a))
        measured = e.progress.measure(centre, a + math.pi / 2, None)
        if e.watch(measured, True, t, 1):
            started = t
            break
    # It drifted up by more than the 0.5 m that restarted the watch before.
    assert e.progress.value is not None and e.progress.value > 0.9
    assert started is not None and started <= CFG.stuck_after_s + 1.0, started


def test_concurrent_starts_resolve_to_the_lowest_robots_side() -> None:
    robots = [Escape(k, CFG) for k in range(6)]
    # Robots 4 and 1 start in the same round, on opposite sides.
    t = 0.0
    robots[4].known_gen = robots[1].known_gen = 3
    for e, side in ((robots[4], 1), (robots[1], -1)):
        held(e, t, side)
    assert robots[4].gen == robots[1].gen == 4
    for _ in range(6):
        t += DT
        ring_round(robots, t)
    assert {(e.gen, e.origin, e.side) for e in robots} == {(4, 1, -1)}
    assert all(e.active(t) for e in robots)
    assert rank(4, 1, False) > rank(4, 4, False)


def test_the_end_spreads_and_a_late_report_of_the_running_episode_changes_nothing() -> None:
    robots = [Escape(k, CFG) for k in range(5)]
    for e in robots:  # every robot measures from where the team stands
        e.progress.measure((0.0, 0.0), 0.0, None)
    held(robots[0], 0.0, 1)
    t = 0.0
    for _ in range(4):
        t += DT
        ring_round(robots, t)
    assert all(e.active(t) for e in robots)
    captured = report(robots[2], t)  # a report of the running episode, kept for later
    # Robot 3 is past its record by the margin: it leaves, and the team with it.
    p = robots[3].progress
    p.measure((CFG.leave_margin_m + 0.1, 0.0), 0.0, None)
    robots[3].watch(True, True, t, 1)
    assert not robots[3].active(t)
    for _ in range(4):
        t += DT
        ring_round(robots, t)
    assert not any(e.active(t) for e in robots)
    # The captured report arrives now (late, or replayed): nobody takes it up again.
    for e in robots:
        assert not e.hear([captured], t)
        assert not e.active(t)


def test_an_old_episode_cannot_be_replayed_into_a_new_one() -> None:
    a, b = Escape(0, CFG), Escape(1, CFG)
    a.known_gen = 6
    held(a, 0.0, 1)
    old = NeighbourState(
        robot_id=2,
        theta_social_rad=0.0,
        escape_gen=3,
        escape_origin=2,
        escape_side=-1,
        escape_remaining_s=20.0,
    )
    b.hear([report(a, 0.0)], 0.0)
    assert (b.gen, b.side) == (7, 1)
    for e in (a, b):
        assert not e.hear([old], 1.0)
        assert (e.gen, e.origin, e.side) == (7, 0, 1) and e.active(1.0)


def test_a_late_joiner_takes_the_teams_episode_and_its_stale_one_is_ignored() -> None:
    robots = [Escape(k, CFG) for k in range(4)]
    late = robots[3]
    # The late robot remembers an episode the team has long left behind.
    late.gen, late.origin, late.side, late.until_s = 2, 3, -1, 100.0
    late._since_s = 0.0
    robots[0].known_gen = 5
    held(robots[0], 10.0, 1)
    t = 10.0
    for _ in range(3):
        t += DT
        ring_round(robots, t, silent={3})
    assert [e.gen for e in robots[:3]] == [6, 6, 6]
    for _ in range(3):  # it talks again
        t += DT
        ring_round(robots, t)
    assert {(e.gen, e.origin, e.side) for e in robots} == {(6, 0, 1)}


def test_a_silent_originator_does_not_hold_the_team() -> None:
    robots = [Escape(k, CFG) for k in range(4)]
    held(robots[0], 0.0, 1)
    t = 0.0
    for _ in range(3):
        t += DT
        ring_round(robots, t)
    # Robot 0 falls silent; the others follow on, then run out of time on their own
    # clocks, and the next episode, once they are held again, takes the other side.
    while t < CFG.max_s + 1.0:
        t += 0.5
        ring_round(robots, t, silent={0})
        for e in robots[1:]:
            e.watch(False, True, t, 1)
    assert not any(e.active(t) for e in robots[1:])
    e = robots[1]
    while not e.active(t):
        t += DT
        trapped(e, t, 1)
    assert e.side == -1 and e.gen == 2


def test_without_a_position_the_lights_intensity_measures_progress() -> None:
    e = Escape(0, CFG)
    t = 0.0
    started = False
    while t < 10.0 and not started:
        started = e.watch(e.progress.measure(None, 0.0, 0.2), True, t, 1)
        t += DT
    assert started and e.progress.unit == "log_intensity"
    # Brighter by more than the margin (in log intensity per metre): out.
    need = math.exp(CFG.leave_margin_m * CFG.log_intensity_per_m)
    assert e.progress.measure(None, 0.0, 0.2 * need * 1.01)
    e.watch(True, True, t, 1)
    assert not e.active(t)


def test_with_neither_a_position_nor_the_light_a_robot_only_follows_its_team() -> None:
    blind, teammate = Escape(1, CFG), Escape(0, CFG)
    for k in range(200):
        assert not blind.watch(blind.progress.measure(None, None, None), True, k * DT, 1)
    assert not blind.active(20.0)
    held(teammate, 20.0, -1)
    assert blind.hear([report(teammate, 20.0)], 20.1)
    assert blind.active(20.1) and blind.side == -1
    # It cannot tell it is out, but it leaves when its teammate says so.
    blind.watch(False, True, 25.0, 1)
    assert blind.active(25.0)
    teammate.progress.measure((CFG.leave_margin_m + 0.1, 0.0), 0.0, None)
    teammate.watch(True, True, 25.0, 1)
    blind.hear([report(teammate, 25.0)], 25.1)
    assert not blind.active(25.1)


def test_progress_along_the_goal_bearing_is_the_change_in_distance() -> None:
    p = Progress()
    p.measure((0.0, 0.0), 0.0, None)
    for k in range(1, 11):  # 1 m toward a goal ahead, then 1 m across it
        p.measure((0.1 * k, 0.0), 0.0, None)
    for k in range(1, 11):
        p.measure((1.0, 0.1 * k), 0.0, None)
    assert p.value == pytest.approx(1.0) and p.best == pytest.approx(1.0)
    assert not p.measure((1.0, 1.0), None, None)  # no goal bearing: not measured


def test_following_turns_along_the_boundary_and_toward_it_when_lost() -> None:
    e = Escape(0, CFG)
    e.side = 1
    wall = ObstacleEstimate(theta_obs_rad=0.0, d_obs_m=CFG.follow_m, weight=0.5, too_close=False)
    heading, weight = e.proposal(wall, True, 0.0)
    assert heading == pytest.approx(math.pi / 2) and weight == 1.0
    near = ObstacleEstimate(0.0, CFG.follow_m / 2, 0.8, False)
    assert e.proposal(near, True, 0.0)[0] > math.pi / 2  # turned away
    assert e.proposal(None, True, 0.0) is None  # a teammate sees it
    lost = e.proposal(None, False, 0.3)
    assert lost[0] == pytest.approx(0.3 - math.radians(CFG.lost_turn_deg))
    # A wall ahead along the boundary (a concave corner) turns it further.
    angles = np.linspace(-math.pi, math.pi, 73)[:-1]
    ranges = np.where(np.abs(angles - math.pi / 2) < 0.05, 0.8, np.inf)
    corner = e.proposal(wall, True, 0.0, RangeScan(angles, ranges), 0.0)
    assert corner[0] > math.pi / 2 + math.radians(10)
    assert side_toward(-0.2, 0.0) == -1 and side_toward(0.2, 0.0) == 1


def test_a_robot_that_lost_the_boundary_goes_round_the_last_return_it_saw() -> None:
    """Past a wall's end nobody sees the wall: a robot with a position steers round the
    last return it saw (tangent to it, turned toward it when farther than
    ``follow_m``), for ``CONTACT_MEMORY_S``; without a position, or later, it turns
    ``lost_turn_deg`` toward its side."""
    e = Escape(0, CFG)
    e.side = 1  # heading = the obstacle's direction + 90°: the boundary on the right
    end = ObstacleEstimate(theta_obs_rad=0.0, d_obs_m=CFG.follow_m, weight=0.5, too_close=False)
    e.proposal(end, True, 0.0, position_m=(0.0, 0.0), now_s=10.0)  # the end at (0.9, 0)
    # Moved on by 1 m along the tangent (+y): the end is behind on the right, now
    # farther than follow_m, so the heading turns from the tangent toward it.
    heading, _ = e.proposal(None, False, math.pi / 2, position_m=(0.0, 1.0), now_s=12.0)
    to_end = math.atan2(-1.0, CFG.follow_m)
    tangent = to_end + math.pi / 2
    assert to_end < heading < tangent, (heading, to_end, tangent)
    # Without a position, or once the return is older than the memory: the fixed turn.
    blind = e.proposal(None, False, 0.3, now_s=12.0)
    assert blind[0] == pytest.approx(0.3 - math.radians(CFG.lost_turn_deg))
    late = 10.0 + CONTACT_MEMORY_S + 0.1
    stale = e.proposal(None, False, 0.3, position_m=(0.0, 1.0), now_s=late)
    assert stale[0] == pytest.approx(0.3 - math.radians(CFG.lost_turn_deg))


def _controller(k: int, cfg: ControllerConfig) -> RobotController:
    c = RobotController(k, Mounting(0.5 - 0.5 * k, 0.0, 0.5), cfg, initial_heading_rad=0.0)
    c.configure(ActuatorLimits(math.radians(30), 10.0))
    return c


def test_the_controllers_follow_one_side_and_tell_it_in_their_messages() -> None:
    cfg = ControllerConfig(escape=EscapeConfig(stuck_after_s=2.0))
    team = [_controller(k, cfg) for k in range(3)]
    angles = np.linspace(-math.pi, math.pi, 73)[:-1]
    wall = RangeScan(angles, np.where(np.abs(angles) < 0.05, 0.8, np.inf))  # ahead
    t = 0.0
    messages: dict[int, NeighbourState] = {}
    for _ in range(300):
        out = {}
        for c in team:
            heard = [m for j, m in messages.items() if j != c.robot_id]
            p = Perception(0.0, wall, LightReading(0.2, 0.3), (0.5 - 0.5 * c.robot_id, 0.0))
            out[c.robot_id] = c.step(p, heard, t)
        messages = {k: o.message for k, o in out.items()}
        t += 1 / 60
    sides = {o.escape_side for o in out.values()}
    assert len(sides) == 1 and None not in sides
    assert {m.escape_origin for m in messages.values()} == {
        min(m.escape_origin for m in messages.values())
    }
    assert all(o.escape_for_s is not None and o.escape_for_s > 0 for o in out.values())


def test_the_paper_scheme_has_no_escape_and_a_follow_distance_out_of_view_is_refused() -> None:
    assert not load_config(PAPER_CONFIG).escape.enabled
    assert ControllerConfig().escape.enabled
    c = RobotController(0, Mounting(0.5, 0.0, 0.5), load_config(PAPER_CONFIG))
    assert c.escape is None
    with pytest.raises(ValueError, match=r"escape\.follow_m"):
        ControllerConfig(escape=EscapeConfig(follow_m=2.0))
    try:
        from coopnav.core.overrides import with_overrides

        with_overrides(ControllerConfig(), {"escape.follow_m": 5.0})
    except ConfigError as exc:
        assert "follow_m" in str(exc)
    else:
        raise AssertionError("a follow distance beyond the sensor's reach was taken")


def test_a_wedged_team_turns_to_the_other_side_together() -> None:
    a, b = Escape(0, CFG), Escape(1, CFG)
    for e in (a, b):
        e.progress.measure((0.0, 0.0), 0.0, None)
    held(a, 0.0, 1)
    b.hear([report(a, 0.0)], 0.0)
    t = 0.0
    # The centre moves about, but never farther than progress_m from where it was.
    while t <= CFG.wedged_after_s + 0.5 and a.side == 1:
        t += DT
        wobble = (0.1 * math.sin(t), 0.0)
        a.watch(a.progress.measure(wobble, 0.0, None), True, t, 1)
    assert t == pytest.approx(CFG.wedged_after_s, abs=2 * DT)
    assert (a.gen, a.origin, a.side) == (2, 0, -1) and a.active(t)
    b.hear([report(a, t)], t)
    assert (b.gen, b.side) == (2, -1) and b.active(t)
    # Without a position it cannot tell that it is wedged.
    c = Escape(2, CFG)
    c.hear([report(a, t)], t)
    k = 0
    while k * DT < c.remaining_s(t) - 1.0:
        c.watch(c.progress.measure(None, 0.0, 0.2), True, t + k * DT, 1)
        k += 1
    assert k * DT > CFG.wedged_after_s and (c.gen, c.side) == (2, -1)


def test_a_robot_leaves_only_with_its_way_to_the_goal_clear() -> None:
    angles = np.linspace(-math.radians(135), math.radians(135), 25)
    free = RangeScan(angles, np.full(angles.shape, np.inf))
    wall = RangeScan(angles, np.where(np.abs(angles) < 0.2, 0.7, np.inf))
    assert way_to_goal(free, 0.0, 0.1, 1.5) is True
    assert way_to_goal(wall, 0.0, 0.1, 1.5) is False  # a return within reach that way
    assert way_to_goal(wall, 0.0, 0.1, 0.5) is True  # nearer than it, nothing
    assert way_to_goal(free, 0.0, math.pi, 1.5) is None  # behind, outside the scan: unknown
    assert way_to_goal(free, 0.0, None, 1.5) is None
    assert way_to_goal(None, 0.0, 0.1, 1.5) is None
    e = Escape(0, CFG)
    e.progress.measure((0.0, 0.0), 0.0, None)
    held(e, 0.0, 1)
    e.progress.measure((CFG.leave_margin_m + 0.5, 0.0), 0.0, None)
    e.watch(True, True, 1.0, 1, way=lambda: False)
    assert e.active(1.0)  # past its record, but facing a wall
    e.watch(True, True, 1.1, 1, way=lambda: True)
    assert not e.active(1.1)


def test_a_slow_team_with_a_clear_way_is_not_trapped() -> None:
    """Held without progress, but nothing in the way to the goal (a team dragging
    failed robots, say): no episode; with the way blocked, one."""
    angles = np.linspace(-math.radians(135), math.radians(135), 25)
    free = RangeScan(angles, np.full(angles.shape, np.inf))
    wall = RangeScan(angles, np.where(np.abs(angles) < 0.2, 0.7, np.inf))
    assert way_to_goal(free, 0.0, 0.1, 1.5) is True
    assert way_to_goal(wall, 0.0, 0.1, 1.5) is False
    assert way_to_goal(free, 0.0, math.pi, 1.5) is None
    e = Escape(0, CFG)
    e.progress.measure((0.0, 0.0), 0.0, None)
    t = 0.0
    while t < 3 * CFG.stuck_after_s:
        measured = e.progress.measure((0.0, 0.0), 0.0, None)
        assert not e.watch(measured, True, t, 1, way=lambda: True)
        t += DT
    assert e.watch(True, True, t, 1, way=lambda: False)


def test_the_way_to_the_goal_is_looked_at_only_when_a_decision_needs_it() -> None:
    """``watch`` asks what the robot sees of its way only to leave an episode past its
    record or to start one once held long enough: not on a step that decides neither."""
    asked: list[float] = []

    def way(t: float):
        return lambda: asked.append(t) or False

    e = Escape(0, CFG)
    e.progress.measure((0.0, 0.0), 0.0, None)
    t = 0.0
    while t < CFG.stuck_after_s - 2 * DT:  # held, but not for long enough yet
        e.watch(e.progress.measure((0.0, 0.0), 0.0, None), True, t, 1, way(t))
        t += DT
    assert asked == []
    while not e.active(t):  # held long enough: asked, blocked, and it starts
        e.watch(e.progress.measure((0.0, 0.0), 0.0, None), True, t, 1, way(t))
        t += DT
    assert len(asked) == 1
