"""The MAVLink contract between an agent and its robot (docs/mavlink.md), as code.

Both ends use this module: the ``mavlink`` HAL backend (the agent's side) and
``firmware_bridge`` (the robot's side). It holds the identities, the message
encodings in both directions, the frame conventions (MAVLink is NED / FRD,
clockwise; coopnav is counter-clockwise, x forward and y left), the robot's
parameters, the streams and their link budget, the connection strings, and
MAVLink 2 signing that a forged packet cannot lock out (``harden_signing``).

Importing it imports pymavlink with MAVLink 2 and the ``common`` dialect.
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MethodType
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from coopnav.core.config import ConfigError
from coopnav.core.geometry import wrap
from coopnav.core.types import (
    ActuatorCommand,
    ActuatorLimits,
    LightReading,
    RangeScan,
)
from coopnav.hal.base import HalError

mavutil.set_dialect("common")
M = mavlink2

# -- identities --------------------------------------------------------------
ROBOT_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1  # 1
AGENT_COMPONENT = M.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
# ArduPilot accepts manual control only from its SYSID_MYGCS, 255 by default.
DEFAULT_CONTROLLER_SYSID = 255
HEARTBEAT_PERIOD_S = 1.0
DEFAULT_DEADMAN_S = 0.3


def robot_sysid(robot_id: int) -> int:
    """The robot's MAVLink system id: its number in the team plus one."""
    if not 0 <= robot_id <= 253:
        raise ValueError(f"robot {robot_id}: MAVLink system ids fit robots 0..253")
    return robot_id + 1


# -- names of the DEBUG_VECT / NAMED_VALUE_FLOAT streams (≤ 10 characters) ------
LIGHT_NAME = "LIGHT"  # robot → agent: x = bearing (FRD, rad), y = intensity (0: not seen)
CTRL_NAME = "CN_CTRL"  # agent → robot: x = theta_social (NED), y = heading error, z = state
OBS_NAME = "CN_OBS"  # agent → robot: x = d_obs (m), y = theta_obs (NED), z = backtrack dir
APPLIED_NAME = "APPLIED"  # robot → agent: x = steering, y = drive applied (N), z = why
LINK_NAME = "LINK_UTIL"  # robot → agent: the link's transmit utilisation (0..1)
STATE_CODES = ("forward", "backtrack")

# Why the bridge applied a command (APPLIED.z).
APPLIED_COMMAND, APPLIED_DEADMAN, APPLIED_FAILSAFE, APPLIED_DISARMED = 0, 1, 2, 3

# -- stock ArduPilot Rover with the shipped script (docs/ardupilot.md) ---------------
# The script sends with gcs:send_named_float, so its streams are NAMED_VALUE_FLOATs:
# LIGHT = the light's bearing (rad, FRD; NaN: not seen), CN_WHY = why the robot applies
# what it applies (the APPLIED codes above), CN_STEER / CN_THR = the steering and
# throttle outputs (-1..1, from the servo functions).
WHY_NAME, STEER_NAME, THROTTLE_NAME = "CN_WHY", "CN_STEER", "CN_THR"
SCRIPT_PREFIX = "CN_"  # the script's parameter table (param:add_table)
# The GCS system id whose MANUAL_CONTROL ArduPilot takes: SYSID_MYGCS, renamed
# MAV_GCS_SYSID in newer releases; both are read.
GCS_SYSID_PARAMS = ("SYSID_MYGCS", "MAV_GCS_SYSID")
# Rover's mode numbers (Rover/mode.h, enum Mode::Number).
ROVER_MANUAL, ROVER_ACRO, ROVER_STEERING, ROVER_HOLD = 0, 1, 3, 4
# The modes in which Rover drives from MANUAL_CONTROL's y and z (RC overrides).
ROVER_DRIVING_MODES = frozenset({ROVER_MANUAL, ROVER_ACRO, ROVER_STEERING})
AUTOPILOTS = ("contract", "ardupilot")


def autopilot_of(heartbeat: Any) -> str:
    """Which path an agent takes with this robot: ``ardupilot`` for a heartbeat whose
    autopilot is MAV_AUTOPILOT_ARDUPILOTMEGA, else ``contract``."""
    return "ardupilot" if heartbeat.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA else "contract"


