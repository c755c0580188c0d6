"""The options that let a team with failed robots get through (docs/algorithm.md):
too close judged from the whole team's footprint, and reversing when it cannot turn."""

from __future__ import annotations

import math

import pytest

from coopnav.config_files import load_config
from coopnav.core import ControllerConfig, MotionState, Mounting, RobotController
from coopnav.hal.base import REFERENCE_LIMITS as LIMITS

from .chain import perception

# The front-right robot of a 1.4 x 0.85 m payload (a 6-robot team).
FRONT_RIGHT = Mounting(0.7, -0.33, 0.7, half_width_m=0.42)


def _cfg(**sensing) -> ControllerConfig:
    """The options acting always; footprint clearance off unless given."""
    sensing = {"footprint_clearance": False, **sensing}
    return ControllerConfig.model_validate({"failure_tolerant_when": "always", "sensing": sensing})


def test_clearance_is_measured_from_the_payload_rectangle() -> None:
    m = FRONT_RIGHT
    # Straight ahead of the robot, 0.5 m: 0.5 m beyond the front edge, minus the margin.
    assert m.clearance_m(0.0, 0.5, 0.15) == pytest.approx(0.35)
    # 0.9 m to its left: beside the front-left corner (y = 0.57), 0.15 m out of the side.
    assert m.clearance_m(math.pi / 2, 0.9, 0.0) == pytest.approx(0.15)
    # A point over the payload itself: no clearance at all.
    assert m.clearance_m(math.pi, 0.5, 0.0) == pytest.approx(0.0)
    assert Mounting(0.5, 0.0, 0.5).clearance_m(0.0, 1.0, 0.1) is None


def test_an_obstacle_beside_another_part_of_the_team_is_too_close_with_the_option() -> None:
    # Seen 0.85 m away, toward the front-left corner: far from this robot's sensor, but
    # within 0.3 m of the team (where a failed robot's blind side may be touching it).
    bearing = math.atan2(0.75, -0.2)  # toward (0.5, 0.42) in the payload frame
    p = perception(obstacle_rel=bearing, d_obs=0.78)
    plain = RobotController(0, FRONT_RIGHT, _cfg(), initial_heading_rad=0.0, limits=LIMITS)
    out = plain.step(p, [], 0.0)
    assert out.state is MotionState.FORWARD and out.obstacle is not None
    assert out.obstacle.d_obs_m == pytest.approx(0.78)
    aware = RobotController(0, FRONT_RIGHT, _cfg(footprint_clearance=True), 0.0, limits=LIMITS)
    out = aware.step(p, [], 0.0)
    assert out.state is MotionState.BACKTRACK
    assert out.obstacle is not None and out.obstacle.d_obs_m < 0.3
    assert out.obstacle.weight > 0.8  # the repulsion counts it as near the team
    # It is ahead of the payload's centre: the team reverses away from it.
    assert out.message.backtrack_dir == -1 and out.command.drive_force_n < 0.0


def test_footprint_clearance_needs_the_payload_width() -> None:
    with pytest.raises(ValueError, match="half width"):
        RobotController(
            0, Mounting(0.5, 0.0, 0.5), _cfg(footprint_clearance=True), 0.0, limits=LIMITS
        )


def _turn_cfg(window_s: float) -> ControllerConfig:
    return ControllerConfig.model_validate(
        {"failure_tolerant_when": "always", "backtrack": {"turn_stall_window_s": window_s}}
    )


