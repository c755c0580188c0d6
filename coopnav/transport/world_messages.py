"""World server ↔ agent messages, for robots whose physics a world server owns.

``SenseMessage`` (``coopnav/v1/<team>/robot/<id>/sense``): one tick's sensor
frame of one robot, with what an agent needs to set itself up (its mounting
on the payload and its actuator limits). ``ActMessage``
(``.../robot/<id>/act``): the agent's command for that tick, with a report of
what its controller did, which the world server records exactly as a batch
run does. Same encoding and authentication as the negotiation messages.
"""

from __future__ import annotations

from typing import Annotated, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from coopnav.core.types import MotionState
from coopnav.transport.messages import PROTOCOL_VERSION, Finite, MessageError, TeamName

MAX_WORLD_MESSAGE_BYTES = 16384

NonNegative = Annotated[float, Field(allow_inf_nan=False, ge=0.0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MountingWire(_Strict):
    x_m: Finite
    y_m: Finite
    half_length_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    yaw_rad: Finite = 0.0
    half_width_m: Annotated[float, Field(allow_inf_nan=False, gt=0.0)] | None = None


class SenseMessage(_Strict):
    v: Literal[1] = PROTOCOL_VERSION
    team: TeamName
    robot_id: int = Field(ge=0, le=1023)
    tick: int = Field(ge=0)
    t_s: Finite
    yaw_rad: Finite
    position_m: tuple[Finite, Finite] | None = None
    angles_rad: list[Finite] = Field(max_length=720)
    ranges_m: list[NonNegative | None] = Field(
        max_length=720, description="None: no return (nothing within reach, or an unusable reading)"
    )
    light_bearing_rad: Finite | None = None
    light_intensity: NonNegative | None = None
    mounting: MountingWire
    team_size: int | None = Field(None, ge=1, le=1024)
    steering_limit_rad: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]
    max_drive_force_n: Annotated[float, Field(allow_inf_nan=False, gt=0.0)]


class HeardWire(_Strict):
    sender: int = Field(ge=0, le=1023)
    seq: int = Field(ge=0)
    theta_social_rad: Finite
    d_obs_m: NonNegative | None = None
    state: MotionState


class TickReport(_Strict):
    """What one agent tick saw and decided (the fields of a batch run's record)."""

    d_obs_m: NonNegative | None = None
    theta_obs_rad: Finite | None = None
    light_bearing_rad: Finite | None = None
    theta_social_rad: Finite
    state: MotionState
    backtrack_dir: Literal[-1, 1] = -1
    heading_error_rad: Finite | None = None
    heard: list[HeardWire] = Field(default_factory=list, max_length=64)


class ActMessage(_Strict):
    """The agent's actuator command (what its HAL wrote, after clipping)."""

    v: Literal[1] = PROTOCOL_VERSION
    team: TeamName
    robot_id: int = Field(ge=0, le=1023)
    incarnation: int = Field(ge=0, lt=2**63)
    tick: int = Field(ge=0, description="the sense tick this command answers")
    steering_rad: Finite
    drive_force_n: Finite


class ReportMessage(_Strict):
    """After each tick (``.../robot/<id>/report``): what the agent did, and its bus counters.

    In lock-step mode a robot has answered a tick when its report arrives."""

    v: Literal[1] = PROTOCOL_VERSION
    team: TeamName
    robot_id: int = Field(ge=0, le=1023)
    incarnation: int = Field(ge=0, lt=2**63)
    tick: int = Field(ge=0)
    report: TickReport
    bus: dict[str, int | dict[str, int]] | None = Field(
        None, description="the agent's bus counters (sent, received, dropped by reason)"
    )


class EndMessage(_Strict):
    """The world server ended the run (``coopnav/v1/<team>/world/end``)."""

    v: Literal[1] = PROTOCOL_VERSION
    team: TeamName
    reason: Literal["reached", "time_limit", "stopped"]


M = TypeVar("M", bound=_Strict)


def decode_world(data: bytes, model: type[M]) -> M:
    """Decode and validate; raises MessageError with a drop reason."""
    if len(data) > MAX_WORLD_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_WORLD_MESSAGE_BYTES}")
    try:
        return model.model_validate_json(data)
    except ValidationError as exc:
        errs = exc.errors()
        if any(e["loc"] and e["loc"][0] == "v" for e in errs):
            raise MessageError("wrong_version", str(errs[0]["msg"])) from None
        if any(e["type"] == "finite_number" for e in errs):
            raise MessageError("non_finite", "a number is not finite") from None
        raise MessageError("malformed", str(errs[0]["msg"])) from None


def encode_world(msg: _Strict) -> bytes:
    data = msg.model_dump_json(exclude_none=True).encode()
    if len(data) > MAX_WORLD_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_WORLD_MESSAGE_BYTES}")
    return data
