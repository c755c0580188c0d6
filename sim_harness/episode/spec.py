"""What one team run is: the arena and goal, the team and its failed robots, the seed,
the controller, the bus, the physics, the sensors' noise and faults, the clocks."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coopnav.core import ControllerConfig
from coopnav.hal.faults import SensorFaults
from coopnav.hal.noise import NoiseConfig
from coopnav.hal.sim import SimDriveConfig, SimSensorConfig
from coopnav.live import LiveAddress
from coopnav.transport.bus import BusConfig
from sim_harness.world.arena import Arena
from sim_harness.world.physics import PhysicsConfig


def default_time_limit_s(distance_m: float) -> float:
    """Generous for a team still making progress: 60 s plus 10 s per metre (0.1 m/s)."""
    return 60.0 + distance_m / 0.1


@dataclass
class RunSpec:
    arena: Arena
    goal_index: int = 0
    robots: int = 3
    fail: int | list[int] = 0
    seed: int = 0
    max_time_s: float | None = None
    config: ControllerConfig = field(default_factory=ControllerConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    latency_ticks: int = 1
    jitter_ticks: int = 0  # each message's extra delay, 0..jitter_ticks
    loss: float = 0.0
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    sensors: SimSensorConfig = field(default_factory=SimSensorConfig)
    drive: SimDriveConfig = field(default_factory=SimDriveConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    sensor_faults: SensorFaults = field(default_factory=SensorFaults)
    faulty_robots: tuple[int, ...] = (0,)  # the robots whose sensors have sensor_faults
    out_dir: Path | None = None
    gui: bool = False
    plot: bool = True
    # The record's Foxglove scene (sim_harness.view.scene); benches that read only the
    # record's data leave it out.
    scene: bool = True
    # Serve the run live over the Foxglove WebSocket protocol here (coopnav.live).
    live: LiveAddress | None = None
    live_wait_s: float = 0.0  # wait up to this long for a live client before the first step
    # Each robot's own clock: robot k's reads sim time * (1 + drift_ppm[k] * 1e-6) +
    # offset_s[k] (cycled; empty: sim time). No robot compares another's clock with its own.
    clock_offsets_s: tuple[float, ...] = ()
    clock_drift_ppm: tuple[float, ...] = ()


def choose_failed(n: int, fail: int | list[int], seed: int) -> list[int]:
    if isinstance(fail, list):
        bad = [i for i in fail if not 0 <= i < n]
        if bad:
            raise ValueError(f"failed robot ids {bad} outside 0..{n - 1}")
        return sorted(set(fail))
    if not 0 <= fail < n:
        raise ValueError(f"--fail must be between 0 and {n - 1} for {n} robots, got {fail}")
    rng = np.random.default_rng(seed + 7919)
    return sorted(int(i) for i in rng.choice(n, size=fail, replace=False))


def run_limits(spec: RunSpec) -> tuple[float, list[int]]:
    """The run's time limit and its failed robots."""
    distance = spec.arena.distance_to_goal(spec.goal_index)
    max_time = spec.max_time_s if spec.max_time_s is not None else default_time_limit_s(distance)
    return max_time, choose_failed(spec.robots, spec.fail, spec.seed)


def with_team_size(spec: RunSpec) -> RunSpec:
    """The spec with its controller configuration told the team's size (if it was not)."""
    if spec.config.team_size is not None:
        return spec
    return dataclasses.replace(
        spec, config=spec.config.model_copy(update={"team_size": spec.robots})
    )