def script_param(name: str) -> str:
    """A contract parameter's name in the ArduPilot script's table (16 characters at most,
    ArduPilot's limit)."""
    full = SCRIPT_PREFIX + name
    if len(full) > 16:
        raise ValueError(f"{full}: ArduPilot parameter names have at most 16 characters")
    return full


# -- frames -------------------------------------------------------------------
def yaw_to_ned(yaw_rad: float) -> float:
    """coopnav's heading (counter-clockwise from x, x east and y north) as a NED yaw
    (clockwise from north)."""
    return wrap(math.pi / 2 - yaw_rad)


def yaw_from_ned(yaw_ned_rad: float) -> float:
    return wrap(math.pi / 2 - yaw_ned_rad)


def steering_to_manual(cmd: ActuatorCommand, limits: ActuatorLimits) -> tuple[int, int]:
    """MANUAL_CONTROL (y, z): steering right positive and drive, each of the limit × 1000."""
    y = -cmd.steering_rad / limits.steering_limit_rad * 1000.0
    z = cmd.drive_force_n / limits.max_drive_force_n * 1000.0
    return round(max(-1000.0, min(1000.0, y))), round(max(-1000.0, min(1000.0, z)))


def manual_to_command(y: int, z: int, limits: ActuatorLimits) -> ActuatorCommand:
    y = max(-1000, min(1000, int(y)))
    z = max(-1000, min(1000, int(z)))
    return ActuatorCommand(
        -y / 1000.0 * limits.steering_limit_rad, z / 1000.0 * limits.max_drive_force_n
    )


# -- range sensing ------------------------------------------------------------
UNKNOWN_CM = 65535  # OBSTACLE_DISTANCE: sector not used / unknown
OBSTACLE_SECTORS = 72
MIN_DISTANCE_CM = 1
MAX_DISTANCE_SENSORS = 5


@dataclass(frozen=True)
class ScanLayout:
    """How a HAL's scan goes over the wire: fixed rangers at multiples of 45° (one
    DISTANCE_SENSOR each) or an evenly spaced sweep (OBSTACLE_DISTANCE)."""

    kind: str  # "distance_sensor" | "obstacle_distance"
    orientations: tuple[int, ...] = ()  # distance_sensor: MAV_SENSOR_ROTATION_YAW_* per ray
    offset_deg: float = 0.0  # obstacle_distance: FRD angle of the first sector
    increment_deg: float = 0.0
    order: tuple[int, ...] = ()  # scan indices in wire order

    @staticmethod
    def of(angles_rad: Sequence[float]) -> ScanLayout:
        a = np.asarray(angles_rad, dtype=float)
        if a.size == 0:
            raise ValueError("a range sensor with no rays")
        frd = np.degrees(-a)
        steps = frd / 45.0
        fixed = None
        if a.size <= 8 and np.allclose(steps, np.round(steps), atol=1e-3):
            orient = tuple(round(s) % 8 for s in steps)
            if len(set(orient)) == len(orient):
                fixed = ScanLayout("distance_sensor", orientations=orient)
        # Up to five rangers cost less as DISTANCE_SENSORs than one OBSTACLE_DISTANCE.
        if fixed is not None and a.size <= MAX_DISTANCE_SENSORS:
            return fixed
        try:
            return ScanLayout._sweep(frd)
        except ValueError:
            if fixed is not None:  # rangers at 45° multiples, unevenly spaced
                return fixed
            raise

    @staticmethod
    def _sweep(frd: np.ndarray) -> ScanLayout:
        if frd.size > OBSTACLE_SECTORS:
            raise ValueError(f"{frd.size} rays: OBSTACLE_DISTANCE carries at most 72")
        order = tuple(int(i) for i in np.argsort(frd))
        s = frd[list(order)]
        inc = float(np.mean(np.diff(s))) if s.size > 1 else 5.0
        if s.size > 1 and not np.allclose(np.diff(s), inc, atol=0.05):
            raise ValueError("OBSTACLE_DISTANCE needs evenly spaced rays")
        if inc * s.size > 360.0 + 1e-6:
            raise ValueError("the rays span more than a turn")
        return ScanLayout(
            "obstacle_distance", offset_deg=float(s[0]), increment_deg=inc, order=order
        )


