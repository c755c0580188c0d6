"""World server ↔ agent messages, for robots whose physics a world server owns.

``SenseMessage`` (``coopnav/v2/<team>/robot/<id>/sense``): one tick's sensor
frame of one robot, with what an agent needs to set itself up (its mounting
on the payload and its actuator limits). ``ActMessage``
(``.../robot/<id>/act``): the agent's command for that tick.
``ReportMessage`` (``.../robot/<id>/report``): what its controller did that
tick (``TickReport``), which the world server records exactly as a batch run
does. ``JoinMessage`` (``.../robot/<id>/join``): an agent asking for its
robot's frames. ``EndMessage`` (``.../world/end``): the run is over. Same
encoding and authentication as the negotiation messages.

Freshness (docs/zenoh.md): the world server draws a random run id for each
run and every message of the run carries it; an agent draws a random
incarnation at each start and announces it with ``JoinMessage``. A sense
frame is addressed to one incarnation (``to``), so an agent takes only frames
made after it joined, and learns the run id from them; its commands and
reports carry the run id and the tick they answer, so the world server takes
only answers of this run to the current tick; an ``end`` counts only for the
agent's run.

Each message converts to and from the in-process values it carries here,
beside its schema: ``SenseMessage.of_frame`` / ``to_frame``,
``MountingWire.of`` / ``to_mounting``, ``TickReport.of``.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Iterable
from typing import Annotated, Literal, NamedTuple, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from coopnav.core.types import (
    MAX_ROBOT_ID,
    ActuatorLimits,
    ControlOutput,
    LightReading,
    MotionState,
    Mounting,
    RangeScan,
    RobotId,
    SensorFrame,
)
from coopnav.transport.messages import (
    PROTOCOL_VERSION,
    Coordinate,
    Envelope,
    Finite,
    Incarnation,
    MessageError,
    TeamName,
    drop_reason,
)

MAX_WORLD_MESSAGE_BYTES = 16384
RunId = Annotated[str, Field(pattern=r"^[0-9a-f]{16}$", description="random, fresh per run")]


def new_run_id() -> str:
    """A fresh random run id (64 bits)."""
    return secrets.token_hex(8)


NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0.0)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MountingWire(Strict):
    x_m: Finite
    y_m: Finite
    half_length_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    yaw_rad: Finite = 0.0
    half_width_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0)] | None = None

    @staticmethod
    def of(m: Mounting) -> MountingWire:
        return MountingWire(
            x_m=m.x_m,
            y_m=m.y_m,
            half_length_m=m.half_length_m,
            yaw_rad=m.yaw_rad,
            half_width_m=m.half_width_m,
        )

    def to_mounting(self) -> Mounting:
        return Mounting(self.x_m, self.y_m, self.half_length_m, self.yaw_rad, self.half_width_m)


class SenseMessage(Strict):
    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    robot_id: RobotId
    run: RunId
    to: Incarnation = Field(description="the agent incarnation this frame is for")
    tick: int = Field(ge=0)
    t_s: Finite
    yaw_rad: Finite
    position_m: tuple[Coordinate, Coordinate] | None = None
    angles_rad: list[Finite] = Field(max_length=720)
    ranges_m: list[NonNegative | None] = Field(
        max_length=720, description="None: no return (nothing within reach, or an unusable reading)"
    )
    light_bearing_rad: Finite | None = None
    light_intensity: NonNegative | None = None
    mounting: MountingWire
    team_size: int | None = Field(None, ge=1, le=MAX_ROBOT_ID + 1)
    steering_limit_rad: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    max_drive_force_n: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    range_reach_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0)] | None = Field(
        None, description="how far the range sensor sees"
    )

    @staticmethod
    def of_frame(
        frame: SensorFrame,
        *,
        team: str,
        robot_id: int,
        run: str,
        to: int,
        tick: int,
        mounting: MountingWire,
        team_size: int | None,
        limits: ActuatorLimits,
        range_reach_m: float | None = None,
    ) -> SenseMessage:
        """One robot's frame for its agent (built without re-validation: the values are
        the world's own; a range that is not a finite non-negative number goes as None)."""
        light = frame.light
        return SenseMessage.model_construct(
            v=PROTOCOL_VERSION,
            team=team,
            robot_id=robot_id,
            run=run,
            to=to,
            tick=tick,
            t_s=frame.stamp_s,
            yaw_rad=frame.yaw_rad,
            position_m=frame.position_m,
            angles_rad=frame.scan.angles_rad.tolist(),
            ranges_m=[
                r if math.isfinite(r) and r >= 0.0 else None for r in frame.scan.ranges_m.tolist()
            ],
            light_bearing_rad=None if light is None else light.bearing_rad,
            light_intensity=None if light is None else light.intensity,
            mounting=mounting,
            team_size=team_size,
            steering_limit_rad=limits.steering_limit_rad,
            max_drive_force_n=limits.max_drive_force_n,
            range_reach_m=range_reach_m,
        )

    def to_frame(self) -> SensorFrame:
        """The frame as the robot's HAL returns it (no return: ``inf``)."""
        ranges = np.array([math.inf if r is None else r for r in self.ranges_m], dtype=float)
        light = (
            None
            if self.light_bearing_rad is None
            else LightReading(
                self.light_bearing_rad,
                self.light_intensity if self.light_intensity is not None else 1.0,
            )
        )
        return SensorFrame(
            self.t_s,
            RangeScan(np.array(self.angles_rad, dtype=float), ranges),
            light,
            self.yaw_rad,
            self.position_m,
        )

    @property
    def limits(self) -> ActuatorLimits:
        return ActuatorLimits(self.steering_limit_rad, self.max_drive_force_n)


