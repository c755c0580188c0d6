"""``coopnav-agent``: one robot's agent, as its own process.

    coopnav-agent --hal BACKEND --team T --robot ID [--hal-config FILE] [--config FILE]
                  [--zenoh-config FILE] [--connect EP ...] [--listen EP ...]
                  [--team-key FILE | --insecure] [--live [HOST:PORT]] [--log-level L]

The same runtime (``coopnav.agent.Agent``) the batch harness drives, with the
Zenoh neighbour bus. The backends are the registered ones
(``coopnav.hal.registry``), each with its own configuration model
(``--hal-config``) and options: ``--hal mavlink`` drives a robot's firmware
over MAVLink (``--device``, docs/mavlink.md); ``--hal sim`` reaches the robot
through the world server of team T (``coopnav-sim world``); ``--hal fake``
drives the in-package test double at wall-clock pace (for trying the bus
without a world).

A team key (``--team-key``: every robot of the team the same file) makes the
team's messages its own: without one anyone on the Zenoh network can send
messages the robot takes for a teammate's or its world's. An agent of a real
robot (``--hal mavlink``) refuses to start without one unless told
``--insecure``; ``coopnav-sim world`` makes a key for its run and names its
file in its first line of output.

``--live`` serves the robot's own view (its scan, the neighbours' messages it used, its
command, its controller's state) to Foxglove over WebSocket, on loopback unless told
another address (``coopnav.agent.live``, docs/viewing.md).

Exit status: 0 after SIGINT/SIGTERM (the robot is stopped, Zenoh resources are
undeclared and the session closed) or when the run ends (the world server ends
it, or the robot powers off); 1 when the robot was stopped because its world
server, link, HAL or controller failed; 2 for bad options or files. The last
stdout line is a JSON object with the robot, why it stopped, its control-loop
period, its bus counters and its link's.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter, ValidationError

from coopnav.agent.runtime import Agent, AgentFault
from coopnav.config_files import load_config
from coopnav.core import RobotController
from coopnav.core.config import NegotiationConfig
from coopnav.core.controller import SensorReachError
from coopnav.core.model import ConfigError, validate_model
from coopnav.core.types import MAX_ROBOT_ID
from coopnav.live import DEFAULT_ADDRESS, LiveAddress, LiveError, parse_address, require_sdk
from coopnav.pacing import Pacer
from coopnav.process import RobotShell, robot_main
from coopnav.transport.auth import MAKE_KEY, TeamKey, TeamKeyError
from coopnav.transport.bus import BusConfig
from coopnav.transport.messages import TeamName
from coopnav.transport.zenoh_session import (
    ZenohConfigError,
    add_zenoh_options,
    close_session,
    session_from_options,
)

log = logging.getLogger("coopnav.agent")


def build_parser() -> argparse.ArgumentParser:
    from coopnav.hal.registry import backends

    avail = backends()
    ap = argparse.ArgumentParser(
        prog="coopnav-agent",
        description=__doc__.split("\n\n")[0],
        epilog="backends: " + "; ".join(f"{b.name}: {b.summary}" for b in avail),
    )
    ap.add_argument("--hal", choices=[b.name for b in avail], required=True, help="robot backend")
    ap.add_argument(
        "--hal-config",
        type=Path,
        help="the backend's configuration (TOML or JSON; its fields: docs/architecture.md)",
    )
    ap.add_argument("--fake-config", type=Path, help=argparse.SUPPRESS)  # former name
    ap.add_argument("--team", required=True, help="team name (letters, digits, _ and -)")
    ap.add_argument("--robot", type=int, required=True, help="robot number in the team, 0..N-1")
    ap.add_argument("--config", type=Path, help="controller configuration (TOML or JSON)")
    add_zenoh_options(ap)
    ap.add_argument(
        "--insecure",
        action="store_true",
        help="run without a team key (anyone on the Zenoh network can steer the robot)",
    )
    bus = ap.add_argument_group("neighbour bus")
    bus.add_argument("--comm-range-m", type=float, default=BusConfig().comm_range_m)
    bus.add_argument(
        "--max-neighbours",
        type=int,
        default=None,
        help="override the controller configuration's negotiation.max_neighbours (2): how "
        "many neighbours the robot negotiates with, which its bus picks",
    )
    bus.add_argument(
        "--round-wait-ms",
        type=float,
        default=5.0,
        help="with negotiation.rounds > 1: how long each relay round waits at most for the "
        "neighbours' next messages (a silent neighbour costs a round this, never more)",
    )
    bus.add_argument("--stale-after-s", type=float, default=BusConfig().stale_after_s)
    bus.add_argument(
        "--beacon-period-s",
        type=float,
        default=BusConfig().beacon_period_s,
        help="how often the robot's message also goes to the whole team (0: every message "
        "to everyone, no beacons)",
    )
    bus.add_argument(
        "--neighbour-selection",
        choices=["nearest", "ring"],
        default=None,
        help="override the controller configuration's negotiation.neighbour_selection",
    )
    for b in avail:  # each backend's own options, overriding fields of its configuration
        if b.options:
            g = ap.add_argument_group(f"--hal {b.name}")
            for o in b.options:
                g.add_argument(o.flag, type=o.type, default=None, help=o.help)
    ap.add_argument(
        "--live",
        nargs="?",
        const=DEFAULT_ADDRESS,
        metavar="HOST:PORT",
        help=f"serve this robot's view to Foxglove over WebSocket (default {DEFAULT_ADDRESS}; "
        "needs the [live] extra)",
    )
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return ap


def _live(args: argparse.Namespace) -> LiveAddress | None:
    """``--live``'s address, with the SDK checked for before anything starts."""
    if args.live is None:
        return None
    try:
        require_sdk()
        return parse_address(args.live)
    except LiveError as exc:
        raise ConfigError(str(exc)) from None


