"""Locating the light from bearings seen at different places, and steering to it unseen."""

from __future__ import annotations

import math

import pytest

from coopnav.core import ControllerConfig, LightReading, Perception, RangeScan, RobotController
from coopnav.core.types import Mounting
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS

LIGHT = (10.0, 4.0)


def _perceive(x: float, y: float, seen: bool) -> Perception:
    bearing = math.atan2(LIGHT[1] - y, LIGHT[0] - x)  # robot yaw 0: body = world
    light = LightReading(bearing, 1.0) if seen else None
    return Perception(0.0, RangeScan.empty(), light, (x, y))


def _controller(goal_fix: bool) -> RobotController:
    cfg = ControllerConfig.model_validate(
        {"cooperative": {"goal_fix": goal_fix, "goal_memory_s": 60.0}}
    )
    return RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)


@pytest.mark.parametrize("goal_fix", [True, False])
def test_the_fix_points_at_the_light_after_it_is_lost(goal_fix: bool) -> None:
    ctrl = _controller(goal_fix)
    t = 0.0
    for k in range(40):  # drive along x past the light, seeing it
        ctrl.step(_perceive(0.3 * k, 0.0, True), [], t)
        t += 0.1
    # Lost from sight, then carried on: where is the goal now?
    here = (13.0, 4.0)
    out = ctrl.step(_perceive(*here, False), [], t)
    truth = math.atan2(LIGHT[1] - here[1], LIGHT[0] - here[0])
    err = abs(math.remainder(out.goal_bearing_rad - truth, 2 * math.pi))
    if goal_fix:
        assert err < math.radians(1.0)  # triangulated: right from anywhere
    else:
        assert err > math.radians(30.0)  # the last bearing, from far back, is wrong here


def test_no_fix_from_parallel_bearings() -> None:
    ctrl = _controller(True)
    for k in range(10):  # the light straight ahead all the way: lines never cross
        p = Perception(0.0, RangeScan.empty(), LightReading(0.0, 1.0), (0.3 * k, 0.0))
        ctrl.step(p, [], 0.1 * k)
    out = ctrl.step(Perception(0.0, RangeScan.empty(), None, (3.0, 1.0)), [], 1.0)
    assert out.goal_bearing_rad == pytest.approx(0.0)  # falls back to the last bearing


def test_no_fix_from_a_short_baseline() -> None:
    # Three sightings within half a metre, 8 m from the light: the lines cross, but
    # where is uncertain by metres along the bearing, so the last bearing is kept.
    ctrl = _controller(True)
    for k in range(3):
        ctrl.step(_perceive(0.25 * k, 0.0, True), [], 0.1 * k)
    last = math.atan2(LIGHT[1], LIGHT[0] - 0.5)
    out = ctrl.step(_perceive(2.0, -1.0, False), [], 0.5)
    assert out.goal_bearing_rad == pytest.approx(last)


def test_the_remembered_bearing_is_the_one_seen_not_the_fix() -> None:
    """What the escape from traps measures progress along (coopnav.core.escape): the
    light's bearing as this robot last saw it, for goal_memory_s, never the fix."""
    from coopnav.core.config import CooperativeConfig
    from coopnav.core.estimators import GoalEstimator

    g = GoalEstimator(CooperativeConfig(goal_memory_s=5.0))
    assert g.remembered(0.0) is None
    for k in range(10):  # sightings across the light's bearings: a fix exists
        x, y = 0.6 * k, 0.7 * k
        g.bearing(math.atan2(LIGHT[1] - y, LIGHT[0] - x), (x, y), float(k))
    last = math.atan2(LIGHT[1] - 6.3, LIGHT[0] - 5.4)
    assert g.fix() == pytest.approx(LIGHT, abs=1e-6)
    assert g.remembered(9.0) == pytest.approx(last)
    # Moved on, out of sight: the controller steers by the fix, progress by the bearing seen.
    assert g.bearing(None, (8.0, 8.0), 12.0) != pytest.approx(last)
    assert g.remembered(12.0) == pytest.approx(last)
    assert g.remembered(14.5) is None  # beyond goal_memory_s


@pytest.mark.parametrize("from_centre", [True, False])
def test_with_goal_from_centre_a_robot_steers_by_the_bearing_from_the_payload_centre(
    from_centre: bool,
) -> None:
    # A robot mounted 1.5 m to the left of the payload centre (team heading 0: the robot's
    # yaw is the team's), driving along y = 1.5 past the light at (10, 4).
    cfg = ControllerConfig.model_validate(
        {"cooperative": {"goal_from_centre": from_centre, "goal_memory_s": 60.0}}
    )
    ctrl = RobotController(0, Mounting(0.0, 1.5, 2.0), cfg, initial_heading_rad=0.0, limits=LIMITS)
    t, out = 0.0, None
    for k in range(25):
        out = ctrl.step(_perceive(0.3 * k, 1.5, True), [], t)
        t += 0.1
    x = 0.3 * 24
    from_robot = math.atan2(LIGHT[1] - 1.5, LIGHT[0] - x)
    from_centre_truth = math.atan2(LIGHT[1] - 0.0, LIGHT[0] - x)
    assert abs(from_robot - from_centre_truth) > math.radians(10.0)  # parallax near it
    expected = from_centre_truth if from_centre else from_robot
    assert out is not None
    assert abs(math.remainder(out.goal_bearing_rad - expected, 2 * math.pi)) < math.radians(1.0)