class HeardWire(Strict):
    sender: RobotId
    seq: int = Field(ge=0)
    theta_social_rad: Finite
    d_obs_m: NonNegative | None = None
    state: MotionState


class HeardFacts(NamedTuple):
    """A ``HeardWire``'s values, in-process (no validation: the values are ours)."""

    sender: int
    seq: int
    theta_social_rad: float
    d_obs_m: float | None
    state: MotionState


class TickFacts(NamedTuple):
    """A ``TickReport``'s values, in-process: what a batch run records of a tick without
    building the wire model (``TickReport.of`` builds it from these)."""

    d_obs_m: float | None
    theta_obs_rad: float | None
    light_bearing_rad: float | None
    theta_social_rad: float
    state: MotionState
    backtrack_dir: Literal[-1, 1]
    heading_error_rad: float | None
    escape_side: Literal[-1, 1] | None
    escape_for_s: float | None
    heard: tuple[HeardFacts, ...]

    @staticmethod
    def of(
        output: ControlOutput, light: LightReading | None, heard: Iterable[Envelope]
    ) -> TickFacts:
        """One tick's values from what the controller decided, the light it saw and the
        messages it used."""
        obs = output.obstacle
        err = output.heading_error_rad
        return TickFacts(
            None if obs is None else obs.d_obs_m,
            None if obs is None else obs.theta_obs_rad,
            None if light is None else light.bearing_rad,
            output.theta_social_rad,
            output.state,
            output.message.backtrack_dir,
            err if err is not None and math.isfinite(err) else None,
            output.escape_side,
            output.escape_for_s,
            tuple(
                HeardFacts(
                    m.robot_id,
                    m.seq,
                    m.state.theta_social_rad,
                    m.state.d_obs_m,
                    m.state.state,
                )
                for m in heard
            ),
        )


class TickReport(Strict):
    """What one agent tick saw and decided: the controller's fields of a run's record
    (``sim_harness.episode.record`` generates the record's schema from this model;
    ``TickFacts`` has the same fields, in the same order)."""

    d_obs_m: NonNegative | None = None
    theta_obs_rad: Finite | None = None
    light_bearing_rad: Finite | None = None
    theta_social_rad: Finite
    state: MotionState
    backtrack_dir: Literal[-1, 1] = -1
    heading_error_rad: Finite | None = None
    # Following a boundary out of a trap (coopnav.core.escape): the side (+1: the boundary
    # on the team's right) and for how long on the robot's own clock; None: not following.
    escape_side: Literal[-1, 1] | None = None
    escape_for_s: NonNegative | None = None
    heard: list[HeardWire] = Field(default_factory=list, max_length=64)

    @staticmethod
    def of(
        output: ControlOutput, light: LightReading | None, heard: Iterable[Envelope]
    ) -> TickReport:
        """One tick's report from what the controller decided, the light it saw and the
        messages it used (built without re-validation: the values are ours)."""
        values = TickFacts.of(output, light, heard)._asdict()
        values["heard"] = [HeardWire.model_construct(**h._asdict()) for h in values["heard"]]
        return TickReport.model_construct(**values)


# A tick's report as a run records it: the wire model an agent process sent, or a batch
# run's in-process facts (the same fields).
TickValues = TickReport | TickFacts


class ActMessage(Strict):
    """The agent's actuator command (what its HAL wrote, after clipping)."""

    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    robot_id: RobotId
    run: RunId
    incarnation: Incarnation
    tick: int = Field(ge=0, description="the sense tick this command answers")
    steering_rad: Finite
    drive_force_n: Finite


class ReportMessage(Strict):
    """After each tick (``.../robot/<id>/report``): what the agent did, and its bus counters.

    In lock-step mode a robot has answered a tick when its report arrives."""

    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    robot_id: RobotId
    run: RunId
    incarnation: Incarnation
    tick: int = Field(ge=0)
    report: TickReport
    bus: dict[str, int | dict[str, int]] | None = Field(
        None, description="the agent's bus counters (sent, received, dropped by reason)"
    )


class EndMessage(Strict):
    """The world server ended the run (``coopnav/v2/<team>/world/end``)."""

    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    run: RunId
    reason: Literal["reached", "time_limit", "stopped"]


class JoinMessage(Strict):
    """An agent asks for its robot's frames (``.../robot/<id>/join``), until it has one."""

    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    robot_id: RobotId
    incarnation: Incarnation


M = TypeVar("M", bound=Strict)


def decode_world(data: bytes, model: type[M]) -> M:
    """Decode and validate; raises MessageError with a drop reason."""
    if len(data) > MAX_WORLD_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_WORLD_MESSAGE_BYTES}")
    try:
        return model.model_validate_json(data)
    except ValidationError as exc:
        raise drop_reason(exc) from None


def encode_world(msg: Strict) -> bytes:
    data = msg.model_dump_json(exclude_none=True).encode()
    if len(data) > MAX_WORLD_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_WORLD_MESSAGE_BYTES}")
    return data
