"""``coopnav-agent``: one robot's agent, as its own process.

    coopnav-agent --hal {sim,fake} --team T --robot ID [--config FILE]
                  [--zenoh-config FILE] [--connect EP ...] [--listen EP ...]
                  [--team-key FILE] [--log-level L]

The same runtime (``coopnav.agent.Agent``) the batch harness drives, with the
Zenoh neighbour bus. ``--hal sim`` reaches the robot through the world server
of team T (``coopnav-sim world``); ``--hal fake`` drives the in-package test
double at wall-clock pace (for trying the bus without a world).

Exit status: 0 after SIGINT/SIGTERM (the robot is stopped, Zenoh resources are
undeclared and the session closed) or when the world server ends the run;
1 when the robot was stopped because its world server, HAL or controller
failed; 2 for bad options or files. The last stdout line is a JSON object
with the robot, why it stopped, and its bus counters.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from coopnav.agent.runtime import Agent, AgentFault
from coopnav.core import RobotController
from coopnav.core.config import ConfigError, load_config
from coopnav.core.types import Mounting
from coopnav.hal.base import RobotHAL
from coopnav.transport.auth import TeamKey, TeamKeyError
from coopnav.transport.bus import BusConfig
from coopnav.transport.messages import TeamName
from coopnav.transport.zenoh_session import ZenohConfigError

log = logging.getLogger("coopnav.agent")


class Shutdown(BaseException):
    """SIGINT or SIGTERM arrived.

    A BaseException, like KeyboardInterrupt: the signal can land anywhere in a
    tick, and the runtime's "controller failed" handling (``except Exception``)
    must not take it for a fault."""


def _on_signal(signum: int, _frame: FrameType | None) -> None:
    raise Shutdown(signal.Signals(signum).name)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="coopnav-agent", description=__doc__.split("\n\n")[0])
    ap.add_argument("--hal", choices=["sim", "fake"], required=True, help="robot backend")
    ap.add_argument("--team", required=True, help="team name (letters, digits, _ and -)")
    ap.add_argument("--robot", type=int, required=True, help="robot number in the team, 0..N-1")
    ap.add_argument("--config", type=Path, help="controller configuration (TOML or JSON)")
    ap.add_argument("--zenoh-config", type=Path, help="Zenoh configuration file, used unchanged")
    ap.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect to")
    ap.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on")
    ap.add_argument("--team-key", type=Path, help="file with the team's shared secret")
    ap.add_argument("--comm-range-m", type=float, default=BusConfig().comm_range_m)
    ap.add_argument("--max-neighbours", type=int, default=BusConfig().max_neighbours)
    ap.add_argument("--stale-after-s", type=float, default=BusConfig().stale_after_s)
    ap.add_argument(
        "--beacon-period-s",
        type=float,
        default=BusConfig().beacon_period_s,
        help="how often the robot's message also goes to the whole team (0: every message "
        "to everyone, no beacons)",
    )
    ap.add_argument(
        "--neighbour-selection", choices=["nearest", "ring"], default=BusConfig().selection
    )
    ap.add_argument(
        "--connect-timeout-s",
        type=float,
        default=30.0,
        help="how long to wait for the world server's first frame (--hal sim)",
    )
    ap.add_argument(
        "--frame-timeout-s",
        type=float,
        default=5.0,
        help="a world server silent this long is lost (--hal sim)",
    )
    ap.add_argument("--fake-config", type=Path, help="FakeHALConfig JSON (--hal fake)")
    ap.add_argument(
        "--mounting",
        default="0,0,0.5",
        help="x_m,y_m,half_length_m[,yaw_deg[,half_width_m]] on the payload (--hal fake; "
        "with --hal sim the world server says); half_width_m is the payload's, needed by "
        "sensing.footprint_clearance",
    )
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return ap


def _mounting(text: str) -> Mounting:
    try:
        v = [float(x) for x in text.split(",")]
        if len(v) not in (3, 4, 5):
            raise ValueError("need 3, 4 or 5 numbers")
        yaw = math.radians(v[3]) if len(v) >= 4 else 0.0
        return Mounting(v[0], v[1], v[2], yaw, v[4] if len(v) == 5 else None)
    except ValueError as exc:
        raise ConfigError(f"--mounting {text!r}: {exc}") from None


def _fake_hal(path: Path | None) -> RobotHAL:
    from pydantic import ValidationError

    from coopnav.hal.fake import FakeHAL, FakeHALConfig

    # A robot in its own process keeps the wall clock, like a deployed robot's.
    if path is None:
        return FakeHAL(FakeHALConfig(clock="wall"))
    try:
        data = json.loads(path.read_text())
        if isinstance(data, dict):
            data.setdefault("clock", "wall")
        return FakeHAL(FakeHALConfig.model_validate(data))
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: {exc.strerror}") from None
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = ".".join(str(x) for x in e["loc"])
        raise ConfigError(f"{path}: field {loc!r}: {e['msg']}") from None


def run(args: argparse.Namespace) -> int:
    from pydantic import TypeAdapter, ValidationError

    try:
        TypeAdapter(TeamName).validate_python(args.team)
    except ValidationError:
        raise ConfigError(f"--team {args.team!r}: use 1-64 letters, digits, '_' or '-'") from None
    if args.robot < 0:
        raise ConfigError(f"--robot must be >= 0, got {args.robot}")
    cfg = load_config(args.config)
    try:
        bus_cfg = BusConfig(
            comm_range_m=args.comm_range_m,
            max_neighbours=args.max_neighbours,
            stale_after_s=args.stale_after_s,
            beacon_period_s=args.beacon_period_s,
            selection=args.neighbour_selection,
        )
    except ValidationError as exc:
        e = exc.errors()[0]
        if not e["loc"]:  # a rule across options
            raise ConfigError(str(e["msg"]).removeprefix("Value error, ")) from None
        raise ConfigError(f"--{str(e['loc'][0]).replace('_', '-')}: {e['msg']}") from None
    key = TeamKey.from_file(args.team_key) if args.team_key else None
    mounting = _mounting(args.mounting)
    fake = _fake_hal(args.fake_config) if args.hal == "fake" else None

    from coopnav.transport.zenoh_bus import ZenohBus
    from coopnav.transport.zenoh_session import open_session

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    incarnation = time.time_ns()
    status: dict[str, Any] = {"robot": args.robot, "team": args.team, "incarnation": incarnation}
    code = 0
    seen = _Seen()
    session = link = bus = agent = None
    try:
        session = open_session(args.zenoh_config, args.listen, args.connect)
        if args.hal == "sim":
            from coopnav.agent.world_link import WorldLink
            from coopnav.hal.sim import SimHAL, SimHALConfig

            link = WorldLink(session, args.team, args.robot, incarnation, key, args.frame_timeout_s)
            first = link.wait_ready(args.connect_timeout_s)
            assert link.mounting is not None
            mounting = link.mounting
            hal: RobotHAL = SimHAL(SimHALConfig(robot_id=args.robot), link)
            heading = first.yaw_rad - mounting.yaw_rad
            if cfg.team_size is None and link.team_size is not None:
                cfg = cfg.model_copy(update={"team_size": link.team_size})
        else:
            assert fake is not None
            hal = fake
            heading = math.radians(fake.cfg.start_yaw_deg) - mounting.yaw_rad
        bus = ZenohBus(session, args.team, args.robot, incarnation, bus_cfg, key)
        try:
            ctrl = RobotController(args.robot, mounting, cfg, initial_heading_rad=heading)
        except ValueError as exc:  # the configuration does not fit this robot
            raise ConfigError(f"--config: {exc}") from None
        agent = Agent(args.robot, args.team, hal, bus, ctrl, incarnation=incarnation)
        agent.start()
        log.info("robot %d of team %r running (incarnation %d)", args.robot, args.team, incarnation)
        _loop(agent, link, fake, seen)
    except Shutdown as exc:
        status["stopped"] = f"signal {exc}"
    except AgentFault as exc:
        from coopnav.hal.base import EndOfRun

        if isinstance(exc.cause, EndOfRun):
            status["stopped"] = str(exc.cause)
        else:
            print(f"error: {exc}", file=sys.stderr)
            status["stopped"] = str(exc)
            code = 1
    except (ZenohConfigError, ConfigError):
        raise  # a user error: exit status 2
    except Exception as exc:  # a lost link before the agent ran, or a bug: stop, say why
        from coopnav.hal.base import HalError

        if not isinstance(exc, HalError):
            log.exception("agent failed")
        print(f"error: robot {args.robot}: {exc}; robot stopped safely", file=sys.stderr)
        status["stopped"] = str(exc)
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if agent is not None:
            agent.close()  # safe stop, release the HAL, undeclare the bus
        elif bus is not None:
            bus.close()
        if link is not None:
            link.close()
            status["link_dropped"] = dict(link.dropped)
        if bus is not None:
            status["bus"] = bus.stats.as_dict()
        status["heard_from"] = sorted(seen.heard_from)
        status["teammates_heard"] = seen.teammates
        status["subscribed"] = None if seen.subscribed is None else sorted(seen.subscribed)
        if session is not None:
            session.close()
    print(json.dumps(status), flush=True)
    return code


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


def _loop(agent: Agent, link: Any, fake: Any, seen: _Seen) -> None:
    """Tick until stopped. With a world link each tick waits for the world's next frame;
    the fake robot is ticked at wall-clock pace."""
    if link is not None:
        from coopnav.agent.report import tick_report

        while True:
            rec = agent.tick()
            seen.add(agent, rec)
            link.report(tick_report(rec), agent.bus.stats.as_dict())
    period = fake.cfg.period_s
    next_t = time.monotonic()
    while True:
        rec = agent.tick()
        seen.add(agent, rec)
        next_t += period
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            next_t = time.monotonic()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    try:
        return run(args)
    except (ConfigError, TeamKeyError, ZenohConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
