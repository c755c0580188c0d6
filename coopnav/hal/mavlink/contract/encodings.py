"""The contract's identities and its message encodings in both directions: system and
component ids, the named streams, stock ArduPilot Rover's constants, the frame
conventions (MAVLink is NED / FRD, clockwise; coopnav is counter-clockwise, x
forward and y left), range sensing and the light sensor."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from coopnav.core.geometry import wrap
from coopnav.core.types import (
    ActuatorCommand,
    ActuatorLimits,
    LightReading,
    RangeScan,
)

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
