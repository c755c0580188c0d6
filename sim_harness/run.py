"""One team run: a world, one agent per robot, the in-memory bus, the record.

The agents are the same runtime that runs one per process on robots; here
they are ticked in robot-number order each control step (lock-step), with
neighbour messages over a range-limited in-memory bus.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coopnav.agent import Agent, AgentFault, TickRecord
from coopnav.core import ControllerConfig, RobotController
from coopnav.hal.base import ActuatorCommand
from coopnav.hal.noise import NoiseConfig, NoisyHAL
from coopnav.hal.sim import SimDriveConfig, SimHAL, SimHALConfig, SimSensorConfig
from coopnav.transport.bus import BusConfig
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.world_messages import TickReport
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


def _robot_row(
    world: World,
    k: int,
    failed: bool,
    report: TickRecord | TickReport | None,
    sent: ActuatorCommand | None,
) -> dict[str, Any]:
    x, y, yaw = world.io.poses[k]
    vx, vy = world.robot_velocity(k)
    return {
        "id": k,
        "failed": failed,
        "x_m": x,
        "y_m": y,
        "yaw_rad": yaw,
        "vx_mps": vx,
        "vy_mps": vy,
        **_control_row(report, sent),
    }


def _control_row(
    report: TickRecord | TickReport | None, sent: ActuatorCommand | None
) -> dict[str, Any]:
    """What the robot's controller saw and did this tick (all None without a report)."""
    if report is None or sent is None:
        return dict.fromkeys(_CONTROL_FIELDS)
    if isinstance(report, TickRecord):  # an in-process tick: read it directly
        out = report.output
        obs = out.obstacle
        light = report.frame.light
        err = out.heading_error_rad
        return {
            "d_obs_m": None if obs is None else obs.d_obs_m,
            "theta_obs_rad": None if obs is None else obs.theta_obs_rad,
            "light_bearing_rad": None if light is None else light.bearing_rad,
            "theta_social_rad": out.theta_social_rad,
            "state": out.state.value,
            "backtrack_dir": out.message.backtrack_dir,
            "heading_error_rad": err if err is not None and math.isfinite(err) else None,
            "steering_rad": sent.steering_rad,
            "drive_force_n": sent.drive_force_n,
        }
    return {
        "d_obs_m": report.d_obs_m,
        "theta_obs_rad": report.theta_obs_rad,
        "light_bearing_rad": report.light_bearing_rad,
        "theta_social_rad": report.theta_social_rad,
        "state": report.state.value,
        "backtrack_dir": report.backtrack_dir,
        "heading_error_rad": report.heading_error_rad,
        "steering_rad": sent.steering_rad,
        "drive_force_n": sent.drive_force_n,
    }


def _heard_rows(k: int, report: TickRecord | TickReport) -> list[dict[str, Any]]:
    if isinstance(report, TickRecord):
        return [
            {
                "receiver": k,
                "sender": m.state.robot_id,
                "seq": m.seq,
                "theta_social_rad": m.state.theta_social_rad,
                "d_obs_m": m.state.d_obs_m,
                "state": m.state.state.value,
            }
            for m in report.heard
        ]
    return [
        {
            "receiver": k,
            "sender": h.sender,
            "seq": h.seq,
            "theta_social_rad": h.theta_social_rad,
            "d_obs_m": h.d_obs_m,
            "state": h.state.value,
        }
        for h in report.heard
    ]


_CONTROL_FIELDS = (
    "d_obs_m",
    "theta_obs_rad",
    "light_bearing_rad",
    "theta_social_rad",
    "state",
    "backtrack_dir",
    "heading_error_rad",
    "steering_rad",
    "drive_force_n",
)


