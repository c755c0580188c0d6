"""Configuration of the simulated robot hardware (sensors and drive)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from coopnav.hal.base import REFERENCE_MAX_DRIVE_FORCE_N, REFERENCE_STEERING_LIMIT_DEG


class SimSensorConfig(BaseModel):
    """The simulated robot's sensors."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    range_rays: int = Field(24, ge=1, le=360)
    range_fov_deg: float = Field(
        270.0,
        gt=0.0,
        le=360.0,
        description="centred on the outward direction of the robot's place on the payload",
    )
    range_m: float = Field(1.5, gt=0.0, le=20.0)
    range_rate_hz: float = Field(
        20.0,
        gt=0.0,
        le=1000.0,
        description="range sensor update rate; between updates the last scan is returned",
    )
    range_casting: Literal["analytic", "pybullet"] = Field(
        "analytic",
        description="analytic: range rays intersected with the obstacles' current circles "
        "(exact for the upright cylinders of an arena, and cheap); pybullet: rayTestBatch "
        "against the collision shapes (the reference)",
    )
    light_fov_deg: float = Field(200.0, gt=0.0, le=360.0)
    light_range_m: float = Field(80.0, gt=0.0)
    light_rate_hz: float = Field(20.0, gt=0.0, le=1000.0, description="light sensor update rate")


class SimDriveConfig(BaseModel):
    """The simulated drive: torque-limited wheel motors, position-controlled steering."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    steering_limit_deg: float = Field(
        REFERENCE_STEERING_LIMIT_DEG, gt=0.0, le=80.0, description="mechanical limit"
    )
    steering_rate_dps: float = Field(180.0, gt=0.0, description="steering servo speed")
    max_drive_force_n: float = Field(REFERENCE_MAX_DRIVE_FORCE_N, gt=0.0)
    max_speed_mps: float = Field(0.5, gt=0.0, description="wheel surface speed at full drive")
    failed_brake_force_n: float = Field(
        3.0, ge=0.0, description="drag of a failed robot's wheels, as a force at the wheel"
    )


class SimHALConfig(BaseModel):
    """The ``sim`` backend: a robot body in a pybullet world, reached through a port
    (in-process in a batch run, or over Zenoh from its world server)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["sim"] = "sim"
    robot_id: int = Field(0, ge=0)
    connect_timeout_s: float = Field(
        30.0, gt=0.0, description="remote port: how long to wait for the world's first frame"
    )
    frame_timeout_s: float = Field(
        5.0, gt=0.0, description="remote port: a world server silent this long is lost"
    )
    clock_offset_s: float = Field(
        0.0,
        ge=-1e9,
        le=1e9,
        description="this robot's clock reads sim time plus this (a robot booted at another "
        "moment)",
    )
    clock_drift_ppm: float = Field(
        0.0,
        ge=-1000.0,
        le=1000.0,
        description="this robot's clock runs this many parts per million fast (negative: slow)",
    )