def _cm(r: float, reach_cm: int) -> int:
    if math.isnan(r):
        return UNKNOWN_CM
    if r * 100.0 >= reach_cm:
        return reach_cm + 1  # nothing seen: max_distance + 1, never 0
    return int(max(MIN_DISTANCE_CM, min(reach_cm, round(r * 100.0))))


def obstacle_distance(layout: ScanLayout, scan: RangeScan, reach_m: float, time_usec: int) -> Any:
    reach = round(reach_m * 100.0)
    d = [UNKNOWN_CM] * OBSTACLE_SECTORS
    for j, i in enumerate(layout.order):
        d[j] = _cm(float(scan.ranges_m[i]), reach)
    return M.MAVLink_obstacle_distance_message(
        time_usec,
        M.MAV_DISTANCE_SENSOR_LASER,
        d,
        max(1, min(255, round(layout.increment_deg))),
        MIN_DISTANCE_CM,
        reach,
        layout.increment_deg,
        layout.offset_deg,
        M.MAV_FRAME_BODY_FRD,
    )


def distance_sensors(
    layout: ScanLayout, scan: RangeScan, reach_m: float, time_boot_ms: int
) -> list[Any]:
    reach = round(reach_m * 100.0)
    out = []
    for i, orient in enumerate(layout.orientations):
        cm = _cm(float(scan.ranges_m[i]), reach)
        if cm == UNKNOWN_CM:
            continue  # a ray without a usable reading is not sent (0 would mean "ignore")
        out.append(
            M.MAVLink_distance_sensor_message(
                time_boot_ms,
                MIN_DISTANCE_CM,
                reach,
                cm,
                M.MAV_DISTANCE_SENSOR_LASER,
                i,
                orient,
                0,
            )
        )
    return out


# OBSTACLE_DISTANCE frames: MAV_FRAME_BODY_FRD sectors turn with the robot; in
# MAV_FRAME_GLOBAL (0, also what a sender that leaves the field unset means) and
# MAV_FRAME_LOCAL_NED the sectors are north-aligned (as ArduPilot's AP_Proximity_MAV.cpp
# reads them: it rotates them by the vehicle's yaw).
NORTH_ALIGNED_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_LOCAL_NED})


def decode_obstacle_distance(
    msg: Any, yaw_ned_rad: float | None = None
) -> tuple[RangeScan, float] | None:
    """(scan in coopnav's body frame, reach in m), or None when it cannot be placed: a
    frame this contract does not define, or north-aligned sectors without the robot's
    yaw (NED, rad), by which they are rotated into the body frame."""
    if msg.max_distance <= 0:
        return None
    if msg.frame == M.MAV_FRAME_BODY_FRD:
        turn_deg = 0.0
    elif msg.frame in NORTH_ALIGNED_FRAMES and yaw_ned_rad is not None:
        if not math.isfinite(yaw_ned_rad):
            return None
        turn_deg = -math.degrees(yaw_ned_rad)  # north-aligned → clockwise from forward
    else:
        return None
    inc = msg.increment_f if msg.increment_f > 0 else float(msg.increment)
    if not (0 < inc <= 360.0 and math.isfinite(msg.angle_offset)):
        return None
    cm = np.asarray(msg.distances, dtype=float)
    used = np.flatnonzero(cm != UNKNOWN_CM)
    cm = cm[used]
    frd = np.radians(msg.angle_offset + turn_deg + used * inc)
    angles = -np.arctan2(np.sin(frd), np.cos(frd))  # within ±π, whatever the offset
    ranges = cm / 100.0
    ranges[cm > msg.max_distance] = math.inf
    ranges[cm < max(msg.min_distance, 1)] = math.nan  # below the minimum (0: "ignore")
    order = np.argsort(angles, kind="stable")
    return RangeScan(angles[order], ranges[order]), msg.max_distance / 100.0


def _range_m(cm: int, min_cm: int, max_cm: int) -> float:
    # Nothing seen: max + 1 in this contract; ArduPilot's proximity sends an empty sector
    # as exactly max_distance (GCS_Common.cpp, send_proximity). Both read as nothing seen.
    if cm >= max_cm:
        return math.inf
    if cm < max(min_cm, 1):
        return math.nan  # below the sensor's minimum (0 is "ignore" in ArduPilot)
    return cm / 100.0


