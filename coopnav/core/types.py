"""Small immutable values passed between the algorithm's parts. Units are in the names."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import ConfigDict, Field

MAX_ROBOT_ID = 1023
# A robot's number in its team, as every message and configuration bounds it.
RobotId = Annotated[int, Field(ge=0, le=MAX_ROBOT_ID)]


class MotionState(StrEnum):
    """Social mediation state (the paper's S_forward / S_backtrack)."""

    FORWARD = "forward"
    BACKTRACK = "backtrack"


@dataclass(frozen=True, slots=True)
class RangeScan:
    """One range-sensor sweep: ray angles in the robot's body frame and measured ranges.

    A ray that hit nothing reports ``inf`` (or any value >= the sensor reach).
    """

    angles_rad: np.ndarray
    ranges_m: np.ndarray

    def __post_init__(self) -> None:
        if self.angles_rad.shape != self.ranges_m.shape or self.angles_rad.ndim != 1:
            raise ValueError(
                f"RangeScan needs two equal 1-D arrays, got {self.angles_rad.shape} "
                f"and {self.ranges_m.shape}"
            )

    @staticmethod
    def empty() -> RangeScan:
        return RangeScan(np.zeros(0), np.zeros(0))


@dataclass(frozen=True, slots=True)
class LightReading:
    """Bearing (robot body frame) and relative intensity of the goal's light."""

    bearing_rad: float
    intensity: float = 1.0


@dataclass(frozen=True, slots=True)
class Mounting:
    """Where a robot is fixed on the payload, in the payload frame (x forward, y left).

    ``half_length_m`` is half the payload's length along x; it normalises the
    robot's placement to [-1 (trailing end), +1 (leading end)].
    """

    x_m: float
    y_m: float
    half_length_m: float
    yaw_rad: float = 0.0
    half_width_m: float | None = None  # the payload's, when known (footprint clearance)

    def __post_init__(self) -> None:
        if not self.half_length_m > 0.0:
            raise ValueError(f"half_length_m must be positive, got {self.half_length_m}")
        if self.half_width_m is not None and not self.half_width_m > 0.0:
            raise ValueError(f"half_width_m must be positive, got {self.half_width_m}")

    def clearance_m(self, bearing_rad: float, distance_m: float, margin_m: float) -> float | None:
        """Distance from a point seen at ``distance_m`` along ``bearing_rad`` (payload
        frame, from this robot) to the team's footprint: the payload rectangle grown by
        ``margin_m``. None when the payload's width is not known."""
        if self.half_width_m is None:
            return None
        px = self.x_m + distance_m * math.cos(bearing_rad)
        py = self.y_m + distance_m * math.sin(bearing_rad)
        dx = max(abs(px) - self.half_length_m, 0.0)
        dy = max(abs(py) - self.half_width_m, 0.0)
        return math.hypot(dx, dy) - margin_m

    @property
    def placement(self) -> float:
        return max(-1.0, min(1.0, self.x_m / self.half_length_m))


@dataclass(frozen=True, slots=True)
class Perception:
    """What one robot senses in one control step (``position_m``: its position
    estimate, if it has one; used to notice that it is stuck)."""

    yaw_rad: float
    scan: RangeScan
    light: LightReading | None
    position_m: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class ObstacleEstimate:
    """Nearest obstacle in the world frame with its proximity weight (Eq. 1)."""

    theta_obs_rad: float
    d_obs_m: float
    weight: float
    too_close: bool


@dataclass(frozen=True, slots=True)
class NeighbourState:
    """What a robot tells its neighbours each round (and what it hears from them).

    ``d_obs_m`` is ``None`` when no obstacle is in range. A backtrack episode
    is described by how long it still lasts (as of the message: no robot's
    clock is compared with another's), which way it drives (+1 forward, -1
    reverse) and which episode it is (``episode_gen``, ``episode_origin``:
    the generation and the robot that started it; ``coopnav.core.backtrack``),
    so that it spreads through the team, resolves to one direction, and ends.

    The bounds in the annotations are the negotiation message's: a message
    from the network is validated against them as it is decoded
    (``coopnav.transport.messages``, docs/zenoh.md); code building a state
    in-process is not checked.
    """

    __pydantic_config__: ClassVar[ConfigDict] = ConfigDict(extra="forbid")

    robot_id: RobotId
    theta_social_rad: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)]
    d_obs_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1000.0)] | None = None
    state: MotionState = MotionState.FORWARD
    # 0: not backtracking (absent on the wire).
    backtrack_remaining_s: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=60.0)] = 0.0
    backtrack_dir: Literal[-1, 1] = -1
    # The episode the robot is in, or was in last (0 and None: none yet).
    episode_gen: Annotated[int, Field(ge=0, lt=2**53)] = 0
    episode_origin: RobotId | None = None
    informed: bool = False
    avoid_hops: Annotated[int, Field(ge=0, le=64)] | None = None
    # Hops to the nearest robot whose range sensor is stuck or blind, and to the nearest
    # such robot no teammate covers (0 = me; None: none known within the horizon; absent
    # on the wire). The team judges obstacles by its footprint while one is blind, and
    # stops (sensing.blind_speed_factor) while one is blind and uncovered.
    blind_hops: Annotated[int, Field(ge=0, le=64)] | None = None
    halt_hops: Annotated[int, Field(ge=0, le=64)] | None = None
    # The escape episode the robot follows, or followed last (coopnav.core.escape): its
    # generation and origin (0 and None: none yet; absent on the wire), the side (+1: the
    # boundary on the team's right) and how long it still lasts (0: ended).
    escape_gen: Annotated[int, Field(ge=0, lt=2**53)] = 0
    escape_origin: RobotId | None = None
    escape_side: Literal[-1, 1] = 1
    escape_remaining_s: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=3600.0)] = 0.0