def _backend_config(args: argparse.Namespace) -> Any:
    """The chosen backend's configuration: ``--hal-config`` and that backend's options.
    An option of another backend is a user error."""
    from coopnav.hal.registry import backends, load_backend_config

    path = args.hal_config
    if args.fake_config is not None:
        if args.hal != "fake" or path is not None:
            raise ConfigError("--fake-config is --hal-config for --hal fake; give one of them")
        path = args.fake_config
    overrides: dict[str, Any] = {}
    for b in backends():
        for o in b.options:
            value = getattr(args, o.flag.lstrip("-").replace("-", "_"))
            if value is None:
                continue
            if b.name != args.hal:
                raise ConfigError(f"{o.flag} is an option of --hal {b.name}, not --hal {args.hal}")
            overrides[o.field] = value
    return load_backend_config(args.hal, path, overrides, for_process=True)


def _team_key(args: argparse.Namespace) -> TeamKey | None:
    """The team key ``--team-key`` names; None with ``--insecure``. A real robot's agent
    (``Backend.real``) refuses to run with neither."""
    from coopnav.hal.registry import backend

    if args.team_key is not None and args.insecure:
        raise ConfigError("give --team-key or --insecure, not both")
    if args.team_key is None:
        if backend(args.hal).real and not args.insecure:
            raise ConfigError(
                f"--hal {args.hal} drives a real robot: without a team key anyone on its "
                "Zenoh network can send messages it takes for a teammate's, and steer it. "
                "Give --team-key FILE (the same file on every robot of the team; make one "
                f"with: {MAKE_KEY}), or --insecure to run without one"
            )
        if not args.insecure:
            log.warning("no team key: messages are not authenticated (--team-key FILE)")
        return None
    try:
        return TeamKey.from_file(args.team_key)
    except TeamKeyError as exc:
        raise ConfigError(f"--team-key {exc}") from None


