"""The HAL backends, by name: what an agent (or the firmware bridge) can drive.

Each backend registers a ``Backend``: its ``RobotHAL`` class, its validated
configuration model (a TOML or JSON file, ``--hal-config``, reported like the
controller's configuration), the command-line options that override single
fields of it, and how a process opens it for one robot (``open_robot``).
Everything is named as ``"module:attribute"`` and imported only when that
backend is used, so a robot that runs one backend never imports another's
libraries.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import BaseModel

from coopnav.config_files import read_structured_file
from coopnav.core.model import ConfigError, validate_model
from coopnav.core.types import Mounting
from coopnav.hal.base import HalError, RobotHAL


@dataclass(frozen=True)
class Option:
    """A command-line option that sets one field of a backend's configuration."""

    flag: str  # "--frame-timeout-s"
    field: str  # "frame_timeout_s"
    type: Callable[[str], Any] = str
    help: str = ""


@dataclass(frozen=True)
class Backend:
    name: str
    summary: str
    hal: str  # "module:Class" of the RobotHAL
    config: str  # "module:Model" of its configuration
    opener: str  # "module:function(config, RobotContext) -> OpenRobot"
    options: tuple[Option, ...] = ()
    # Fields a robot process sets unless its file does (e.g. the fake's wall clock).
    process_defaults: Mapping[str, Any] = field(default_factory=dict)
    # The package extra that installs its libraries ("mavlink": pip install coopnav[mavlink]).
    extra: str = ""
    # It drives a real robot: its agent refuses to start without a team key unless told
    # --insecure (what a forged teammate's message steers is a real vehicle).
    real: bool = False


@dataclass(frozen=True)
class RobotContext:
    """Who is opening the backend: the robot, its team, and the process's resources."""

    team: str
    robot_id: int
    incarnation: int
    key: Any = None  # coopnav.transport.auth.TeamKey | None
    session: Any = None  # a zenoh.Session, for backends that reach their robot over Zenoh


@dataclass
class OpenRobot:
    """A configured backend and what it says about its robot.

    ``paced``: ``read()`` waits for the next control period (a world server's
    frame, a robot's sensor stream); otherwise the caller paces the loop.
    ``after_tick(record, bus_counters)`` is told what each tick did;
    ``counters()`` adds the link's own counters to the agent's status; ``report(tick
    report, bus counters)`` is there when the backend tells its world what the robot's
    controller did (the sim backend; ``firmware_bridge`` relays its agent's)."""

    hal: RobotHAL
    mounting: Mounting
    initial_heading_rad: float
    team_size: int | None = None
    paced: bool = False
    period_s: float = 1.0 / 60.0
    after_tick: Callable[[Any, dict[str, Any]], None] | None = None
    counters: Callable[[], dict[str, Any]] = dict
    close: Callable[[], None] = lambda: None
    report: Callable[[Any, dict[str, Any] | None], None] | None = None


_BACKENDS: dict[str, Backend] = {}


def register_backend(backend: Backend) -> None:
    for target in (backend.hal, backend.config, backend.opener):
        if ":" not in target:
            raise ValueError(f"backend targets must look like 'module:name', got {target!r}")
    _BACKENDS[backend.name] = backend


def backend_names() -> list[str]:
    return sorted(_BACKENDS)


def backends() -> list[Backend]:
    return [_BACKENDS[n] for n in backend_names()]


def backend(name: str) -> Backend:
    try:
        return _BACKENDS[name]
    except KeyError:
        raise HalError(
            f"unknown HAL backend type {name!r}; known: {', '.join(backend_names())}"
        ) from None


def _resolve(target: str, b: Backend | None = None) -> Any:
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if b is None or not b.extra or (exc.name or "").startswith("coopnav"):
            raise
        raise ConfigError(
            f"--hal {b.name} needs {exc.name}, which is not installed: "
            f"pip install 'coopnav[{b.extra}]'"
        ) from None
    return getattr(module, attr)


def backend_class(name: str) -> type[RobotHAL]:
    return _resolve(backend(name).hal, backend(name))


def config_model(name: str) -> type[BaseModel]:
    return _resolve(backend(name).config, backend(name))


