"""Configuration of the ``mavlink`` backend: the agent's end of a robot's MAVLink link."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from coopnav.hal.base import mounting_numbers


class MavlinkHALConfig(BaseModel):
    """A robot reached over MAVLink (docs/mavlink.md): its firmware, an ArduPilot Rover
    with the contract's script, or ``firmware-bridge``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["mavlink"] = "mavlink"
    device: str = Field(
        min_length=1,
        description="/dev/ttyUSB0 (with baud), udpin:HOST:PORT, udpout:HOST:PORT, "
        "tcp:HOST:PORT, or a recorded .tlog to replay",
    )
    baud: int = Field(57600, gt=0, le=12_000_000, description="serial ports only")
    signing_key: Path | None = Field(
        None, description="MAVLink 2 signing key file (64 hex digits); both ends need it"
    )
    robot_sysid: int | None = Field(
        None, ge=1, le=254, description="the robot's system id (default: robot number + 1)"
    )
    sysid: int = Field(
        255,
        ge=1,
        le=255,
        description="this agent's system id: the robot's CTRL_SYSID (ArduPilot: SYSID_MYGCS)",
    )
    connect_timeout_s: float = Field(
        10.0, gt=0.0, description="wait this long for the robot's heartbeat and parameters"
    )
    link_timeout_s: float = Field(
        1.0,
        gt=0.0,
        description="no sensor frame (ATTITUDE) this long, reconnecting meanwhile: link lost",
    )
    heartbeat_timeout_s: float = Field(
        3.0, gt=0.0, description="no heartbeat from the robot this long: link lost"
    )
    telemetry_hz: float = Field(
        10.0, ge=0.0, le=100.0, description="the controller's state sent to the robot (0: off)"
    )
    tlog: Path | None = Field(
        None, description="record every packet received and sent here (a .tlog)"
    )
    mounting: tuple[float, ...] | None = Field(
        None,
        description="x_m, y_m, half_length_m[, yaw_deg[, half_width_m]] on the payload; "
        "default: the robot's MNT_* parameters",
    )
    team_size: int | None = Field(
        None, ge=1, description="robots in the team; default: the robot's TEAM_SIZE parameter"
    )
    autopilot: Literal["auto", "contract", "ardupilot"] = Field(
        "auto",
        description="the robot's firmware: 'ardupilot' (stock Rover with the coopnav script: "
        "docs/ardupilot.md), 'contract' (docs/mavlink.md), or 'auto' from its heartbeat",
    )
    rearm_after_failsafe: bool = Field(
        False,
        description="arm the robot again after its own link failsafe has cleared; a disarm "
        "or mode change by anyone else is never undone",
    )
    attitude_hz: float = Field(
        20.0, gt=0.0, le=100.0, description="ArduPilot: the ATTITUDE rate asked for (control rate)"
    )
    range_hz: float = Field(
        5.0, gt=0.0, le=50.0, description="ArduPilot: the DISTANCE_SENSOR rate asked for"
    )
    position_hz: float = Field(
        5.0,
        ge=0.0,
        le=50.0,
        description="ArduPilot: the LOCAL_POSITION_NED rate asked for (0: off)",
    )

    _mounting_numbers = field_validator("mounting", mode="before")(mounting_numbers)
