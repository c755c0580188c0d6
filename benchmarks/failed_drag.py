"""Can the live robots of a team move the payload and their failed teammates? Measured in
the model (not in the test run).

A failed robot holds its steering straight and its wheels drag (``SimDriveConfig
.failed_brake_force_n`` at the wheel); a live one drives with up to
``max_drive_force_n``. The force balance in a straight line is the model's constants;
turning is not a force balance (a failed robot's locked wheels slide sideways, with the
ground's friction), so it is measured: the six-robot team of the robustness bench on
open ground, every live robot at full drive, straight, then steering at the
limit the way a turn needs (front robots one way, rear ones the other, middle ones
straight), for 6 s each; the payload's speed and yaw rate.

    python benchmarks/failed_drag.py [--robots 6]

Last line: JSON of every case.
"""

from __future__ import annotations

import argparse
import json
import math

from coopnav.hal.base import ActuatorCommand
from sim_harness.episode.spec import RunSpec
from sim_harness.experiments.jobs import scalability_arena
from sim_harness.world.physics import World
from sim_harness.world.team import team_layout

SECONDS = 6.0


def trial(n: int, failed: list[int], steer_deg: float) -> tuple[float, float]:
    """(payload speed m/s, yaw rate deg/s) with ``failed`` dragging."""
    spec = RunSpec(arena=scalability_arena(), goal_index=0, robots=n)
    lay = team_layout(n)
    w = World(spec.arena, 0, n, spec.physics, spec.sensors, spec.drive)
    try:
        for k in failed:
            w.io.fail(k)
        x0, y0, yaw0 = w.payload_pose()
        for _ in range(int(SECONDS * spec.physics.control_hz)):
            for k in range(n):
                if k in failed:
                    continue
                x = lay.places[k].mounting.x_m
                side = 1.0 if x > 0.1 else (-1.0 if x < -0.1 else 0.0)
                steer = math.radians(steer_deg) * side
                w.io.actuate(k, ActuatorCommand(steer, spec.drive.max_drive_force_n))
            w.step()
        x1, y1, yaw1 = w.payload_pose()
    finally:
        w.close()
    yaw = math.degrees(math.remainder(yaw1 - yaw0, 2 * math.pi))
    return math.hypot(x1 - x0, y1 - y0) / SECONDS, yaw / SECONDS


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", type=int, default=6)
    args = ap.parse_args()
    n = args.robots
    spec = RunSpec(arena=scalability_arena(), goal_index=0, robots=n)
    d, ph = spec.drive, spec.physics
    print(
        f"model: drive {d.max_drive_force_n:g} N per live robot, drag "
        f"{d.failed_brake_force_n:g} N per failed robot (straight), wheel friction "
        f"{ph.wheel_friction:g}, payload {ph.payload_mass_kg * max(1.0, n / 3.0):g} kg"
    )
    lay = team_layout(n)
    print("mounts:", [(round(p.mounting.x_m, 2), round(p.mounting.y_m, 2)) for p in lay.places])
    cases = [[], list(range(n - 1, n - 4, -1))]
    four = [[2, 3, 4, 5], [0, 1, 2, 3], [0, 2, 3, 5], [1, 2, 4, 5], [0, 1, 3, 4]]
    cases += [f for f in four if max(f) < n] + [list(range(1, n))]
    rows = []
    for failed in cases:
        live = n - len(failed)
        straight = trial(n, failed, 0.0)
        turning = trial(n, failed, d.steering_limit_deg)
        balance = live * d.max_drive_force_n - len(failed) * d.failed_brake_force_n
        rows.append(
            {
                "failed": failed,
                "net_straight_force_n": balance,
                "speed_mps": round(straight[0], 3),
                "turn_speed_mps": round(turning[0], 3),
                "yaw_rate_dps": round(turning[1], 1),
            }
        )
        print(
            f"failed {failed}: straight {straight[0]:.3f} m/s (net force {balance:g} N); "
            f"turning {turning[0]:.3f} m/s at {turning[1]:+.1f} deg/s",
            flush=True,
        )
    print(json.dumps({"robots": n, "cases": rows}))


if __name__ == "__main__":
    main()