def _bus_config(args: argparse.Namespace, negotiation: NegotiationConfig) -> BusConfig:
    """The bus options; who the robot negotiates with, and how many, is the
    controller's choice (``negotiation``)."""
    fields = ("comm_range_m", "stale_after_s", "beacon_period_s")
    data: dict[str, Any] = {f: getattr(args, f) for f in fields}
    data["selection"] = negotiation.neighbour_selection
    data["max_neighbours"] = negotiation.max_neighbours
    # A teammate publishes `rounds` messages a control period on its state key: a
    # lock-step world on a fast machine ticks a few hundred times a second.
    data["rate_limit_hz"] = BusConfig().rate_limit_hz * negotiation.rounds
    flags = {f: "--" + f.replace("_", "-") for f in (*fields, "max_neighbours")}
    return validate_model(BusConfig, data, "the bus options", flags)


def run(args: argparse.Namespace) -> int:
    from coopnav.hal.base import EndOfRun, HalError

    try:
        TypeAdapter(TeamName).validate_python(args.team)
    except ValidationError:
        raise ConfigError(f"--team {args.team!r}: use 1-64 letters, digits, '_' or '-'") from None
    if not 0 <= args.robot <= MAX_ROBOT_ID:
        raise ConfigError(f"--robot must be >= 0 and <= {MAX_ROBOT_ID}, got {args.robot}")
    if not 0.0 <= args.round_wait_ms <= 1000.0:
        raise ConfigError(f"--round-wait-ms must be 0-1000, got {args.round_wait_ms:g}")
    cfg = load_config(args.config)
    if args.neighbour_selection is not None:
        cfg = cfg.with_negotiation(neighbour_selection=args.neighbour_selection)
    if args.max_neighbours is not None:
        cfg = cfg.with_negotiation(max_neighbours=args.max_neighbours)
    bus_cfg = _bus_config(args, cfg.negotiation)
    key = _team_key(args)
    hal_cfg = _backend_config(args)
    live = _live(args)

    from coopnav.transport.handshake import new_incarnation

    incarnation = new_incarnation()
    shell = RobotShell(
        args.robot,
        log,
        (ZenohConfigError, ConfigError),
        lambda exc: (
            str(exc.cause)
            if isinstance(exc, AgentFault) and isinstance(exc.cause, EndOfRun)
            else None
        ),
        expected=(HalError, AgentFault),
    )
    shell.status.update({"robot": args.robot, "team": args.team, "incarnation": incarnation})
    return shell.run(lambda: _serve(args, cfg, bus_cfg, key, hal_cfg, incarnation, shell, live))


def _serve(
    args: argparse.Namespace,
    cfg: Any,
    bus_cfg: BusConfig,
    key: TeamKey | None,
    hal_cfg: Any,
    incarnation: int,
    shell: RobotShell,
    live: LiveAddress | None = None,
) -> None:
    """Open the session, the robot and the bus, and run the agent until stopped; each
    thing opened is released by the shell, which reports its counters."""
    from coopnav.hal.registry import RobotContext, open_robot
    from coopnav.transport.zenoh_bus import ZenohBus

    seen, loop = _Seen(), LoopStats()
    opened: dict[str, Any] = {}

    def close() -> None:
        agent, robot, bus = opened.get("agent"), opened.get("robot"), opened.get("bus")
        if agent is not None:
            agent.close()  # safe stop, release the HAL, undeclare the bus
        else:
            if robot is not None:
                robot.hal.close()
            if bus is not None:
                bus.close()
        if robot is not None:
            robot.close()
            shell.status.update(robot.counters())
        if bus is not None:
            shell.status["bus"] = bus.stats.as_dict()
        shell.status["loop"] = loop.as_dict()
        if agent is not None and agent.rounds:
            shell.status["relay_rounds"] = dict(agent.rounds)
        shell.status["heard_from"] = sorted(seen.heard_from)
        shell.status["teammates_heard"] = seen.teammates
        shell.status["subscribed"] = None if seen.subscribed is None else sorted(seen.subscribed)

    shell.on_close(close)
    session = session_from_options(args)
    shell.on_exit(lambda: close_session(session, log))
    ctx = RobotContext(args.team, args.robot, incarnation, key, session)
    robot = opened["robot"] = open_robot(hal_cfg, ctx)
    if cfg.team_size is None and robot.team_size is not None:
        cfg = cfg.model_copy(update={"team_size": robot.team_size})
    bus = opened["bus"] = ZenohBus(session, args.team, args.robot, incarnation, bus_cfg, key)
    try:
        ctrl = RobotController(
            args.robot, robot.mounting, cfg, initial_heading_rad=robot.initial_heading_rad
        )
    except ValueError as exc:  # the configuration does not fit this robot
        raise ConfigError(f"--config: {exc}") from None
    agent = opened["agent"] = Agent(
        args.robot,
        args.team,
        robot.hal,
        bus,
        ctrl,
        incarnation=incarnation,
        round_wait_s=args.round_wait_ms / 1000.0,
    )
    try:
        agent.start()
    except SensorReachError as exc:  # the configuration does not fit this robot
        raise ConfigError(f"--config: {exc}") from None
    view = None
    if live is not None:
        from coopnav.agent.live import AgentView

        try:
            view = AgentView(args.robot, args.team, live)
        except LiveError as exc:
            raise ConfigError(str(exc)) from None
        shell.on_exit(view.close)
        shell.status["live"] = view.live.url
        print(view.live.announce(), file=sys.stderr, flush=True)
    log.info("robot %d of team %r running (incarnation %d)", args.robot, args.team, incarnation)
    _loop(agent, robot, seen, loop, view)