@dataclass(frozen=True, slots=True)
class DriveCommand:
    """Actuator command: steering angle (positive left) and signed drive force."""

    steering_rad: float
    drive_force_n: float


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Everything one control step decided, for actuation, messaging and recording."""

    theta_social_rad: float
    state: MotionState
    command: DriveCommand
    message: NeighbourState
    heading_error_rad: float
    goal_bearing_rad: float | None
    obstacle: ObstacleEstimate | None
    neighbours_used: tuple[int, ...] = field(default=())
    # Following a boundary (coopnav.core.escape): the side, and for how long (None: not).
    escape_side: int | None = None
    escape_for_s: float | None = None


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """All of one robot's readings at one instant.

    ``scan``: range sensor, body frame; ``light``: goal light, ``None`` when
    not seen; ``yaw_rad``: compass heading of the robot body; ``position_m``:
    the robot's position estimate (x, y) if the platform has one (used only to
    pick neighbours by communication range).
    """

    stamp_s: float
    scan: RangeScan
    light: LightReading | None
    yaw_rad: float
    position_m: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class ActuatorCommand:
    """Steering angle of the front wheels (positive left) and signed drive force."""

    steering_rad: float
    drive_force_n: float

    @staticmethod
    def stop() -> ActuatorCommand:
        return ActuatorCommand(0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ActuatorLimits:
    """The platform's limits: steering angle either side of straight, and drive force.

    Reported by the robot's HAL (``RobotHAL.limits``); the controller scales its
    outputs to them (``RobotController.configure``)."""

    steering_limit_rad: float
    max_drive_force_n: float

    def clip(self, cmd: ActuatorCommand) -> ActuatorCommand:
        s, f = cmd.steering_rad, cmd.drive_force_n
        if not (math.isfinite(s) and math.isfinite(f)):
            # A non-finite command is never passed to the hardware.
            return ActuatorCommand.stop()
        lim, fmax = self.steering_limit_rad, self.max_drive_force_n
        return ActuatorCommand(min(lim, max(-lim, s)), min(fmax, max(-fmax, f)))
