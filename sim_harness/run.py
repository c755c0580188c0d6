"""One team run: a world, its robots' commands each control step, the record, the result.

``run_loop`` is the loop of every team run; a ``TeamDriver`` supplies how one
tick's commands are obtained. ``run_team`` drives it with in-process agents
(``InProcessAgents``: the same runtime that runs one per process on robots,
ticked in robot-number order each control step, with neighbour messages over
a range-limited in-memory bus); the world server (``sim_harness.world_server``)
drives it with agent processes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import tempfile
import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from coopnav.agent import Agent, AgentFault
from coopnav.core import ControllerConfig, RobotController
from coopnav.hal.base import ActuatorCommand, RobotHAL
from coopnav.hal.faults import FaultyHAL, SensorFaults
from coopnav.hal.noise import NoiseConfig, NoisyHAL
from coopnav.hal.registry import make_hal
from coopnav.hal.sim import SimDriveConfig, SimHALConfig, SimSensorConfig
from coopnav.transport.bus import BusConfig
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.world_messages import TickReport
from sim_harness.arena import Arena
from sim_harness.metrics import compute_metrics
from sim_harness.record import (
    COMMAND_FIELDS,
    CONTROL_FIELDS,
    HEARD_FIELDS,
    RunRecorder,
    load_record,
)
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


def _robot_row(
    world: World,
    k: int,
    failed: bool,
    report: TickReport | None,
    sent: ActuatorCommand | None,
) -> dict[str, Any]:
    """Robot ``k``'s row of /robots: its pose (the world's), then what its controller saw
    and did this tick (all None without a report); the fields are the record's schema."""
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
    if report is None or sent is None:
        row.update(dict.fromkeys(CONTROL_FIELDS + COMMAND_FIELDS))
        return row
    for f in CONTROL_FIELDS:
        v = getattr(report, f)
        row[f] = v.value if isinstance(v, StrEnum) else v
    row["steering_rad"] = sent.steering_rad
    row["drive_force_n"] = sent.drive_force_n
    return row


def _heard_rows(k: int, report: TickReport) -> list[dict[str, Any]]:
    rows = []
    for h in report.heard:
        row: dict[str, Any] = {"receiver": k}
        for f in HEARD_FIELDS:
            v = getattr(h, f)
            row[f] = v.value if isinstance(v, StrEnum) else v
        rows.append(row)
    return rows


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
        reports: dict[int, tuple[TickReport, ActuatorCommand]],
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
                "failed_at_start_ids": self.failed,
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


def robot_hal(spec: RunSpec, world: World, k: int) -> RobotHAL:
    """Robot ``k``'s HAL in this world: the sim backend with the run's sensor noise (and
    sensor faults, if it is one of ``faulty_robots``)."""
    offsets, drifts = spec.clock_offsets_s, spec.clock_drift_ppm
    cfg = SimHALConfig(
        robot_id=k,
        clock_offset_s=offsets[k % len(offsets)] if offsets else 0.0,
        clock_drift_ppm=drifts[k % len(drifts)] if drifts else 0.0,
    )
    hal: RobotHAL = NoisyHAL(make_hal(cfg, port=world.io), spec.noise, seed=spec.seed * 1000 + k)
    if k in spec.faulty_robots and spec.sensor_faults != SensorFaults():
        hal = FaultyHAL(hal, spec.sensor_faults, seed=spec.seed * 1000 + 500 + k)
    return hal


Reports = dict[int, tuple[TickReport, ActuatorCommand]]


class TeamDriver(Protocol):
    """How a run's robots are driven: everything the run loop leaves to its caller.

    ``begin`` sets the robots up in the new world; ``commands`` obtains one tick's
    commands (applied to the world's robots before it returns) and what each robot
    that answered reported; ``end`` is told why the run ended, before ``close``."""

    dead: set[int]  # robots that are failed now (recorded as such)
    faults: list[str]

    def begin(self, world: World, failed: list[int]) -> None: ...
    def commands(self, world: World) -> Reports: ...
    def end(self, reason: str) -> None: ...
    def close(self) -> None: ...
    def extra(self) -> dict[str, Any]: ...