def load_backend_config(
    name: str,
    path: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    for_process: bool = False,
) -> BaseModel:
    """The backend's configuration: the file (or the defaults), then ``overrides``
    (field → value, from command-line options). Errors name the file, or the option
    that set the field, and the problem (``ConfigError``)."""
    b = backend(name)
    data: dict[str, Any] = dict(read_structured_file(path)) if path is not None else {}
    if data.get("type", name) != name:
        raise ConfigError(f"{path}: type: {data['type']!r} is not the {name!r} backend's")
    if for_process:
        for k, v in b.process_defaults.items():
            data.setdefault(k, v)
    data.update(overrides or {})
    data["type"] = name
    flags = {o.field: o.flag for o in b.options}
    given_by = {f: f"{flags.get(f, f)} {v!r}" for f, v in (overrides or {}).items()}
    return validate_model(
        config_model(name), data, str(path) if path else f"{name} backend", given_by
    )


def make_hal(config: Any, **kwargs: Any) -> RobotHAL:
    """Build the backend named by ``config.type``; extra arguments go to its constructor."""
    return backend_class(config.type)(config, **kwargs)


def open_robot(config: Any, ctx: RobotContext) -> OpenRobot:
    """Open the backend named by ``config.type`` for one robot process, configured
    (its link is up, its limits known) but not yet active."""
    return _resolve(backend(config.type).opener, backend(config.type))(config, ctx)


register_backend(
    Backend(
        name="fake",
        summary="the in-package test double (a kinematic robot), at wall-clock pace",
        hal="coopnav.hal.fake.fake:FakeHAL",
        config="coopnav.hal.fake.config_fake:FakeHALConfig",
        opener="coopnav.hal.fake.fake:open_robot",
        options=(
            Option(
                "--mounting",
                "mounting",
                str,
                "x_m,y_m,half_length_m[,yaw_deg[,half_width_m]] on the payload (--hal fake); "
                "half_width_m is the payload's, needed by sensing.footprint_clearance",
            ),
        ),
        # A robot in its own process keeps the wall clock, like a deployed robot's.
        process_defaults={"clock": "wall"},
    )
)
register_backend(
    Backend(
        name="sim",
        summary="a robot of a pybullet world, reached through its world server (coopnav-sim world)",
        hal="coopnav.hal.sim.sim:SimHAL",
        config="coopnav.hal.sim.config_sim:SimHALConfig",
        opener="coopnav.hal.sim.remote:open_robot",
        options=(
            Option(
                "--connect-timeout-s",
                "connect_timeout_s",
                float,
                "how long to wait for the world server's first frame (--hal sim)",
            ),
            Option(
                "--frame-timeout-s",
                "frame_timeout_s",
                float,
                "a world server silent this long is lost (--hal sim)",
            ),
            Option(
                "--clock-offset-s",
                "clock_offset_s",
                float,
                "this robot's clock reads sim time plus this (--hal sim)",
            ),
            Option(
                "--clock-drift-ppm",
                "clock_drift_ppm",
                float,
                "this robot's clock runs this many parts per million fast (--hal sim)",
            ),
        ),
    )
)
register_backend(
    Backend(
        name="mavlink",
        summary="a robot's firmware (or firmware-bridge) over a MAVLink 2 link (pymavlink; "
        "the [mavlink] extra)",
        hal="coopnav.hal.mavlink.mavlink:MavlinkHAL",
        config="coopnav.hal.mavlink.config_mavlink:MavlinkHALConfig",
        opener="coopnav.hal.mavlink.robot:open_robot",
        real=True,
        options=(
            Option(
                "--device",
                "device",
                str,
                "the robot's link (--hal mavlink): /dev/ttyUSB0, udpin:HOST:PORT, "
                "udpout:HOST:PORT, tcp:HOST:PORT, or a .tlog to replay",
            ),
            Option("--baud", "baud", int, "serial baud rate (--hal mavlink; default 57600)"),
            Option(
                "--signing-key",
                "signing_key",
                str,
                "MAVLink 2 signing key file, 64 hex digits (--hal mavlink)",
            ),
            Option(
                "--robot-sysid",
                "robot_sysid",
                int,
                "the robot's MAVLink system id (--hal mavlink; default robot number + 1)",
            ),
            Option(
                "--tlog", "tlog", str, "record the link's packets to this .tlog (--hal mavlink)"
            ),
        ),
        extra="mavlink",
    )
)