def distance_sensor_reading(msg: Any) -> tuple[float, float, float] | None:
    """(body angle in coopnav's frame, range m, reach m) of one fixed ranger, or None
    for an orientation that is not a yaw (up, down, custom)."""
    if not 0 <= msg.orientation <= 7 or msg.max_distance <= 0:
        return None
    angle = wrap(-math.radians(45.0 * msg.orientation))
    return (
        angle,
        _range_m(msg.current_distance, msg.min_distance, msg.max_distance),
        (msg.max_distance / 100.0),
    )


def light_vector(light: LightReading | None, time_usec: int) -> Any:
    if light is None:
        return M.MAVLink_debug_vect_message(LIGHT_NAME.encode(), time_usec, 0.0, 0.0, 0.0)
    return M.MAVLink_debug_vect_message(
        LIGHT_NAME.encode(), time_usec, -light.bearing_rad, max(light.intensity, 1e-6), 0.0
    )


def decode_light(msg: Any) -> LightReading | None:
    """The light from DEBUG_VECT ``LIGHT`` (x bearing, y intensity) or, as the ArduPilot
    script sends it, NAMED_VALUE_FLOAT ``LIGHT`` (the bearing; NaN: not seen)."""
    if msg.get_type() == "NAMED_VALUE_FLOAT":
        if not math.isfinite(msg.value):
            return None
        return LightReading(wrap(-msg.value), 1.0)
    if not (msg.y > 0.0 and math.isfinite(msg.x) and math.isfinite(msg.y)):
        return None
    return LightReading(wrap(-msg.x), float(msg.y))


def text(value: str | bytes) -> str:
    """A MAVLink char[] field as text (pymavlink gives bytes or str, NUL-padded)."""
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    return value.rstrip("\x00")


def debug_name(msg: Any) -> str:
    return text(msg.name)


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
    ParamSpec("TEAM_SIZE", 0, 0, 1024, writable=False, help="robots in the team (0: unknown)"),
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


# -- connections --------------------------------------------------------------
class MavlinkError(HalError):
    """Base of the MAVLink link's errors."""


class NoSuchDeviceError(MavlinkError, ConfigError):
    """The connection string names a port or file that does not exist or cannot open (a
    user error: the commands exit 2 naming the device)."""


class NoHeartbeatError(MavlinkError):
    """Nothing answered with a heartbeat within the timeout."""


class SignatureRejectedError(MavlinkError):
    """Packets arrive, but their MAVLink 2 signature does not verify with our key."""


class WrongVehicleError(MavlinkError):
    """The other end's heartbeat is not the vehicle type this contract expects."""


def describe(device: str) -> str:
    if device.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")):
        return device
    if device.endswith((".tlog", ".mavlink")):
        return f"recorded log {device}"
    return f"serial port {device}"


def is_log(device: str) -> bool:
    return device.endswith((".tlog", ".mavlink"))


def is_serial(device: str) -> bool:
    return not is_log(device) and ":" not in device.split("/")[0]


def open_connection(
    device: str,
    *,
    baud: int = 57600,
    source_system: int,
    source_component: int,
) -> Any:
    """A pymavlink connection for ``device``: a serial port (with ``baud``),
    ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` or a recorded
    ``.tlog``. Raises ``NoSuchDeviceError`` naming the device."""
    if is_log(device) and not Path(device).is_file():
        raise NoSuchDeviceError(f"{describe(device)}: no such file")
    if is_serial(device) and not Path(device).exists():
        raise NoSuchDeviceError(f"{describe(device)}: no such port")
    try:
        conn = mavutil.mavlink_connection(
            device,
            baud=baud,
            source_system=source_system,
            source_component=source_component,
            dialect="common",
            autoreconnect=False,
            retries=0,
        )
    except (OSError, ValueError) as exc:
        raise NoSuchDeviceError(f"{describe(device)}: cannot open: {exc}") from exc
    except Exception as exc:  # pyserial's SerialException is an OSError; others are not
        raise NoSuchDeviceError(f"{describe(device)}: cannot open: {exc}") from exc
    return conn


