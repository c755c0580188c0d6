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
import logging
import sys
import time
from pathlib import Path
from typing import Any

from coopnav.core.model import ConfigError, validate_model
from coopnav.process import RobotShell, robot_main
from coopnav.transport.zenoh_session import add_zenoh_options

log = logging.getLogger("firmware_bridge")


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
    from coopnav.hal.registry import load_backend_config
    from coopnav.transport.auth import TeamKey
    from firmware_bridge.bridge import BridgeConfig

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
    shell = RobotShell(
        args.robot,
        log,
        (ConfigError,),
        lambda exc: str(exc) if isinstance(exc, EndOfRun) else None,
        expected=(HalError,),
    )
    shell.status.update({"robot": args.robot, "team": args.team, "device": args.device})
    return shell.run(lambda: _serve(args, cfg, hal_cfg, key, shell))


def _serve(args: argparse.Namespace, cfg: Any, hal_cfg: Any, key: Any, shell: RobotShell) -> str:
    """Open the robot and serve it until stopped; returns why it stopped. Each thing
    opened is released by the shell, which reports the bridge's counters."""
    from coopnav.hal.mavlink import contract as c
    from coopnav.hal.registry import RobotContext, open_robot

    session = None
    if args.hal == "sim":
        from coopnav.transport.zenoh_session import close_session, session_from_options

        session = session_from_options(args)
        shell.on_exit(lambda: close_session(session, log))
    robot = open_robot(hal_cfg, RobotContext(args.team, args.robot, time.time_ns(), key, session))

    def close_robot() -> None:
        robot.hal.close()
        robot.close()

    shell.on_close(close_robot)
    bridge = _bridge(args, robot, cfg)

    def close_bridge() -> None:
        bridge.close()
        shell.status.update(bridge.status())

    shell.on_close(close_bridge)  # closed before the robot
    log.info("robot %d: serving %s on %s", args.robot, args.hal, c.describe(args.device))
    return bridge.run()


def _bridge(args: argparse.Namespace, robot: Any, cfg: Any) -> Any:  # -> Bridge
    """The firmware the options ask for, serving ``robot``."""
    from firmware_bridge.bridge import Bridge

    try:
        if args.profile != "ardupilot":
            return Bridge(robot, args.robot, cfg)
        from firmware_bridge.ardupilot.host import LuaMissingError
        from firmware_bridge.ardupilot.rover import ArduPilotRover

        try:
            return ArduPilotRover(
                robot, args.robot, cfg, script=not args.no_script, new_names=args.new_param_names
            )
        except LuaMissingError as exc:
            raise ConfigError(str(exc)) from None
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    return robot_main(build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
