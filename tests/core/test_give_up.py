"""A robot stuck again and again (driving, not moving) stops for good rather than push
the team into what holds it once more."""

from __future__ import annotations

import math

from coopnav.core import ControllerConfig, RobotController
from coopnav.core.types import ActuatorLimits, LightReading, Mounting, Perception, RangeScan

LIMITS = ActuatorLimits(math.radians(30.0), 20.0)


def drive_against_a_wall(cfg: ControllerConfig, seconds: float) -> list:
    """The robot never moves, whatever it commands (pressed against something unseen)."""
    r = RobotController(0, Mounting(0.5, 0.0, 0.5), cfg, 0.0, LIMITS)
    outs = []
    for k in range(int(seconds * 60)):
        p = Perception(0.0, RangeScan.empty(), LightReading(0.0), (1.0, 1.0))
        outs.append(r.step(p, [], k / 60))
    return r, outs


def test_stuck_six_times_the_robot_stops_driving_for_good() -> None:
    r, outs = drive_against_a_wall(ControllerConfig(), 60.0)
    assert r.gave_up
    first = next(k for k, o in enumerate(outs) if o.command.drive_force_n == 0.0 and r.gave_up)
    assert all(
        o.command.drive_force_n == 0.0 and o.command.steering_rad == 0.0 for o in outs[first + 60 :]
    )
    # Before giving up it backed off each time it was stuck (stall reversing).
    assert any(o.command.drive_force_n < 0.0 for o in outs[:first])


def test_giving_up_can_be_turned_off_and_needs_stall_detection() -> None:
    for over in ({"give_up_after_stalls": 0}, {"stall_window_s": 0.0}):
        cfg = ControllerConfig.model_validate({"backtrack": over})
        r, outs = drive_against_a_wall(cfg, 60.0)
        assert not r.gave_up
        assert outs[-1].command.drive_force_n != 0.0
