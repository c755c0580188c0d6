"""``coopnav-sim world`` and ``hil``: a team's world served to agent processes over
Zenoh, and hardware in the loop (the world, and per robot a firmware bridge and an
agent, each its own process)."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from coopnav.transport.zenoh_session import add_zenoh_options
from sim_harness.cli.options import (
    json_option,
    print_result,
    team_options,
    team_spec,
    with_progress,
)
from sim_harness.errors import UserError


def add_commands(sub: Any) -> None:
    world = sub.add_parser(
        "world",
        help="serve one team's world to agent processes (coopnav-agent --hal sim)",
        parents=[team_options(robots=None)],
    )
    world.add_argument("--team", required=True, help="the agents' team name")
    mode = world.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        action="store_true",
        help="step when every live agent has answered (default)",
    )
    mode.add_argument("--realtime", action="store_true", help="step on the wall clock")
    world.add_argument(
        "--rate", type=float, default=1.0, help="real-time mode: simulated seconds per second"
    )
    world.add_argument(
        "--deadline-ms",
        type=float,
        default=500.0,
        help="lock-step: an agent that has not answered a tick this long after its frame "
        "is late (counted in the result's late_ticks)",
    )
    world.add_argument(
        "--late",
        choices=["wait", "last"],
        default="wait",
        help="lock-step: for a late agent the world waits (default: simulated time does not "
        "pass, a loaded machine runs the same run) or steps with its last command",
    )
    world.add_argument(
        "--gone-after-s",
        type=float,
        default=2.0,
        help="an agent silent this long is gone: its robot is a failed robot until it "
        "answers again (the result's failed counts those that did not come back)",
    )
    world.add_argument(
        "--join-timeout-s", type=float, default=30.0, help="wait this long for agents at start"
    )
    add_zenoh_options(world)
    world.add_argument(
        "--insecure",
        action="store_true",
        help="serve without a team key (default: --team-key's, or a key made for this run, "
        "its file named in the first line of output)",
    )
    json_option(world)
    world.set_defaults(func=cmd_world)
    _add_hil(sub)
    _add_flood(sub)


def _add_flood(sub: Any) -> None:
    flood = sub.add_parser(
        "flood",
        help="a flooding peer without the team key: what a team must ignore, at a set rate "
        "(docs/reliability.md)",
    )
    flood.add_argument("--team", required=True, help="the team to flood")
    flood.add_argument("--rate", type=float, default=15000.0, help="payloads a second")
    flood.add_argument("--kind", choices=["malformed", "well-formed"], default="malformed")
    flood.add_argument("--seconds", type=float, default=20.0, help="how long (or until SIGTERM)")
    flood.add_argument("--robots", type=int, default=3, help="robots 0..N-1 get their keys flooded")
    add_zenoh_options(flood)
    flood.set_defaults(func=cmd_flood)


def _add_hil(sub: Any) -> None:
    hil = sub.add_parser(
        "hil",
        help="hardware-in-the-loop: the world, and per robot firmware-bridge --hal sim and "
        "coopnav-agent --hal mavlink, as separate processes",
        parents=[team_options()],
    )
    hil.add_argument("--team", default="hil", help="the team's name on Zenoh")
    hil.add_argument("--config", type=Path, help="the agents' controller configuration")
    hil.add_argument(
        "--serial",
        action="store_true",
        help="MAVLink over pseudo-terminal serial lines at --baud (default: UDP on loopback)",
    )
    hil.add_argument("--baud", type=int, default=57600, help="the serial lines' baud rate")
    hil.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file for every link")
    hil.add_argument(
        "--profile",
        choices=["contract", "ardupilot"],
        default="contract",
        help="the robots' firmware: coopnav's contract (default), or stock ArduPilot Rover "
        "with the coopnav script (the agents take their ArduPilot path)",
    )
    hil.add_argument(
        "--join-timeout-s", type=float, default=60.0, help="wait this long for the stack to start"
    )
    hil.add_argument(
        "--agent-gap-s",
        type=float,
        default=0.0,
        help="start each agent this long after the one before (robots that boot apart)",
    )
    hil.add_argument(
        "--insecure",
        action="store_true",
        help="run the team without a team key (default: one made for the run, handed to the "
        "world, every bridge and every agent)",
    )
    json_option(hil)
    hil.set_defaults(func=cmd_hil)


def cmd_world(args: argparse.Namespace) -> int:
    with contextlib.ExitStack() as stack:
        key = _world_key(args, stack)  # first: agents started by hand wait for its name
        return _serve_world(args, team_spec(args), key)


def _world_key(args: argparse.Namespace, stack: contextlib.ExitStack) -> Any:  # TeamKey | None
    """The run's team key: ``--team-key``'s, none with ``--insecure``, else a new one in
    ``--out``/team.key (or a temporary folder removed at the end). Its file is named on
    stderr before anything else, for agents started by hand."""
    from coopnav.transport.auth import TeamKey, TeamKeyError

    if args.team_key is not None and args.insecure:
        raise UserError("give --team-key or --insecure, not both")
    if args.insecure:
        print(
            f"world: team {args.team}: no team key (--insecure): anyone on the Zenoh network "
            "can send this world commands and its agents messages they take for a teammate's",
            file=sys.stderr,
            flush=True,
        )
        return None
    try:
        if args.team_key is not None:
            path, key = args.team_key, TeamKey.from_file(args.team_key)
        else:
            if args.out is not None:
                args.out.mkdir(parents=True, exist_ok=True)
                folder = args.out
            else:
                folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="coopnav-")))
            path = folder / "team.key"
            key = TeamKey.make_file(path)
    except (TeamKeyError, OSError) as exc:
        raise UserError(f"--team-key {exc}" if args.team_key else str(exc)) from None
    print(
        f"world: team {args.team}: team key {path} (start each agent with --team-key {path})",
        file=sys.stderr,
        flush=True,
    )
    return key


def _serve_world(args: argparse.Namespace, spec: Any, key: Any) -> int:
    from coopnav.transport.zenoh_session import (
        ZenohConfigError,
        close_session,
        session_from_options,
    )
    from sim_harness.serve.world_server import WorldServer

    try:
        session = session_from_options(args)
    except ZenohConfigError as exc:
        raise UserError(str(exc)) from None
    try:
        server = WorldServer(
            spec,
            args.team,
            session,
            mode="realtime" if args.realtime else "lockstep",
            key=key,
            deadline_s=args.deadline_ms / 1000.0,
            join_timeout_s=args.join_timeout_s,
            rate=args.rate,
            late=args.late,
            gone_after_s=args.gone_after_s,
        )
    except ValueError as exc:
        close_session(session, logging.getLogger("coopnav.world"))
        raise UserError(str(exc)) from None
    try:
        distance = spec.arena.distance_to_goal(args.goal)
        result = with_progress(not args.json, distance, lambda p: server.run(args.out, p))
        code = print_result(args, result)  # before the session's close, which may wait
    finally:
        close_session(session, logging.getLogger("coopnav.world"))
    return code


def cmd_flood(args: argparse.Namespace) -> int:
    import threading

    from coopnav.transport.zenoh_session import (
        ZenohConfigError,
        close_session,
        session_from_options,
    )
    from sim_harness.serve.flood import FloodSpec, flood

    try:
        spec = FloodSpec(args.team, args.rate, args.kind, args.seconds, args.robots)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    try:
        session = session_from_options(args)
    except ZenohConfigError as exc:
        raise UserError(str(exc)) from None
    stop, finished = threading.Event(), threading.Event()
    done: dict[str, Any] = {}

    def work() -> None:
        try:
            done.update(flood(session, spec, stop))
        finally:
            finished.set()

    threading.Thread(target=work, daemon=True).start()
    interrupted = False
    try:
        finished.wait()
    except KeyboardInterrupt:
        interrupted = True
        stop.set()
        finished.wait(5.0)
    print(json.dumps({**done, "interrupted": interrupted}), flush=True)
    close_session(session, logging.getLogger("coopnav.flood"))
    return 0


def _hil_spec(args: argparse.Namespace, robots: int) -> Any:  # -> HilSpec
    """The processes of a hardware-in-the-loop run, every option checked first."""
    from sim_harness.serve.hil import HilSpec

    if not 0.0 <= args.agent_gap_s <= 30.0:
        raise UserError(f"--agent-gap-s must be between 0 and 30, got {args.agent_gap_s}")
    if args.signing_key is not None:
        from coopnav.hal.mavlink.contract import SigningKeyError, read_signing_key

        try:
            read_signing_key(args.signing_key)
        except SigningKeyError as exc:
            raise UserError(str(exc)) from None
    if args.config is not None and not args.config.is_file():
        raise UserError(f"--config {args.config}: no such file")
    world_args = ["--goal", str(args.goal), "--fail", str(args.fail), "--seed", str(args.seed)]
    if args.arena is not None:
        world_args += ["--arena", str(args.arena)]
    elif args.arena_seed is not None:
        world_args += ["--arena-seed", str(args.arena_seed)]
    elif args.trap is not None:
        world_args += ["--trap", args.trap]
    if args.max_time_s is not None:
        world_args += ["--max-time-s", str(args.max_time_s)]
    if args.live is not None:  # the world process owns the physics: it serves the view
        world_args += ["--live", args.live, "--live-wait", str(args.live_wait)]
    return HilSpec(
        team=args.team,
        robots=robots,
        world_args=world_args,
        agent_args=["--config", str(args.config)] if args.config is not None else [],
        serial=args.serial,
        baud=args.baud,
        signing_key=args.signing_key,
        out=args.out,
        join_timeout_s=args.join_timeout_s,
        agent_gap_s=args.agent_gap_s,
        profile=args.profile,
        insecure=args.insecure,
    )


def cmd_hil(args: argparse.Namespace) -> int:
    from sim_harness.serve.hil import run_hil

    spec = team_spec(args)  # the team run's options are checked before anything starts
    hil = _hil_spec(args, spec.robots)
    if spec.live is not None:
        print(
            f"live view: ws://{spec.live} from the world process (its stderr in the run's "
            "folder says where it serves)",
            file=sys.stderr,
            flush=True,
        )
    show = not args.json and sys.stderr.isatty()
    t0 = time.monotonic()

    def tick(h: Any) -> None:
        if show:
            up, n = h.running(), spec.robots
            b = sum(up.get(f"bridge{k}", False) for k in range(n))
            a = sum(up.get(f"agent{k}", False) for k in range(n))
            print(
                f"\rhil: {time.monotonic() - t0:5.0f} s; bridges {b}/{n}, agents {a}/{n} running",
                end="",
                file=sys.stderr,
                flush=True,
            )

    result = run_hil(hil, tick)
    if show:
        print(file=sys.stderr)
    return _hil_report(args, result)


def _hil_report(args: argparse.Namespace, result: dict[str, Any]) -> int:
    h = result["hil"]
    if h.get("interrupted"):
        print(f"hil: interrupted; every process stopped: {h['exit_status']}", file=sys.stderr)
        if args.json:
            print(json.dumps(result))
        return 130
    if "reached" not in result:
        print(f"error: the world server gave no result: {h}", file=sys.stderr)
        if args.json:
            print(json.dumps(result))
        return 1
    code = print_result(args, result)
    if not args.json:
        print(f"processes: {h['exit_status']}")
        for k, link in h["links"].items():
            b, a = link["bridge"], link["agent"]
            print(
                f"robot {k}: bridge sent {b.get('packets_sent', 0)} packets "
                f"(max link use {100 * b.get('max_tx_utilisation', 0):.0f}% of {args.baud} baud), "
                f"commands {(b.get('events') or {}).get('commands', 0)}, dropped "
                f"{b.get('dropped', {})}; agent frames {a.get('frames', 0)}, dropped "
                f"{a.get('dropped', {})}"
            )
    return code if all(v == 0 for v in h["exit_status"].values()) else 1