def test_a_team_that_cannot_turn_forward_reverses() -> None:
    # The heading is held 120 deg to the left (a visible goal there) and the team's yaw
    # does not follow (failed robots drag it straight).
    cfg = _turn_cfg(3.0)
    r = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, initial_heading_rad=0.0, limits=LIMITS)
    first_reverse = None
    for k in range(6 * 60):
        out = r.step(perception(goal_rel=math.radians(120)), [], k / 60)
        if out.state is MotionState.BACKTRACK and first_reverse is None:
            first_reverse = k / 60
            assert out.message.backtrack_dir == -1 and out.command.drive_force_n < 0.0
            remaining = out.message.backtrack_remaining_s
    assert first_reverse is not None and 0.85 * 3.0 <= first_reverse <= 3.1
    assert remaining == pytest.approx(cfg.backtrack.turn_reverse_s)
    # Off (configs/paper.toml; by default, while every teammate talks), and no reversing
    # while the error shrinks.
    for cfg_, turning in ((_turn_cfg(0.0), False), (cfg, True)):
        r = RobotController(
            0, Mounting(0.5, 0.0, 0.5), cfg_, initial_heading_rad=0.0, limits=LIMITS
        )
        for k in range(6 * 60):
            yaw = math.radians(120) * min(1.0, k / 300) if turning else 0.0
            out = r.step(perception(yaw=yaw, goal_rel=math.radians(120) - yaw), [], k / 60)
            assert out.state is MotionState.FORWARD


def test_the_shipped_failure_tolerant_configuration_turns_both_on() -> None:
    cfg = load_config("configs/failure_tolerant.toml")
    assert cfg.failure_tolerant_when == "always"
    assert cfg.sensing.footprint_clearance
    assert cfg.backtrack.turn_stall_window_s > 0.0


def test_when_teammate_silent_the_options_wait_for_a_missing_teammate() -> None:
    bearing = math.atan2(0.75, -0.2)
    p = perception(obstacle_rel=bearing, d_obs=0.78)
    cfg = ControllerConfig.model_validate(
        {
            "team_size": 6,
            "failure_tolerant_when": "teammate_silent",
            "sensing": {"footprint_clearance": True},
        }
    )
    healthy = RobotController(0, FRONT_RIGHT, cfg, initial_heading_rad=0.0, limits=LIMITS)
    out = healthy.step(p, [], 0.0, teammates_heard=5)  # everyone talks: the options wait
    assert out.state is MotionState.FORWARD and out.obstacle is not None
    assert out.obstacle.d_obs_m == pytest.approx(0.78)
    degraded = RobotController(0, FRONT_RIGHT, cfg, initial_heading_rad=0.0, limits=LIMITS)
    out = degraded.step(p, [], 0.0, teammates_heard=4)  # one robot silent
    assert out.state is MotionState.BACKTRACK and out.obstacle.d_obs_m < 0.3
    with pytest.raises(ValueError, match="team_size"):
        RobotController(
            0,
            FRONT_RIGHT,
            cfg.model_copy(update={"team_size": None}),
            initial_heading_rad=0.0,
            limits=LIMITS,
        )
    shipped = load_config("configs/failure_tolerant_when_silent.toml")
    assert shipped.failure_tolerant_when == "teammate_silent"
    assert shipped.sensing.footprint_clearance and shipped.backtrack.turn_stall_window_s > 0.0


def test_by_default_the_options_act_where_they_can() -> None:
    # The defaults have both options on, acting once a teammate is silent. A robot that
    # is not told the team's size cannot tell, and one whose mounting lacks the payload's
    # width cannot judge the footprint: neither is an error, the options just do not act.
    bearing = math.atan2(0.75, -0.2)
    p = perception(obstacle_rel=bearing, d_obs=0.78)
    for mounting in (FRONT_RIGHT, Mounting(0.7, -0.33, 0.7)):
        r = RobotController(0, mounting, ControllerConfig(), 0.0, limits=LIMITS)
        out = r.step(p, [], 0.0, teammates_heard=2)
        assert out.state is MotionState.FORWARD and out.obstacle.d_obs_m == pytest.approx(0.78)
    told = ControllerConfig(team_size=6)
    r = RobotController(0, FRONT_RIGHT, told, 0.0, limits=LIMITS)
    assert r.step(p, [], 0.0, teammates_heard=4).state is MotionState.BACKTRACK