# -- MAVLink 2 signing ----------------------------------------------------------
class SigningKeyError(ValueError):
    """The signing key file is missing or not a 32-byte key."""


def read_signing_key(path: str | Path) -> bytes:
    """A 32-byte MAVLink 2 signing key from a file: 64 hex digits (whitespace ignored),
    or 32 raw bytes."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"--signing-key {p}: {exc.strerror or exc}") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) != 32:
        raise SigningKeyError(
            f"--signing-key {p}: need a 32-byte key (64 hex digits), got {len(key)} bytes"
        )
    return key


SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps: 10 µs units since 2015


def signing_now() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


@dataclass
class SigningCounters:
    good: int = 0
    forged: int = 0  # the signature does not verify
    replayed: int = 0  # a valid signature, but not newer than the stream's last
    stale_stream: int = 0  # a new stream whose timestamp is over a minute old
    unsigned: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


_SIGN_TS = struct.Struct("<IH")


def harden_signing(conn: Any, key: bytes, counters: SigningCounters) -> None:
    """MAVLink 2 signing on ``conn`` with ``key``: outgoing packets signed, incoming
    packets accepted only with a valid signature.

    pymavlink's own check stores a stream's timestamp before it checks the
    signature, so one forged packet with a far-future timestamp makes every real
    packet after it "old". Here the signature is checked first and the stream's
    timestamp advanced only for a packet that verifies."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None)
    conn.mav.signing.timestamp = max(conn.mav.signing.timestamp, signing_now())

    def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_comp: int) -> bool:
        s = mav.signing
        h = hashlib.sha256()
        h.update(s.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            counters.forged += 1
            return False
        tlow, thigh = _SIGN_TS.unpack(bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], src_system, src_comp)
        last = s.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            counters.replayed += 1
            return False
        if last is None and timestamp + 6_000_000 < s.timestamp:
            counters.stale_stream += 1
            return False
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        counters.good += 1
        return True

    conn.mav.check_signature = MethodType(check_signature, conn.mav)
    # Unsigned packets: counted, then refused (pymavlink raises "Invalid signature").
    conn.mav.signing.allow_unsigned_callback = _RefuseCounted(counters)


class _RefuseCounted:
    """pymavlink asks this about every packet without a valid signature; a forged or
    replayed one is already counted by the check, an unsigned one is counted here."""

    def __init__(self, counters: SigningCounters) -> None:
        self.counters = counters
        self._seen = 0

    def __call__(self, mav: Any, _msg_id: int) -> bool:
        c = self.counters
        failed = c.forged + c.replayed + c.stale_stream
        if failed > self._seen:
            self._seen = failed  # a signed packet that failed its check
        else:
            c.unsigned += 1
        return False


def read_packets(conn: Any) -> list[Any]:
    """Every packet that has arrived, without waiting: the bytes read as they are and
    parsed by pymavlink's parser (``mav.parse_buffer``), without ``mavutil``'s per-message
    bookkeeping, which costs as much as decoding here. A packet split across reads is
    completed by the next read."""
    data = conn.recv(4096)
    if not data:
        return conn.mav.parse_buffer(b"") or []
    return conn.mav.parse_buffer(data) or []


def pack_batch(conn: Any, msgs: Sequence[Any]) -> bytes:
    """``msgs`` packed in order for one write (one datagram on UDP, one write on a serial
    port), counted as ``mav.send`` counts each. A receiver parses them one by one as if
    they had come apart (MAVLink is a byte stream)."""
    mav = conn.mav
    parts = []
    for msg in msgs:
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        parts.append(buf)
    return b"".join(parts)


# -- counters -----------------------------------------------------------------
def link_counters(conn: Any, dropped: Counter[str], signing: SigningCounters | None) -> dict:
    mav = conn.mav
    out: dict[str, Any] = {
        "packets_sent": mav.total_packets_sent,
        "bytes_sent": mav.total_bytes_sent,
        "packets_received": mav.total_packets_received,
        "bytes_received": mav.total_bytes_received,
        "receive_errors": mav.total_receive_errors,
        "dropped": dict(dropped),
    }
    if signing is not None:
        out["signing"] = signing.as_dict()
    return out
