"""``firmware-bridge``: serve one robot's HAL over MAVLink, as its firmware would.

    firmware-bridge --hal {sim,fake} --team T --robot ID --device CONN [--baud B]
                    [--profile contract|ardupilot [--no-script] [--new-param-names]]
                    [--signing-key FILE] [--tlog FILE] [--param NAME=VALUE ...]
                    [--hal-config FILE] [--zenoh-config FILE] [--team-key FILE]

``--hal sim`` attaches to robot ID of a running ``coopnav-sim world --team T``
(run it with ``--realtime``: firmware runs on the wall clock) as an agent would;
``--hal fake`` serves the kinematic test double. The agent's end is
``coopnav-agent --hal mavlink --device ...``; the contract is docs/mavlink.md.

``--profile ardupilot`` is a robot that behaves as stock ArduPilot Rover with the
shipped coopnav.lua and coopnav.param (``firmware_bridge.ardupilot.rover``, each
behaviour after the ArduPilot source file it follows; docs/ardupilot.md);
``--no-script`` is the same Rover without the script, ``--new-param-names`` one of a
release that renamed SYSID_MYGCS to MAV_GCS_SYSID.

Exit status: 0 after SIGINT/SIGTERM or when the world ends the run; 1 when the
HAL or the link failed; 2 for bad options or files. The last stdout line is a
JSON object: why it stopped, its events (commands, deadman stops, failsafes)
and the link's counters and utilisation.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

from coopnav.core.config import ConfigError, validate_model
from coopnav.transport.zenoh_session import add_zenoh_options

log = logging.getLogger("firmware_bridge")


class Shutdown(BaseException):
    """SIGINT or SIGTERM arrived."""


def _on_signal(signum: int, _frame: FrameType | None) -> None:
    raise Shutdown(signal.Signals(signum).name)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="firmware-bridge", description=__doc__.split("\n\n")[0])
    from coopnav.hal.registry import backends

    names = [b.name for b in backends() if b.name != "mavlink"]  # a robot's own HALs
    ap.add_argument("--hal", choices=names, required=True, help="the robot's HAL")
    ap.add_argument(
        "--profile",
        choices=["contract", "ardupilot"],
        default="contract",
        help="the firmware it behaves as: coopnav's contract (default) or stock ArduPilot "
        "Rover with the coopnav script",
    )
    ap.add_argument(
        "--no-script", action="store_true", help="--profile ardupilot without coopnav.lua"
    )
    ap.add_argument(
        "--new-param-names",
        action="store_true",
        help="--profile ardupilot: MAV_GCS_SYSID instead of SYSID_MYGCS",
    )
    ap.add_argument("--hal-config", type=Path, help="the HAL backend's configuration file")
    ap.add_argument("--team", required=True, help="team name")
    ap.add_argument("--robot", type=int, required=True, help="robot number in the team")
    ap.add_argument("--device", required=True, help="serial port, udpin:, udpout: or tcp:")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate (default 57600)")
    ap.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file (64 hex digits)")
    ap.add_argument("--sysid", type=int, help="the robot's system id (default robot + 1)")
    ap.add_argument("--tlog", type=Path, help="record every packet in and out, and each command")
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial parameter value (DEADMAN_S=0.3, CTRL_SYSID=255, SR_ATT_HZ=20, ...)",
    )
    add_zenoh_options(ap)
    ap.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return ap


def _params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            if not sep:
                raise ValueError
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {item!r}: use NAME=NUMBER") from None
    return out


def run(args: argparse.Namespace) -> int:
    from coopnav.hal.base import EndOfRun, HalError
    from coopnav.hal.mavlink import contract as c
    from coopnav.hal.registry import RobotContext, load_backend_config, open_robot
    from coopnav.transport.auth import TeamKey
    from firmware_bridge.bridge import Bridge, BridgeConfig

    cfg = validate_model(
        BridgeConfig,
        {
            "device": args.device,
            "baud": args.baud,
            "signing_key": args.signing_key,
            "sysid": args.sysid,
            "tlog": args.tlog,
            "params": _params(args.param),
        },
        "the bridge's options",
        {"device": "--device", "baud": "--baud", "sysid": "--sysid"},
    )
    if args.signing_key is not None:
        try:
            c.read_signing_key(args.signing_key)
        except c.SigningKeyError as exc:
            raise ConfigError(str(exc)) from None
    hal_cfg = load_backend_config(args.hal, args.hal_config, for_process=True)
    key = TeamKey.from_file(args.team_key) if args.team_key else None
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    status: dict[str, Any] = {"robot": args.robot, "team": args.team, "device": args.device}
    code = 0
    session = robot = bridge = None
    try:
        if args.hal == "sim":
            from coopnav.transport.zenoh_session import session_from_options

            session = session_from_options(args)
        ctx = RobotContext(args.team, args.robot, time.time_ns(), key, session)
        robot = open_robot(hal_cfg, ctx)
        try:
            if args.profile == "ardupilot":
                from firmware_bridge.ardupilot.host import LuaMissingError
                from firmware_bridge.ardupilot.rover import ArduPilotRover

                try:
                    bridge = ArduPilotRover(
                        robot,
                        args.robot,
                        cfg,
                        script=not args.no_script,
                        new_names=args.new_param_names,
                    )
                except LuaMissingError as exc:
                    raise ConfigError(str(exc)) from None
            else:
                bridge = Bridge(robot, args.robot, cfg)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        log.info("robot %d: serving %s on %s", args.robot, args.hal, c.describe(args.device))
        status["stopped"] = bridge.run()
    except Shutdown as exc:
        status["stopped"] = f"signal {exc}"
    except EndOfRun as exc:
        status["stopped"] = str(exc)
    except ConfigError:
        raise
    except Exception as exc:  # a lost world or link, or a bug: stop the robot, say why
        if not isinstance(exc, HalError):
            log.exception("bridge failed")
        print(f"error: robot {args.robot}: {exc}; robot stopped", file=sys.stderr)
        status["stopped"] = str(exc)
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if bridge is not None:
            bridge.close()
            status |= bridge.status()
        if robot is not None:
            robot.hal.close()
            robot.close()
        print(json.dumps(status), flush=True)  # before the session's close, which may wait
        if session is not None:
            from coopnav.transport.zenoh_session import close_session

            close_session(session, log)
    return code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(levelname)s %(name)s: %(message)s")
    from coopnav.transport.auth import TeamKeyError
    from coopnav.transport.zenoh_session import ZenohConfigError

    try:
        return run(args)
    except (ConfigError, TeamKeyError, ZenohConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
