"""Re-simulate a record's physics from the commands it holds, open loop.

The world is rebuilt from the record's ``/run`` message (arena, goal, team,
physics, sensor and drive settings) and stepped with each robot's recorded
command applied at the control step it was sent, and failed robots failed
when the record says so; no controller, sensor or bus runs. pybullet is
deterministic, so the payload follows the recorded path exactly. A replay
therefore checks that a record is complete and that the run's physics is
reproducible: another pybullet build, another solver setting or an edited
command shows as a deviation from the recorded path. Timing the stepping
alone gives what pybullet itself spent on that run: the limit a full run,
with its controllers, sensors and record, is compared against
(``benchmarks/sim_speed.py``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from coopnav.hal.base import ActuatorCommand
from coopnav.hal.sim.config_sim import SimDriveConfig, SimSensorConfig
from sim_harness.world.arena import Arena
from sim_harness.world.physics import PhysicsConfig, World

DEFAULT_TOLERANCE_M = 1e-6


class ReplayError(ValueError):
    """The record cannot be replayed (it lacks what rebuilding its world needs)."""


@dataclass(frozen=True)
class ReplayResult:
    steps: int  # control steps compared with the record
    sim_time_s: float
    max_deviation_m: float  # payload centre against the record, over every step
    first_deviation_step: int | None  # first step beyond the tolerance (None: none)
    first_deviation_t_s: float | None
    tolerance_m: float
    physics_wall_s: float  # wall time inside pybullet's stepping alone

    @property
    def reproduced(self) -> bool:
        return self.first_deviation_step is None

    @property
    def physics_rtf(self) -> float:
        """Simulated seconds per wall second of the stepping alone."""
        return self.sim_time_s / self.physics_wall_s if self.physics_wall_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        return {
            "reproduced": self.reproduced,
            "steps": self.steps,
            "sim_time_s": self.sim_time_s,
            "max_deviation_m": self.max_deviation_m,
            "first_deviation_step": self.first_deviation_step,
            "first_deviation_t_s": self.first_deviation_t_s,
            "tolerance_m": self.tolerance_m,
            "physics_wall_s": self.physics_wall_s,
            "physics_rtf": round(self.physics_rtf, 2),
        }


def _world_of(run: Mapping[str, Any]) -> World:
    missing = [
        f for f in ("arena", "goal_index", "robots", "physics", "sensors", "drive") if f not in run
    ]
    if missing:
        raise ReplayError(
            f"the record's /run message lacks {', '.join(missing)} (written by an older "
            "coopnav?): its world cannot be rebuilt"
        )
    return World(
        Arena.model_validate(run["arena"]),
        run["goal_index"],
        run["robots"],
        PhysicsConfig.model_validate(run["physics"]),
        SimSensorConfig.model_validate(run["sensors"]),
        SimDriveConfig.model_validate(run["drive"]),
    )


def replay(
    record: Mapping[str, Sequence[Mapping[str, Any]]],
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> ReplayResult:
    """Replay ``record`` (as ``load_record`` returns it); see the module docstring."""
    if not record.get("/run"):
        raise ReplayError("the record has no /run message")
    payloads, rows = record.get("/payload", ()), record.get("/robots", ())
    if len(payloads) != len(rows):
        raise ReplayError(
            f"the record has {len(payloads)} /payload and {len(rows)} /robots messages: "
            "they must be one per control step"
        )
    run = record["/run"][0]
    world = _world_of(run)
    io = world.io
    try:
        failed: set[int] = set()
        for k in run.get("failed", ()):
            io.fail(k)
            failed.add(k)
        max_dev, first_bad = 0.0, None
        for step, (p, r) in enumerate(zip(payloads, rows, strict=True)):
            if step:
                world.step_physics()
            x, y, _ = world.payload_pose()
            dev = math.hypot(x - p["x_m"], y - p["y_m"])
            max_dev = max(max_dev, dev)
            if first_bad is None and dev > tolerance_m:
                first_bad = step
            for row in r["robots"]:
                k = row["id"]
                if row["failed"]:
                    if k not in failed:
                        io.fail(k)
                        failed.add(k)
                elif row.get("steering_rad") is not None:
                    if k in failed:  # answering again (a world server revives a robot)
                        io.failed.discard(k)
                        failed.discard(k)
                    io.actuate(k, ActuatorCommand(row["steering_rad"], row["drive_force_n"]))
        return ReplayResult(
            steps=len(rows),
            sim_time_s=world.t_s,
            max_deviation_m=max_dev,
            first_deviation_step=first_bad,
            first_deviation_t_s=None if first_bad is None else first_bad / world.physics.control_hz,
            tolerance_m=tolerance_m,
            physics_wall_s=world.wall_s["physics"],
        )
    finally:
        world.close()
