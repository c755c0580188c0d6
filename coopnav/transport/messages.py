"""The negotiation message: what a robot tells its neighbours each round.

Versioned and bounded: finite angles and durations, non-negative distances,
known states, a size limit on the encoded form. One encoding on the wire:
compact UTF-8 JSON of ``WireMessage`` (see docs/zenoh.md).

Nothing in it is a time for the receiver to compare with its own clock: a
backtrack episode travels as its remaining duration, and a receiver judges a
message's age by when it received it. ``t_s`` is the sender's own clock, for
its records and its own pacing only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, ClassVar, Literal

from pydantic import ConfigDict, Field, TypeAdapter, ValidationError
from typing_extensions import TypedDict

from coopnav.core.types import NeighbourState

# The key layout and the world messages: 2 binds every world message to its run and
# each agent's stream to its announced incarnation (docs/zenoh.md, freshness).
PROTOCOL_VERSION = 2
# The negotiation message's version: 2 sent episodes as remaining durations (1 sent
# absolute end times, which only a shared clock made meaningful); 3 bounds positions
# and takes a sender's messages only from an incarnation its announcement proved live.
MESSAGE_VERSION = 3
MAX_MESSAGE_BYTES = 1024
# Positions on the wire lie within this many metres of the origin: far beyond any
# arena, and small enough that distances between them are ordinary numbers.
MAX_POSITION_M = 10_000.0

Finite = Annotated[float, Field(allow_inf_nan=False)]
Coordinate = Annotated[float, Field(allow_inf_nan=False, ge=-MAX_POSITION_M, le=MAX_POSITION_M)]
Incarnation = Annotated[
    int, Field(ge=0, lt=2**63, description="drawn at random at each process start")
]
TeamName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_\-]+$")]


class MessageError(ValueError):
    """A message could not be decoded; ``reason`` is the counter it is dropped under."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Envelope:
    """A negotiation message: a robot's state with who sent it, when and where.

    Buses exchange envelopes. On the network an envelope travels inside the
    versioned wire message ``{"v": 3, "msg": <envelope>}`` (``encode``,
    ``decode``); the bounds in the annotations, and those of
    ``NeighbourState``, are checked when a message is decoded.
    """

    __pydantic_config__: ClassVar[ConfigDict] = ConfigDict(extra="forbid")

    team: TeamName
    incarnation: Incarnation
    seq: Annotated[int, Field(ge=0, lt=2**63)]
    t_s: Finite  # the sender's clock, never compared with the receiver's
    state: NeighbourState
    position_m: tuple[Coordinate, Coordinate] | None = None

    @property
    def robot_id(self) -> int:
        return self.state.robot_id

    def encode(self) -> bytes:
        """The wire message: compact JSON, optional fields left out when unset.

        The values are this process's own; receivers validate them as for any
        message (a non-finite number makes it ``non_finite``)."""
        st = self.state
        parts = [
            f'{{"v":{MESSAGE_VERSION},"msg":{{"team":"{self.team}",'
            f'"incarnation":{self.incarnation},"seq":{self.seq},"t_s":{self.t_s!r},'
            f'"state":{{"robot_id":{st.robot_id},"theta_social_rad":{st.theta_social_rad!r}'
        ]
        if st.d_obs_m is not None:
            parts.append(f',"d_obs_m":{st.d_obs_m!r}')
        parts.append(f',"state":"{st.state.value}"')
        if st.backtrack_remaining_s != 0.0:
            parts.append(f',"backtrack_remaining_s":{st.backtrack_remaining_s!r}')
        parts.append(f',"backtrack_dir":{st.backtrack_dir},"episode_gen":{st.episode_gen}')
        if st.episode_origin is not None:
            parts.append(f',"episode_origin":{st.episode_origin}')
        parts.append(f',"informed":{"true" if st.informed else "false"}')
        if st.avoid_hops is not None:
            parts.append(f',"avoid_hops":{st.avoid_hops}')
        if st.blind_hops is not None:
            parts.append(f',"blind_hops":{st.blind_hops}')
        if st.halt_hops is not None:
            parts.append(f',"halt_hops":{st.halt_hops}')
        if st.escape_origin is not None:
            parts.append(
                f',"escape_gen":{st.escape_gen},"escape_origin":{st.escape_origin},'
                f'"escape_side":{st.escape_side},"escape_remaining_s":{st.escape_remaining_s!r}'
            )
        if self.position_m is None:
            parts.append("}}}")
        else:
            parts.append(f'}},"position_m":[{self.position_m[0]!r},{self.position_m[1]!r}]}}}}')
        data = "".join(parts).encode()
        if len(data) > MAX_MESSAGE_BYTES:
            raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
        return data


class WireMessage(TypedDict):
    """The negotiation message on the wire (version 3): the version, then the envelope."""

    __pydantic_config__ = ConfigDict(extra="forbid")  # type: ignore[misc]

    v: Literal[3]
    msg: Envelope


# Validates the JSON straight into the envelope and its NeighbourState (no
# intermediate model): this runs for every message a robot receives.
WIRE = TypeAdapter(WireMessage)


def drop_reason(exc: ValidationError) -> MessageError:
    """A message that does not validate, as the drop it is: ``wrong_version`` (its version
    field), ``non_finite`` (a NaN or an infinity), else ``malformed``."""
    errors = exc.errors()
    if any(e["loc"] and e["loc"][0] == "v" for e in errors):
        return MessageError("wrong_version", str(errors[0]["msg"]))
    if any(e["type"] == "finite_number" for e in errors):
        return MessageError("non_finite", "a number is not finite")
    return MessageError("malformed", str(errors[0]["msg"]))


def decode(data: bytes) -> Envelope:
    """Decode and validate; raises MessageError with a counter name as ``reason``."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        return WIRE.validate_json(data)["msg"]
    except ValidationError as exc:
        raise drop_reason(exc) from None
