"""One team run: a world, one agent per robot, the in-memory bus, the record.

The agents are the same runtime that runs one per process on robots; here
they are ticked in robot-number order each control step (lock-step), with
neighbour messages over a range-limited in-memory bus.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopnav.agent import Agent, AgentFault
from coopnav.core import ControllerConfig, RobotController
from coopnav.hal.noise import NoiseConfig, NoisyHAL
from coopnav.hal.sim import SimDriveConfig, SimHAL, SimHALConfig, SimSensorConfig
from coopnav.transport.bus import BusConfig
from coopnav.transport.memory import InMemoryNetwork
from sim_harness.arena import Arena
from sim_harness.metrics import compute_metrics
from sim_harness.record import RunRecorder, load_record
from sim_harness.world import PhysicsConfig, World

TEAM = "sim"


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
    loss: float = 0.0
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    sensors: SimSensorConfig = field(default_factory=SimSensorConfig)
    drive: SimDriveConfig = field(default_factory=SimDriveConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    out_dir: Path | None = None
    gui: bool = False
    plot: bool = True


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


def _robot_row(world: World, k: int, failed: bool, rec: Any) -> dict[str, Any]:
    x, y, yaw = world.io.poses[k]
    vx, vy = world.robot_velocity(k)
    row: dict[str, Any] = {
        "id": k,
        "failed": failed,
        "x_m": x,
        "y_m": y,
        "yaw_rad": yaw,
        "vx_mps": vx,
        "vy_mps": vy,
    }
    if rec is None:
        row.update(
            d_obs_m=None,
            theta_obs_rad=None,
            light_bearing_rad=None,
            theta_social_rad=None,
            state=None,
            backtrack_dir=None,
            heading_error_rad=None,
            steering_rad=None,
            drive_force_n=None,
        )
        return row
    out = rec.output
    light = rec.frame.light
    row.update(
        d_obs_m=None if out.obstacle is None else out.obstacle.d_obs_m,
        theta_obs_rad=None if out.obstacle is None else out.obstacle.theta_obs_rad,
        light_bearing_rad=None if light is None else light.bearing_rad,
        theta_social_rad=out.theta_social_rad,
        state=out.state.value,
        backtrack_dir=out.message.backtrack_dir,
        heading_error_rad=out.heading_error_rad,
        steering_rad=rec.sent.steering_rad,
        drive_force_n=rec.sent.drive_force_n,
    )
    return row


def run_team(
    spec: RunSpec, progress: Callable[[float, float, float], None] | None = None
) -> dict[str, Any]:
    """Run one team to one goal; returns the result (metrics from the record).

    ``progress(t_s, max_time_s, distance_to_goal_m)`` is called about once per
    simulated second.
    """
    arena = spec.arena
    distance = arena.distance_to_goal(spec.goal_index)
    max_time = spec.max_time_s if spec.max_time_s is not None else default_time_limit_s(distance)
    failed = choose_failed(spec.robots, spec.fail, spec.seed)
    tmp = None
    if spec.out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="coopnav-run-")
        out_dir = Path(tmp.name)
    else:
        out_dir = Path(spec.out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    record_path = out_dir / "record.mcap"
    wall0 = time.perf_counter()
    world = World(
        arena, spec.goal_index, spec.robots, spec.physics, spec.sensors, spec.drive, gui=spec.gui
    )
    network = InMemoryNetwork(
        TEAM, spec.robots, spec.bus, spec.latency_ticks, spec.loss, seed=spec.seed
    )
    yaw0 = math.radians(arena.start.yaw_deg)
    agents: dict[int, Agent] = {}
    for k, place in enumerate(world.layout.places):
        if k in failed:
            world.io.fail(k)
            continue
        hal = NoisyHAL(
            SimHAL(SimHALConfig(robot_id=k), world.io), spec.noise, seed=spec.seed * 1000 + k
        )
        ctrl = RobotController(k, place.mounting, spec.config, initial_heading_rad=yaw0)
        agents[k] = Agent(k, TEAM, hal, network.endpoint(k), ctrl, incarnation=k)
        agents[k].start()
    faults: list[str] = []
    reached = False
    try:
        with RunRecorder(record_path) as rec:
            rec.write(
                "/run",
                0.0,
                {
                    "arena": arena.model_dump(mode="json"),
                    "goal_index": spec.goal_index,
                    "robots": spec.robots,
                    "failed": failed,
                    "seed": spec.seed,
                    "config": spec.config.model_dump(mode="json"),
                    "layout": {
                        "payload_length_m": world.layout.payload_length_m,
                        "payload_width_m": world.layout.payload_width_m,
                        "mounts": [[p.mounting.x_m, p.mounting.y_m] for p in world.layout.places],
                    },
                    "control_hz": spec.physics.control_hz,
                    "max_time_s": max_time,
                },
            )
            steps_per_s = int(spec.physics.control_hz)
            n_closed = 0
            while world.t_s < max_time:
                t = world.t_s
                ticks: dict[int, Any] = {}
                for k in list(agents):
                    try:
                        ticks[k] = agents[k].tick()
                    except AgentFault as exc:
                        faults.append(str(exc))
                        world.io.fail(k)
                        agents.pop(k).close()
                if not agents and not ticks:
                    world.io.sense(0)  # keep poses fresh for the record
                network.step()
                x, y, yaw = world.payload_pose()
                vx, vy = world.payload_velocity()
                gd = world.distance_to_goal(x, y)
                rec.write(
                    "/payload",
                    t,
                    {
                        "t_s": t,
                        "x_m": x,
                        "y_m": y,
                        "yaw_rad": yaw,
                        "vx_mps": vx,
                        "vy_mps": vy,
                        "goal_distance_m": gd,
                    },
                )
                rec.write(
                    "/robots",
                    t,
                    {
                        "t_s": t,
                        "robots": [
                            _robot_row(world, k, k not in agents, ticks.get(k))
                            for k in range(spec.robots)
                        ],
                    },
                )
                rec.write(
                    "/neighbours",
                    t,
                    {
                        "t_s": t,
                        "heard": [
                            {
                                "receiver": k,
                                "sender": m.robot_id,
                                "seq": m.seq,
                                "theta_social_rad": m.state.theta_social_rad,
                                "d_obs_m": m.state.d_obs_m,
                                "state": m.state.state.value,
                            }
                            for k, tr in ticks.items()
                            for m in tr.heard
                        ],
                    },
                )
                if gd <= arena.goal_radius_m:
                    reached = True
                    break
                world.step()
                for ev in world.events[n_closed:]:
                    if ev.t_end_s is None:
                        break
                    rec.write("/collisions", ev.t_end_s, ev.as_dict())
                    n_closed += 1
                if progress is not None and world.steps % steps_per_s == 0:
                    progress(world.t_s, max_time, gd)
            for ev in world.events[n_closed:]:
                rec.write("/collisions", world.t_s, ev.as_dict())
            wall = time.perf_counter() - wall0
            summary_stub = {"wall_time_s": wall, "faults": faults, "reached": reached}
            rec.write("/result", world.t_s, summary_stub)
    finally:
        for a in agents.values():
            a.close()
        world.close()
    record = load_record(record_path)
    result = compute_metrics(record)
    result.update(
        {
            "wall_time_s": time.perf_counter() - wall0,
            "sim_time_s": world.t_s,
            "arena": arena.name,
            "goal": spec.goal_index,
            "seed": spec.seed,
            "failed_ids": failed,
            "distance_m": distance,
            "max_time_s": max_time,
            "negotiation": spec.config.negotiation.scheme,
            "faults": faults,
            "rtf": round(world.t_s / max(1e-9, time.perf_counter() - wall0), 2),
        }
    )
    if spec.out_dir is not None:
        import json

        (out_dir / "result.json").write_text(json.dumps(result, indent=2))
        if spec.plot:
            from sim_harness.plot import plot_trajectory

            plot_trajectory(record, out_dir / "trajectory.png", result)
    if tmp is not None:
        tmp.cleanup()
    return result