@dataclass
class _Seen:
    """What the run's status reports of the neighbours."""

    heard_from: set[int] = field(default_factory=set)  # every neighbour used
    teammates: int = 0  # the most teammates heard at once (in range or not)
    # Every robot received at full rate (None: the bus receives everyone's messages).
    subscribed: set[int] | None = None

    def add(self, agent: Agent, rec: Any) -> None:
        self.heard_from.update(m.robot_id for m in rec.heard)
        self.teammates = max(self.teammates, agent.bus.teammates_heard() or 0)
        now = agent.bus.subscribed()
        if now is not None:
            self.subscribed = (self.subscribed or set()) | set(now)


class LoopStats:
    """The control loop's period (tick start to tick start), in a fixed histogram of
    0.1 ms bins up to 1 s: bounded memory however long the robot runs."""

    BIN_MS = 0.1
    BINS = 10_000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)
        self.max_ms = 0.0
        self.ticks = 0
        self._last: float | None = None

    def tick(self, now: float) -> None:
        self.ticks += 1
        if self._last is not None:
            ms = (now - self._last) * 1e3
            self.counts[min(int(ms / self.BIN_MS), self.BINS)] += 1
            self.max_ms = max(self.max_ms, ms)
        self._last = now

    def _quantile(self, q: float) -> float | None:
        n = int(self.counts.sum())
        if n == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), q * n))
        return round((k + 1) * self.BIN_MS, 1)  # the bin's upper edge

    def as_dict(self) -> dict[str, Any]:
        return {
            "ticks": self.ticks,
            "period_p50_ms": self._quantile(0.5),
            "period_p99_ms": self._quantile(0.99),
            "period_max_ms": round(self.max_ms, 1),
        }


def _loop(agent: Agent, robot: Any, seen: _Seen, stats: LoopStats, view: Any = None) -> None:
    """Tick until stopped. A paced backend's read waits for the next period (the world's
    next frame); otherwise the agent ticks at the backend's period on the wall clock,
    on a fixed grid of periods."""
    after = robot.after_tick
    pacer = None if robot.paced else Pacer(robot.period_s)  # coopnav.pacing: the catch-up rule
    while True:
        stats.tick(time.monotonic())
        rec = agent.tick()
        seen.add(agent, rec)
        if view is not None:
            view.tick(rec)
        if after is not None:
            after(rec, agent.bus.stats.as_dict())
        if pacer is not None:
            pacer.wait()


def main(argv: list[str] | None = None) -> int:
    return robot_main(build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
