"""One team run: a world, its robots' commands each control step, the record, the result.

``run_loop`` is the loop of every team run; a ``TeamDriver`` supplies how one
tick's commands are obtained. ``run_team`` drives it with in-process agents
(``InProcessAgents``: the same runtime that runs one per process on robots,
ticked in robot-number order each control step, with neighbour messages over
a range-limited in-memory bus); the world server (``sim_harness.serve.world_server``)
drives it with agent processes.
"""

from __future__ import annotations

import contextlib
import math
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, Protocol, TypeVar

from coopnav.agent import Agent, AgentFault
from coopnav.core import RobotController
from coopnav.hal.base import ActuatorCommand, RobotHAL, SensorFrame
from coopnav.hal.faults import FaultyHAL, SensorFaults
from coopnav.hal.noise import NoisyHAL
from coopnav.hal.registry import make_hal
from coopnav.hal.sim import SimHALConfig
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.messages import Envelope
from coopnav.transport.world_messages import TickFacts, TickValues
from sim_harness.episode.run_log import RunLog
from sim_harness.episode.spec import RunSpec, run_limits, with_team_size
from sim_harness.world.physics import World

T = TypeVar("T")

TEAM = "sim"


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


# What each robot reported of a tick, and its command.
Reports = dict[int, tuple[TickValues, ActuatorCommand]]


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
        try:
            # The record first: a live view's server is up, and a client it waits for has
            # subscribed, before any robot is asked to start.
            log = RunLog(spec, world, failed, max_time, out)
        except BaseException:
            try:
                driver.close()
            finally:
                world.close()
            raise
        wall0 += log.waited_s  # waiting for a live client is not the run's time
        reached = False
        reason = "stopped"
        try:
            try:
                driver.begin(world, failed)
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
        # Who a robot negotiates with, and how many, is its controller's choice; the bus
        # picks them.
        neg = spec.config.negotiation
        bus = spec.bus.model_copy(
            update={"selection": neg.neighbour_selection, "max_neighbours": neg.max_neighbours}
        )
        self.network = InMemoryNetwork(
            TEAM,
            spec.robots,
            bus,
            spec.latency_ticks,
            spec.loss,
            seed=spec.seed,
            jitter_ticks=spec.jitter_ticks,
            rounds=neg.rounds,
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

    def _fail(self, world: World, k: int, exc: AgentFault) -> None:
        self.faults.append(str(exc))
        world.io.fail(k)
        self.dead.add(k)
        self.agents.pop(k).close()

    def _each(self, world: World, act: Callable[[int], T]) -> dict[int, T]:
        """``act(k)`` for every live robot in number order; a robot whose agent faults
        fails (its robot stops, it is dropped from the team)."""
        out = {}
        for k in list(self.agents):
            try:
                out[k] = act(k)
            except AgentFault as exc:
                self._fail(world, k, exc)
        return out

    def commands(self, world: World) -> Reports:
        agents = self.agents
        rounds = self.spec.config.negotiation.rounds
        if rounds == 1:
            records = self._each(world, lambda k: agents[k].tick())
        else:
            # Every robot's rounds in step: the network delivers each round's messages
            # in the next.
            def first_round(k: int) -> tuple[SensorFrame, tuple[tuple[Envelope, ...], Envelope]]:
                frame = agents[k].sense()
                return frame, agents[k].negotiate(frame)

            firsts = self._each(world, first_round)
            last = {k: message for k, (_, (_, message)) in firsts.items()}
            for _ in range(rounds - 1):
                self.network.step()
                relayed = self._each(world, lambda k: agents[k].relay(firsts[k][0])[1])
                last.update({k: m for k, m in relayed.items() if m is not None})
            records = self._each(
                world, lambda k: agents[k].drive(firsts[k][0], firsts[k][1][0], last[k])
            )
        reports: Reports = {
            k: (TickFacts.of(rec.output, rec.frame.light, rec.heard), rec.sent)
            for k, rec in records.items()
        }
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
