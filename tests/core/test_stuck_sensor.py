"""A range sensor whose readings stop changing while the robot turns or moves is stuck:
the robot ignores it and follows its neighbours instead of leading the team."""

from __future__ import annotations

import math

import numpy as np

from coopnav.core import ControllerConfig, RobotController
from coopnav.core.types import ActuatorLimits, LightReading, Mounting, Perception, RangeScan

LIMITS = ActuatorLimits(math.radians(30.0), 20.0)
ANGLES = np.linspace(-math.pi, math.pi, 36, endpoint=False)


def scan(d_m: float) -> RangeScan:
    ranges = np.full(ANGLES.shape, math.inf)
    ranges[18] = d_m  # one return straight ahead
    return RangeScan(ANGLES, ranges)


def controller(cfg: ControllerConfig | None = None) -> RobotController:
    return RobotController(0, Mounting(0.5, 0.0, 0.5), cfg or ControllerConfig(), 0.0, LIMITS)


def run(r: RobotController, scans, yaws, dt: float = 1 / 60):
    outs = []
    for k, (sc, yaw) in enumerate(zip(scans, yaws, strict=True)):
        outs.append(r.step(Perception(yaw, sc, LightReading(0.5)), [], k * dt))
    return outs


def test_readings_unchanged_while_turning_are_a_stuck_sensor() -> None:
    r = controller()
    frozen = scan(1.0)
    n = 120  # 2 s
    outs = run(r, [frozen] * n, [0.002 * k for k in range(n)])  # turning slowly
    assert outs[30].obstacle is not None and outs[30].message.informed  # at 0.5 s: trusted
    assert r.range_stuck
    last = outs[-1]
    assert last.obstacle is None and not last.message.informed  # it leads nobody
    # The same readings again but changed: trusted at once.
    out = r.step(Perception(0.3, scan(0.9), LightReading(0.5)), [], n / 60)
    assert not r.range_stuck and out.obstacle is not None


def test_a_robot_standing_still_or_in_open_space_is_not_stuck() -> None:
    r = controller()
    run(r, [scan(1.0)] * 120, [0.0] * 120)  # not turning, not moving: nothing to tell
    assert not r.range_stuck
    r = controller()
    # No return anywhere, in a new scan each time (a working sensor in open space).
    empty = [RangeScan(ANGLES, np.full(ANGLES.shape, math.inf)) for _ in range(120)]
    run(r, empty, [0.002 * k for k in range(120)])
    assert not r.range_stuck


def test_a_sensor_that_stopped_delivering_scans_is_stuck_whatever_it_last_showed() -> None:
    r = controller()
    last = RangeScan(ANGLES, np.full(ANGLES.shape, math.inf))  # it saw nothing, then stopped
    run(r, [last] * 120, [0.002 * k for k in range(120)])
    assert r.range_stuck
    r = controller()
    run(r, [RangeScan.empty()] * 120, [0.002 * k for k in range(120)])  # no range sensor
    assert not r.range_stuck


def test_the_watch_can_be_turned_off() -> None:
    cfg = ControllerConfig.model_validate({"sensing": {"range_stuck_after_s": 0.0}})
    r = controller(cfg)
    run(r, [scan(1.0)] * 120, [0.002 * k for k in range(120)])
    assert not r.range_stuck


def _blind(r: RobotController, nearest_m: float | None):
    """Make ``r``'s sensor stuck while it turns, with its nearest teammate ``nearest_m``
    away; its last output."""
    frozen = scan(1.0)
    out = None
    for k in range(120):
        out = r.step(Perception(0.002 * k, frozen, LightReading(0.5)), [], k / 60, None, nearest_m)
    assert r.range_stuck and out is not None
    return out


def test_a_blind_robot_no_teammate_covers_stops_the_team() -> None:
    out = _blind(controller(), None)
    assert out.message.blind_hops == 0 and out.message.halt_hops == 0
    assert out.command.drive_force_n == 0.0  # sensing.blind_speed_factor = 0: it stops
    # A teammate that hears it stops too, and passes the news on.
    mate = RobotController(1, Mounting(-0.5, 0.0, 0.5), ControllerConfig(), 0.0, LIMITS)
    heard = mate.step(Perception(0.0, scan(5.0), LightReading(0.5)), [out.message], 0.0)
    assert heard.command.drive_force_n == 0.0
    assert heard.message.halt_hops == 1 and heard.message.blind_hops == 1
    # Once the sensor sees again (its readings change) the news stops; counts that
    # linger expire past the horizon.
    r = controller()
    _blind(r, None)
    again = r.step(Perception(0.3, scan(0.9), LightReading(0.5)), [], 2.1, None, None)
    assert not r.range_stuck and again.message.halt_hops is None


def test_a_blind_robot_a_teammate_covers_does_not_stop_the_team() -> None:
    out = _blind(controller(), 0.6)  # a teammate 0.6 m away (sensing.blind_cover_m 0.75)
    assert out.message.blind_hops == 0 and out.message.halt_hops is None
    assert out.command.drive_force_n > 0.0
    # Its teammates judge obstacles by the team's footprint meanwhile, as with a silent
    # teammate: one beside another part of the team counts by its distance from it.
    mount = Mounting(-0.5, 0.0, 0.5, half_width_m=0.3)
    mate = RobotController(1, mount, ControllerConfig(), 0.0, LIMITS)
    ahead = scan(1.1)  # 1.1 m ahead of the trailing robot: 0.1 m ahead of the payload
    step = mate.step(Perception(0.0, ahead, LightReading(0.5)), [out.message], 0.0)
    assert step.obstacle is not None and step.obstacle.too_close
    assert step.command.drive_force_n != 0.0  # it drives on (backing off), not stopped
    alone = RobotController(1, mount, ControllerConfig(team_size=3), 0.0, LIMITS)
    calm = alone.step(Perception(0.0, ahead, LightReading(0.5)), [], 0.0, 2)
    assert calm.obstacle is not None and not calm.obstacle.too_close