def run_loop(
    spec: RunSpec,
    driver: TeamDriver,
    out_dir: Path | None,
    progress: Callable[[float, float, float], None] | None = None,
) -> dict[str, Any]:
    """Run one team to one goal: the world, the driver's commands each control step, the
    record, and the result computed from the record. The one loop of every team run
    (in-process agents, or agent processes served by the world server).

    ``out_dir``: where result.json, record.mcap and the plot go (None: a temporary
    folder, and no files kept). ``progress(t_s, max_time_s, distance_to_goal_m)`` is
    called about once per simulated second."""
    max_time, failed = run_limits(spec)
    with _output_dir(out_dir) as out:
        wall0 = time.perf_counter()
        world = make_world(spec)
        reached = False
        reason = "stopped"
        try:
            driver.begin(world, failed)
            log = RunLog(spec, world, failed, max_time, out)
            try:
                steps_per_s = int(spec.physics.control_hz)
                while world.t_s < max_time:
                    t0 = time.perf_counter()
                    reports = driver.commands(world)
                    log.wall_s["agents"] += time.perf_counter() - t0
                    gd = log.step(reports, driver.dead)
                    if gd <= spec.arena.goal_radius_m:
                        reached = True
                        break
                    world.step()
                    log.closed_collisions()
                    if progress is not None and world.steps % steps_per_s == 0:
                        progress(world.t_s, max_time, gd)
                reason = "reached" if reached else "time_limit"
                log.finish(reached, time.perf_counter() - wall0, driver.faults, **driver.extra())
            finally:
                log.close()
        finally:
            try:
                driver.end(reason)
            finally:
                driver.close()
                world.close()
        return log.result(wall0, driver.faults, write_files=out_dir is not None, **driver.extra())


@contextlib.contextmanager
def _output_dir(out_dir: Path | None) -> Iterator[Path]:
    """``out_dir``, created, or a temporary folder removed afterwards."""
    if out_dir is None:
        with tempfile.TemporaryDirectory(prefix="coopnav-run-") as tmp:
            yield Path(tmp)
        return
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    yield out


class InProcessAgents:
    """A batch run's driver: one agent per robot in this process, ticked in robot-number
    order each control step (lock-step), over a range-limited in-memory bus."""

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        # Who a robot negotiates with is its controller's choice; the bus picks them.
        bus = spec.bus.model_copy(update={"selection": spec.config.negotiation.neighbour_selection})
        self.network = InMemoryNetwork(
            TEAM,
            spec.robots,
            bus,
            spec.latency_ticks,
            spec.loss,
            seed=spec.seed,
            jitter_ticks=spec.jitter_ticks,
        )
        self.agents: dict[int, Agent] = {}
        self.dead: set[int] = set()
        self.faults: list[str] = []

    def begin(self, world: World, failed: list[int]) -> None:
        spec = self.spec
        yaw0 = math.radians(spec.arena.start.yaw_deg)
        self.dead = set(failed)
        for k, place in enumerate(world.layout.places):
            if k in failed:
                world.io.fail(k)
                continue
            ctrl = RobotController(k, place.mounting, spec.config, initial_heading_rad=yaw0)
            agent = Agent(
                k, TEAM, robot_hal(spec, world, k), self.network.endpoint(k), ctrl, incarnation=k
            )
            self.agents[k] = agent
            agent.start()

    def commands(self, world: World) -> Reports:
        reports: Reports = {}
        agents = self.agents
        for k in list(agents):
            try:
                rec = agents[k].tick()
            except AgentFault as exc:
                self.faults.append(str(exc))
                world.io.fail(k)
                self.dead.add(k)
                agents.pop(k).close()
                continue
            reports[k] = (TickReport.of(rec.output, rec.frame.light, rec.heard), rec.sent)
        if not agents and not reports:
            world.io.sense(0)  # keep poses fresh for the record
        self.network.step()
        return reports

    def end(self, reason: str) -> None:
        pass

    def close(self) -> None:
        for a in self.agents.values():
            a.close()

    def extra(self) -> dict[str, Any]:
        return {}


def run_team(
    spec: RunSpec, progress: Callable[[float, float, float], None] | None = None
) -> dict[str, Any]:
    """Run one team to one goal with in-process agents; returns the result (metrics
    from the record). ``progress(t_s, max_time_s, distance_to_goal_m)`` is called about
    once per simulated second."""
    spec = with_team_size(spec)
    return run_loop(spec, InProcessAgents(spec), spec.out_dir, progress)
