"""Configuration of the fake backend."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from coopnav.hal.base import (
    REFERENCE_MAX_DRIVE_FORCE_N,
    REFERENCE_STEERING_LIMIT_DEG,
    mounting_numbers,
)


class FakeObstacle(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    x_m: float
    y_m: float
    radius_m: float = Field(gt=0.0)


class FakeHALConfig(BaseModel):
    """A kinematic robot in a plane of circular obstacles, with a light."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    type: Literal["fake"] = "fake"
    period_s: float = Field(1.0 / 60.0, gt=0.0, description="clock advance per read()")
    clock: Literal["steps", "wall"] = Field(
        "steps",
        description="steps: the clock advances period_s per read(); wall: the clock is the "
        "system's wall clock (shared by robots whose clocks are synchronised), and the "
        "robot moves by the wall time between reads",
    )
    start_x_m: float = 0.0
    start_y_m: float = 0.0
    start_yaw_deg: float = 0.0
    wheelbase_m: float = Field(0.3, gt=0.0)
    speed_per_newton_mps: float = Field(0.03, gt=0.0, description="steady speed per N of drive")
    steering_limit_deg: float = Field(REFERENCE_STEERING_LIMIT_DEG, gt=0.0, le=90.0)
    max_drive_force_n: float = Field(REFERENCE_MAX_DRIVE_FORCE_N, gt=0.0)
    rays: int = Field(24, ge=1)
    fov_deg: float = Field(180.0, gt=0.0, le=360.0)
    range_m: float = Field(1.5, gt=0.0)
    light_x_m: float | None = None
    light_y_m: float | None = None
    light_fov_deg: float = Field(240.0, gt=0.0, le=360.0)
    obstacles: tuple[FakeObstacle, ...] = ()
    mounting: tuple[float, ...] = Field(
        (0.0, 0.0, 0.5),
        description="where the robot sits on the payload: x_m, y_m, half_length_m "
        "[, yaw_deg [, half_width_m]] (a list, or the same numbers comma-separated)",
    )

    _mounting_numbers = field_validator("mounting", mode="before")(mounting_numbers)
