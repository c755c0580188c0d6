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