class RunLog:
    """The record of one team run: the header, one entry per control step, the result.

    Shared by the batch harness and the world server, so both record a run
    the same way and compute the same result from it.
    """

    def __init__(
        self, spec: RunSpec, world: World, failed: list[int], max_time_s: float, out_dir: Path
    ) -> None:
        self.spec = spec
        self.world = world
        self.failed = failed
        self.max_time_s = max_time_s
        self.out_dir = out_dir
        self.path = out_dir / "record.mcap"
        self.rec = RunRecorder(self.path, keep=True)
        self._n_closed = 0
        # Wall time of the control loop's parts besides the world's own (World.wall_s):
        # the robots' ticks (timed by the loop) and recording (timed here).
        self.wall_s = {"agents": 0.0, "record": 0.0}
        arena = spec.arena
        self.rec.write(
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
                # The world's own settings: enough to rebuild it (sim_harness.replay).
                "physics": spec.physics.model_dump(mode="json"),
                "sensors": spec.sensors.model_dump(mode="json"),
                "drive": spec.drive.model_dump(mode="json"),
                "max_time_s": max_time_s,
            },
        )

    def step(
        self,
        reports: dict[int, tuple[TickRecord | TickReport, ActuatorCommand]],
        dead: Collection[int],
    ) -> float:
        """Record the current step (before physics advances); returns the goal distance."""
        t0 = time.perf_counter()
        world, rec = self.world, self.rec
        t = world.t_s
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
        rows = []
        for k in range(self.spec.robots):
            rs = reports.get(k)
            rows.append(
                _robot_row(world, k, k in dead, rs[0] if rs else None, rs[1] if rs else None)
            )
        rec.write("/robots", t, {"t_s": t, "robots": rows})
        rec.write(
            "/neighbours",
            t,
            {
                "t_s": t,
                "heard": [h for k, (rep, _) in reports.items() for h in _heard_rows(k, rep)],
            },
        )
        self.wall_s["record"] += time.perf_counter() - t0
        return gd

    def closed_collisions(self) -> None:
        """Record the collisions that have ended since the last call."""
        events = self.world.events
        while self._n_closed < len(events) and events[self._n_closed].t_end_s is not None:
            t0 = time.perf_counter()
            ev = events[self._n_closed]
            self.rec.write("/collisions", ev.t_end_s or 0.0, ev.as_dict())
            self._n_closed += 1
            self.wall_s["record"] += time.perf_counter() - t0

    def finish(self, reached: bool, wall_s: float, faults: list[str], **extra: Any) -> None:
        world = self.world
        for ev in world.events[self._n_closed :]:
            self.rec.write("/collisions", world.t_s, ev.as_dict())
        self._n_closed = len(world.events)
        self.rec.write(
            "/result",
            world.t_s,
            {"wall_time_s": wall_s, "faults": faults, "reached": reached, **extra},
        )

    def close(self) -> None:
        self.rec.close()

    def result(
        self, wall0: float, faults: list[str], write_files: bool, **extra: Any
    ) -> dict[str, Any]:
        """Metrics from the record, with the run's identity; writes result.json and the plot."""
        spec, world = self.spec, self.world
        # The messages as written to the record (tests check that reading the file
        # back gives the same metrics).
        record = self.rec.kept if self.rec.kept is not None else load_record(self.path)
        result = compute_metrics(record)
        wall = time.perf_counter() - wall0
        parts = {**self.wall_s, **world.wall_s}
        parts = {k: round(parts[k], 4) for k in ("agents", "physics", "collisions", "record")}
        parts["other"] = round(max(0.0, wall - sum(parts.values())), 4)
        result.update(
            {
                "wall_time_s": wall,
                "wall_breakdown_s": parts,
                "sim_time_s": world.t_s,
                "arena": spec.arena.name,
                "goal": spec.goal_index,
                "seed": spec.seed,
                "failed_ids": self.failed,
                "distance_m": spec.arena.distance_to_goal(spec.goal_index),
                "max_time_s": self.max_time_s,
                "negotiation": spec.config.negotiation.scheme,
                "faults": faults,
                "rtf": round(world.t_s / max(1e-9, wall), 2),
                **extra,
            }
        )
        if write_files:
            import json

            (self.out_dir / "result.json").write_text(json.dumps(result, indent=2))
            if spec.plot:
                from sim_harness.plot import plot_trajectory

                plot_trajectory(record, self.out_dir / "trajectory.png", result)
        return result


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


def make_world(spec: RunSpec) -> World:
    return World(
        spec.arena,
        spec.goal_index,
        spec.robots,
        spec.physics,
        spec.sensors,
        spec.drive,
        gui=spec.gui,
    )


def robot_hal(spec: RunSpec, world: World, k: int) -> NoisyHAL:
    """Robot ``k``'s HAL in this world: the sim backend with the run's sensor noise."""
    return NoisyHAL(
        SimHAL(SimHALConfig(robot_id=k), world.io), spec.noise, seed=spec.seed * 1000 + k
    )


def run_team(
    spec: RunSpec, progress: Callable[[float, float, float], None] | None = None
) -> dict[str, Any]:
    """Run one team to one goal; returns the result (metrics from the record).

    ``progress(t_s, max_time_s, distance_to_goal_m)`` is called about once per
    simulated second.
    """
    spec = with_team_size(spec)
    arena = spec.arena
    max_time, failed = run_limits(spec)
    tmp = None
    if spec.out_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="coopnav-run-")
        out_dir = Path(tmp.name)
    else:
        out_dir = Path(spec.out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    world = make_world(spec)
    network = InMemoryNetwork(
        TEAM, spec.robots, spec.bus, spec.latency_ticks, spec.loss, seed=spec.seed
    )
    yaw0 = math.radians(arena.start.yaw_deg)
    agents: dict[int, Agent] = {}
    for k, place in enumerate(world.layout.places):
        if k in failed:
            world.io.fail(k)
            continue
        ctrl = RobotController(k, place.mounting, spec.config, initial_heading_rad=yaw0)
        agents[k] = Agent(
            k, TEAM, robot_hal(spec, world, k), network.endpoint(k), ctrl, incarnation=k
        )
        agents[k].start()
    faults: list[str] = []
    reached = False
    dead = set(failed)
    try:
        log = RunLog(spec, world, failed, max_time, out_dir)
        try:
            steps_per_s = int(spec.physics.control_hz)
            while world.t_s < max_time:
                reports: dict[int, tuple[TickRecord | TickReport, ActuatorCommand]] = {}
                t0 = time.perf_counter()
                for k in list(agents):
                    try:
                        tr = agents[k].tick()
                    except AgentFault as exc:
                        faults.append(str(exc))
                        world.io.fail(k)
                        dead.add(k)
                        agents.pop(k).close()
                        continue
                    reports[k] = (tr, tr.sent)
                if not agents and not reports:
                    world.io.sense(0)  # keep poses fresh for the record
                network.step()
                log.wall_s["agents"] += time.perf_counter() - t0
                gd = log.step(reports, dead)
                if gd <= arena.goal_radius_m:
                    reached = True
                    break
                world.step()
                log.closed_collisions()
                if progress is not None and world.steps % steps_per_s == 0:
                    progress(world.t_s, max_time, gd)
            log.finish(reached, time.perf_counter() - wall0, faults)
        finally:
            log.close()
    finally:
        for a in agents.values():
            a.close()
        world.close()
    result = log.result(wall0, faults, write_files=spec.out_dir is not None)
    if tmp is not None:
        tmp.cleanup()
    return result
