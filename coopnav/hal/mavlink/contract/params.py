"""The robot's parameters (all MAV_PARAM_TYPE_REAL32) and the streams with their link
budget: what each stream costs a serial link at its rate."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from coopnav.core.types import (
    MAX_ROBOT_ID,
)
from coopnav.hal.mavlink.contract.encodings import (
    APPLIED_NAME,
    CTRL_NAME,
    DEFAULT_CONTROLLER_SYSID,
    DEFAULT_DEADMAN_S,
    LIGHT_NAME,
    LINK_NAME,
    OBSTACLE_SECTORS,
    UNKNOWN_CM,
    M,
    text,
)


# -- the robot's parameters (all MAV_PARAM_TYPE_REAL32) ------------------------
@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    lo: float
    hi: float
    writable: bool = True
    help: str = ""


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("CTRL_SYSID", DEFAULT_CONTROLLER_SYSID, 1, 255, help="controller accepted"),
    ParamSpec("DEADMAN_S", DEFAULT_DEADMAN_S, 0.05, 5.0, help="no command this long: drive 0"),
    ParamSpec("HB_LOSS_S", 1.5, 0.5, 30.0, help="no controller heartbeat this long: stop"),
    ParamSpec("ARM_REQUIRE", 1, 0, 1, help="1: drive only when armed"),
    ParamSpec("SR_ATT_HZ", 20, 1, 100, help="ATTITUDE rate (the control rate)"),
    ParamSpec("SR_RANGE_HZ", 10, 1, 50, help="range sensor rate"),
    ParamSpec("SR_LIGHT_HZ", 10, 0, 50, help="light sensor rate"),
    ParamSpec("SR_POS_HZ", 5, 0, 50, help="LOCAL_POSITION_NED rate (0: off)"),
    ParamSpec("ROBOT_ID", 0, 0, 253, writable=False, help="the robot's number in its team"),
    ParamSpec(
        "TEAM_SIZE", 0, 0, MAX_ROBOT_ID + 1, writable=False, help="robots in the team (0: unknown)"
    ),
    ParamSpec("STEER_LIM_DEG", 35, 0, 90, writable=False, help="steering limit either side"),
    ParamSpec("DRIVE_MAX_N", 20, 0, 1e4, writable=False, help="drive force limit"),
    ParamSpec("RNG_MAX_M", 0, 0, 655, writable=False, help="range sensor reach"),
    ParamSpec("MNT_X_M", 0, -1e3, 1e3, writable=False, help="place on the payload, forward"),
    ParamSpec("MNT_Y_M", 0, -1e3, 1e3, writable=False, help="place on the payload, left"),
    ParamSpec("MNT_HLEN_M", 0, 0, 1e3, writable=False, help="the payload's half length"),
    ParamSpec("MNT_YAW_DEG", 0, -360, 360, writable=False, help="robot yaw on the payload"),
    ParamSpec("MNT_HWID_M", 0, 0, 1e3, writable=False, help="payload half width (0: unknown)"),
)
PARAM_BY_NAME = {p.name: p for p in PARAMS}
# What stands for the other contract parameters on stock ArduPilot: CTRL_SYSID is
# SYSID_MYGCS (or MAV_GCS_SYSID), ARM_REQUIRE is ARMING_REQUIRE, and the SR_*_HZ rates
# are asked for with MAV_CMD_SET_MESSAGE_INTERVAL (the light's, CN_SR_LIGHT_HZ, is the
# script's own).
NOT_IN_SCRIPT = ("CTRL_SYSID", "ARM_REQUIRE", "SR_ATT_HZ", "SR_RANGE_HZ", "SR_POS_HZ")
SCRIPT_PARAMS = tuple(p.name for p in PARAMS if p.name not in NOT_IN_SCRIPT)


def param_id(msg: Any) -> str:
    return text(msg.param_id)


# -- streams and the link budget ----------------------------------------------
@dataclass(frozen=True)
class Stream:
    name: str
    direction: str  # "robot→agent" | "agent→robot"
    message: Any  # a representative message (its wire size is what counts)
    rate_hz: float
    count: int = 1  # messages per period (DISTANCE_SENSOR: one per ranger)


def wire_bytes(msg: Any, signed: bool) -> int:
    """Bytes on the wire of one MAVLink 2 packet of ``msg`` (payload trailing zeros are
    trimmed as MAVLink 2 does; so measure with representative values)."""
    mav = M.MAVLink(None, 1, 1)
    if signed:
        mav.signing.secret_key = b"\x00" * 32
        mav.signing.sign_outgoing = True
    return len(msg.pack(mav))


def default_streams(
    rays: int = 24,
    fixed_rangers: bool = False,
    position: bool = True,
    rates: dict[str, float] | None = None,
) -> list[Stream]:
    """The default streams of the contract, with representative messages."""
    r = {p.name: p.default for p in PARAMS} | (rates or {})
    hb_robot = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_GROUND_ROVER, M.MAV_AUTOPILOT_GENERIC, 209, 0, M.MAV_STATE_ACTIVE, 3
    )
    hb_agent = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3
    )
    att = M.MAVLink_attitude_message(123456, 0.01, -0.02, 1.234, 0.1, 0.2, 0.3)
    out = [
        Stream("HEARTBEAT", "robot→agent", hb_robot, 1.0),
        Stream("ATTITUDE", "robot→agent", att, r["SR_ATT_HZ"]),
    ]
    if fixed_rangers:
        ds = M.MAVLink_distance_sensor_message(123456, 1, 150, 151, 0, 7, 7, 0)
        out.append(Stream("DISTANCE_SENSOR", "robot→agent", ds, r["SR_RANGE_HZ"], count=rays))
    else:
        d = [151] * rays + [UNKNOWN_CM] * (OBSTACLE_SECTORS - rays)
        od = M.MAVLink_obstacle_distance_message(
            123456, 0, d, 12, 1, 150, 11.74, -135.0, M.MAV_FRAME_BODY_FRD
        )
        out.append(Stream("OBSTACLE_DISTANCE", "robot→agent", od, r["SR_RANGE_HZ"]))
    if r["SR_LIGHT_HZ"] > 0:
        lv = M.MAVLink_debug_vect_message(LIGHT_NAME.encode(), 123456, 0.3, 0.9, 0.0)
        out.append(Stream("DEBUG_VECT LIGHT", "robot→agent", lv, r["SR_LIGHT_HZ"]))
    if position and r["SR_POS_HZ"] > 0:
        lp = M.MAVLink_local_position_ned_message(123456, 4.1, 2.2, 0.0, 0.1, 0.2, 0.0)
        out.append(Stream("LOCAL_POSITION_NED", "robot→agent", lp, r["SR_POS_HZ"]))
    ap = M.MAVLink_debug_vect_message(APPLIED_NAME.encode(), 123456, 0.1, 12.5, 0.0)
    out.append(Stream("DEBUG_VECT APPLIED", "robot→agent", ap, 1.0))
    out.append(
        Stream(
            "NAMED_VALUE_FLOAT LINK_UTIL",
            "robot→agent",
            M.MAVLink_named_value_float_message(123456, LINK_NAME.encode(), 0.42),
            1.0,
        )
    )
    mc = M.MAVLink_manual_control_message(1, 0, -345, 678, 0, 0)
    ctl = M.MAVLink_debug_vect_message(CTRL_NAME.encode(), 123456, 1.2, 0.1, 0.0)
    out += [
        Stream("HEARTBEAT", "agent→robot", hb_agent, 1.0),
        Stream("MANUAL_CONTROL", "agent→robot", mc, r["SR_ATT_HZ"]),
        Stream("DEBUG_VECT CN_CTRL+CN_OBS", "agent→robot", ctl, 10.0, count=2),
    ]
    return out


@dataclass(frozen=True)
class BudgetLine:
    stream: Stream
    bytes_per_message: int
    bytes_per_s: float


def link_budget(streams: Sequence[Stream], signed: bool) -> list[BudgetLine]:
    return [
        BudgetLine(s, b, b * s.rate_hz * s.count)
        for s in streams
        for b in [wire_bytes(s.message, signed)]
    ]


def utilisation(bytes_per_s: float, baud: int) -> float:
    """The share of a serial link (8N1: 10 bits a byte) that ``bytes_per_s`` takes."""
    return bytes_per_s * 10.0 / baud


SPARE = 0.30  # the share of a serial link the default streams leave free
