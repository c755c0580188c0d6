"""The negotiation message: what a robot tells its neighbours each round.

Versioned and bounded: finite angles and times, non-negative distances, known
states, a size limit on the encoded form. One encoding on the wire: compact
UTF-8 JSON of this model (see docs/zenoh.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from coopnav.core.geometry import wrap
from coopnav.core.types import MotionState, NeighbourState

PROTOCOL_VERSION = 1
MAX_MESSAGE_BYTES = 1024

Finite = Annotated[float, Field(allow_inf_nan=False)]
TeamName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]


class MessageError(ValueError):
    """A message could not be decoded; ``reason`` is the counter it is dropped under."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Envelope:
    """A negotiation message inside a process: a robot's state with who sent it, when, where.

    Buses exchange envelopes; ``to_wire``/``from_wire`` convert to and from the
    validated wire schema ``NegotiationMessage`` at a network boundary.
    """

    team: str
    incarnation: int
    seq: int
    t_s: float
    state: NeighbourState
    position_m: tuple[float, float] | None

    @property
    def robot_id(self) -> int:
        return self.state.robot_id

    def to_wire(self) -> NegotiationMessage:
        return NegotiationMessage.from_state(
            self.state,
            team=self.team,
            incarnation=self.incarnation,
            seq=self.seq,
            t_s=self.t_s,
            position_m=self.position_m,
        )

    def encode(self) -> bytes:
        """The wire encoding of ``to_wire().encode()``, formatted directly (the hot path).

        The values are this process's own; receivers validate them against the
        schema as for any message (a non-finite number makes it malformed)."""
        st = self.state
        parts = [
            f'{{"v":{PROTOCOL_VERSION},"team":"{self.team}","robot_id":{st.robot_id},'
            f'"incarnation":{self.incarnation},"seq":{self.seq},"t_s":{self.t_s!r},'
            f'"theta_social_rad":{st.theta_social_rad!r}'
        ]
        if st.d_obs_m is not None:
            parts.append(f',"d_obs_m":{st.d_obs_m!r}')
        parts.append(f',"state":"{st.state.value}"')
        if st.backtrack_until_s != -math.inf:
            parts.append(f',"backtrack_until_s":{st.backtrack_until_s!r}')
        parts.append(
            f',"backtrack_dir":{st.backtrack_dir},"informed":{"true" if st.informed else "false"}'
        )
        if st.avoid_hops is not None:
            parts.append(f',"avoid_hops":{st.avoid_hops}')
        if self.position_m is not None:
            parts.append(f',"position_m":[{self.position_m[0]!r},{self.position_m[1]!r}]')
        parts.append("}")
        data = "".join(parts).encode()
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
        return data

    @staticmethod
    def from_wire(msg: NegotiationMessage) -> Envelope:
        return Envelope(
            msg.team, msg.incarnation, msg.seq, msg.t_s, msg.to_neighbour_state(), msg.position_m
        )


class NegotiationMessage(BaseModel):
    """The wire schema (version 1)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    v: Literal[1] = PROTOCOL_VERSION
    team: TeamName
    robot_id: int = Field(ge=0, le=1023)
    incarnation: int = Field(ge=0, lt=2**63, description="fresh per process start")
    seq: int = Field(ge=0, lt=2**63)
    t_s: Finite
    theta_social_rad: Annotated[float, Field(allow_inf_nan=False, ge=-10.0, le=10.0)]
    d_obs_m: Annotated[float, Field(allow_inf_nan=False, ge=0.0, le=1000.0)] | None = None
    state: MotionState = MotionState.FORWARD
    backtrack_until_s: Finite | None = None
    backtrack_dir: Literal[-1, 1] = -1
    informed: bool = False
    avoid_hops: int | None = Field(None, ge=0, le=64)
    position_m: tuple[Finite, Finite] | None = None

    def to_neighbour_state(self) -> NeighbourState:
        return NeighbourState(
            robot_id=self.robot_id,
            # Wrap only when needed: wrapping an angle already in range can move
            # its last bit, and a decoded message must equal what was sent.
            theta_social_rad=(
                self.theta_social_rad
                if -math.pi <= self.theta_social_rad < math.pi
                else wrap(self.theta_social_rad)
            ),
            d_obs_m=self.d_obs_m,
            state=self.state,
            backtrack_until_s=(
                self.backtrack_until_s if self.backtrack_until_s is not None else -math.inf
            ),
            backtrack_dir=self.backtrack_dir,
            informed=self.informed,
            avoid_hops=self.avoid_hops,
        )

    @classmethod
    def from_state(
        cls,
        state: NeighbourState,
        *,
        team: str,
        incarnation: int,
        seq: int,
        t_s: float,
        position_m: tuple[float, float] | None,
    ) -> NegotiationMessage:
        until = state.backtrack_until_s
        return cls.model_construct(
            v=PROTOCOL_VERSION,
            team=team,
            robot_id=state.robot_id,
            incarnation=incarnation,
            seq=seq,
            t_s=t_s,
            theta_social_rad=state.theta_social_rad,
            d_obs_m=state.d_obs_m,
            state=state.state,
            backtrack_until_s=until if math.isfinite(until) else None,
            backtrack_dir=state.backtrack_dir,
            informed=state.informed,
            avoid_hops=state.avoid_hops,
            position_m=position_m,
        )

    def encode(self) -> bytes:
        data = self.model_dump_json(exclude_none=True).encode()
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
        return data


def decode(data: bytes) -> NegotiationMessage:
    """Decode and validate; raises MessageError with a counter name as ``reason``."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        return NegotiationMessage.model_validate_json(data)
    except ValidationError as exc:
        locs = {str(e["loc"][0]) for e in exc.errors() if e["loc"]}
        if "v" in locs:
            raise MessageError("wrong_version", str(exc.errors()[0]["msg"])) from None
        kinds = {e["type"] for e in exc.errors()}
        if "finite_number" in kinds:
            raise MessageError("non_finite", "a number is not finite") from None
        raise MessageError("malformed", exc.errors()[0]["msg"]) from None
