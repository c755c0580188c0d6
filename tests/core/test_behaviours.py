import math

import numpy as np
import pytest

from coopnav.core import ControllerConfig, MotionState, Mounting, RangeScan, RobotController
from coopnav.core.behaviours import (
    goal_bearing,
    nearest_obstacle,
    obstacle_avoid_angle,
    proximity_weight,
    repulsion_angle,
)
from coopnav.core.cooperative import avoid_hops, proposed_heading
from coopnav.core.geometry import angle_diff
from coopnav.core.types import LightReading, NeighbourState
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS

from .chain import perception


@pytest.mark.parametrize(
    ("d", "w"), [(None, 0.0), (math.inf, 0.0), (1.5, 0.0), (3.0, 0.0), (0.75, 0.5), (0.0, 1.0)]
)
def test_proximity_weight(d, w):
    assert proximity_weight(d, 1.5) == pytest.approx(w)


def test_nearest_obstacle_in_world_frame_and_too_close():
    scan = RangeScan(np.array([-0.5, 0.0, 0.5]), np.array([1.2, np.inf, 0.2]))
    obs = nearest_obstacle(scan, yaw_rad=1.0, d_max_m=1.5, d_safe_m=0.3)
    assert obs.theta_obs_rad == pytest.approx(1.5)
    assert obs.d_obs_m == pytest.approx(0.2)
    assert obs.too_close
    assert nearest_obstacle(scan, 0.0, d_max_m=0.1, d_safe_m=0.05) is None


def test_nan_and_negative_ranges_are_no_return():
    scan = RangeScan(np.array([0.0, 1.0]), np.array([np.nan, -1.0]))
    assert nearest_obstacle(scan, 0.0, 1.5, 0.3) is None


def test_goal_bearing_world_frame():
    assert goal_bearing(LightReading(0.5), 1.0) == pytest.approx(1.5)
    assert goal_bearing(None, 1.0) is None
    assert goal_bearing(LightReading(math.nan), 0.0) is None


def test_eq2_blends_goal_and_repulsion():
    goal, away = 0.0, math.radians(120)
    assert obstacle_avoid_angle(goal, away, 0.0) == pytest.approx(0.0)
    assert obstacle_avoid_angle(goal, away, 1.0) == pytest.approx(away)
    mid = obstacle_avoid_angle(goal, away, 0.5)
    assert 0.0 < mid < away


def test_tangent_repulsion_goes_around_an_obstacle_straight_ahead():
    # Obstacle slightly right of the goal: pass it on the left.
    theta = repulsion_angle(theta_obs_rad=-0.05, theta_goal_rad=0.0, tangent_rad=math.radians(35))
    heading = obstacle_avoid_angle(0.0, theta, 0.5)
    assert heading > math.radians(45)
    # The paper's pure repulsion would leave the team stuck pointing at it.
    assert abs(repulsion_angle(-0.05, 0.0, 0.0) - (math.pi - 0.05)) < 1e-9


def test_misalignment_correction_yields_to_team_avoidance():
    cfg = ControllerConfig()
    assert proposed_heading(0.2, None, False, cfg) == (pytest.approx(0.2), 1.0)
    assert proposed_heading(0.2, None, True, cfg) is None


def test_no_goal_repulsion_is_weighted_by_proximity():
    cfg = ControllerConfig()
    far = nearest_obstacle(RangeScan(np.array([0.0]), np.array([1.4])), 0.0, 1.5, 0.3)
    near = nearest_obstacle(RangeScan(np.array([0.0]), np.array([0.5])), 0.0, 1.5, 0.3)
    theta_far, w_far = proposed_heading(None, far, False, cfg, current_rad=0.0)
    theta_near, w_near = proposed_heading(None, near, False, cfg, current_rad=0.0)
    assert w_far < 0.1 < w_near
    # Away from the obstacle ahead (more than 90° off it), whatever its distance.
    assert abs(angle_diff(theta_far, 0.0)) > math.pi / 2
    assert abs(angle_diff(theta_near, 0.0)) > math.pi / 2


def test_goal_memory_bridges_a_short_occlusion():
    cfg = ControllerConfig()
    r = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    r.step(perception(goal_rel=0.8), [], 0.0)
    for k in range(1, 200):
        out = r.step(perception(), [], k / 60)
    assert out.goal_bearing_rad == pytest.approx(0.8)
    assert abs(angle_diff(out.theta_social_rad, 0.8)) < 0.01
    late = r.step(perception(), [], cfg.cooperative.goal_memory_s + 1.0)
    assert late.goal_bearing_rad is None


def test_avoidance_news_spreads_and_expires():
    two_away = NeighbourState(1, 0.0, None, avoid_hops=2)
    assert avoid_hops(None, [two_away, NeighbourState(2, 0.0, None)], 8) == 3
    assert avoid_hops(None, [NeighbourState(1, 0.0, None, avoid_hops=8)], 8) is None
    assert avoid_hops(None, [], 8) is None


def test_backtrack_direction_depends_on_where_the_obstacle_is():
    cfg = ControllerConfig()
    front = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    out = front.step(perception(obstacle_rel=0.0, d_obs=0.1), [], 0.0)
    assert out.state is MotionState.BACKTRACK and out.message.backtrack_dir == -1
    assert out.command.drive_force_n < 0.0
    rear = RobotController(
        1, Mounting(-0.5, 0.0, 0.5, yaw_rad=math.pi), cfg, initial_heading_rad=0.0, limits=LIMITS
    )
    # The rear robot faces backwards; an obstacle right behind the payload.
    out = rear.step(perception(yaw=math.pi, obstacle_rel=0.0, d_obs=0.1), [], 0.0)
    assert out.message.backtrack_dir == 1 and out.command.drive_force_n > 0.0


def test_episode_ends_after_its_duration():
    cfg = ControllerConfig()
    r = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    r.step(perception(obstacle_rel=0.0, d_obs=0.1), [], 0.0)
    later = r.step(perception(), [], cfg.backtrack.duration_s + 0.01)
    assert later.state is MotionState.FORWARD


def test_team_heading_turns_toward_visible_goal():
    cfg = ControllerConfig()
    r = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    for k in range(100):
        out = r.step(perception(goal_rel=1.0), [], k / 60)
    assert abs(angle_diff(out.theta_social_rad, 1.0)) < 1e-3
    assert out.command.steering_rad > 0.0  # leading robot steers left toward it


def _at(x, goal_rel=0.0):
    p = perception(goal_rel=goal_rel)
    from dataclasses import replace

    return replace(p, position_m=(x, 0.0))


def test_a_robot_that_drives_but_does_not_move_backtracks():
    cfg = ControllerConfig()
    stuck = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    moving = RobotController(
        1, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS
    )
    window = cfg.backtrack.stall_window_s
    n = int(window * 60) + 5
    for k in range(n):
        out_stuck = stuck.step(_at(1.0 + 0.0001 * k), [], k / 60)
        out_moving = moving.step(_at(1.0 + 0.005 * k), [], k / 60)
        if k < int(0.85 * window * 60):
            assert out_stuck.state is MotionState.FORWARD
    assert out_stuck.state is MotionState.BACKTRACK and out_stuck.message.backtrack_dir == -1
    assert out_stuck.command.drive_force_n < 0.0
    assert out_moving.state is MotionState.FORWARD
    # Without a position estimate nothing is inferred.
    blind = RobotController(2, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    for k in range(n):
        out = blind.step(perception(goal_rel=0.0), [], k / 60)
    assert out.state is MotionState.FORWARD
