"""The neighbour bus: each robot's endpoint for publishing and hearing negotiation messages.

Every implementation shares the selection rule (``NeighbourSelector``): a
robot hears at most ``max_neighbours`` robots within ``comm_range_m``,
nearest first by the positions the messages carry, none received longer than
``stale_after_s`` ago; messages of other teams are dropped. Drops are
counted, never raised.

Times are the receiver's own: a message is stamped with the receiver's clock
when the bus takes it (``offer``), its age is judged by that stamp, and a
backtrack episode's remaining duration is counted down from it. The sender's
``t_s`` is never compared with the receiver's clock.
"""

from __future__ import annotations

import abc
import dataclasses
import logging
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from coopnav.core.types import NeighbourState
from coopnav.transport.messages import Envelope

log = logging.getLogger(__name__)


class BusConfig(BaseModel):
    """Who a robot listens to."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    comm_range_m: float = Field(3.0, gt=0.0, description="neighbours farther away are not heard")
    max_neighbours: int = Field(2, ge=0, le=16)
    stale_after_s: float = Field(
        0.5,
        gt=0.0,
        description="a neighbour not heard from this long (receiver's clock) is dropped",
    )
    beacon_period_s: float = Field(
        0.1,
        ge=0.0,
        description="Zenoh: each robot also publishes its message on its beacon key at most "
        "this often; every robot hears the beacons and subscribes to the full-rate messages of "
        "only the robots it may use (its neighbours and the next nearest). 0: every robot "
        "receives every robot's full-rate messages",
    )
    rate_limit_hz: float = Field(
        1000.0,
        gt=0.0,
        description="Zenoh: at most this many messages a second (bursts of a fifth of a "
        "second's worth: 200 at 1000) are taken "
        "from one key (one sender), after the cheap checks; the rest are rate_limited. "
        "coopnav-agent takes this times negotiation.rounds: a teammate publishes that "
        "many messages a control period",
    )
    decode_budget: int = Field(
        256,
        ge=1,
        description="Zenoh: at most this many received messages are decoded per control "
        "tick, the newest; older ones are dropped as over_budget",
    )
    selection: Literal["nearest", "ring"] = Field(
        "ring",
        description="nearest: the nearest robots first; ring: the nearest robot on each side "
        "around the team's centre first (keeps a rigid team's communication graph connected "
        "with two neighbours), then the nearest others. Agents and the simulation set it "
        "from the controller's negotiation.neighbour_selection",
    )

    @model_validator(mode="after")
    def _beacons_keep_neighbours_current(self) -> BusConfig:
        if self.beacon_period_s >= self.stale_after_s:
            raise ValueError(
                f"beacon_period_s ({self.beacon_period_s:g}) must be shorter than "
                f"stale_after_s ({self.stale_after_s:g}): a robot heard only by its beacon "
                "would go stale between beacons"
            )
        return self


@dataclass
class BusStats:
    sent: int = 0
    received: int = 0
    beacons: int = 0  # of the received, those taken from a beacon (not at full rate)
    dropped: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, object]:
        return {
            "sent": self.sent,
            "received": self.received,
            "beacons": self.beacons,
            "dropped": dict(self.dropped),
        }


class NeighbourSelector:
    """Latest message per robot; picks the neighbours one robot hears."""

    def __init__(self, robot_id: int, team: str, cfg: BusConfig, stats: BusStats) -> None:
        self.robot_id = robot_id
        self.team = team
        self.cfg = cfg
        self.stats = stats
        self.latest: dict[int, Envelope] = {}
        self.received_s: dict[int, float] = {}  # when each latest was taken (receiver's clock)
        # True where each message may arrive twice (on its state key and as a
        # beacon): the second copy is ignored, not counted as out of order, and so is
        # an older message on one path after a newer one on the other (the two keys
        # are not ordered with each other).
        self.copies = False
        self._latest_was_copy: dict[int, bool] = {}

    def offer(self, msg: Envelope, now_s: float, copy: bool = False) -> bool:
        """Keep ``msg``, received at ``now_s`` (this robot's clock), if it is for this
        team, from another robot, and newer.

        ``copy``: the message may be a second copy of one already taken (a
        beacon); one not newer is then ignored rather than counted as a drop."""
        if msg.team != self.team:
            self.stats.dropped["foreign_team"] += 1
            return False
        rid = msg.state.robot_id
        if rid == self.robot_id:
            return False
        prev = self.latest.get(rid)
        # Another incarnation is another start of the robot's agent, taken as its
        # restart: over Zenoh only the incarnation the handshake verified gets here
        # (``coopnav.transport.handshake``), so an earlier start's messages do not.
        if prev is not None and msg.incarnation == prev.incarnation and msg.seq <= prev.seq:
            other_path = self.copies and self._latest_was_copy.get(rid, False) != copy
            if not (copy or other_path or (self.copies and msg.seq == prev.seq)):
                self.stats.dropped["out_of_order"] += 1
            return False
        self.latest[rid] = msg
        self.received_s[rid] = now_s
        self._latest_was_copy[rid] = copy
        self.stats.received += 1
        if copy:
            self.stats.beacons += 1
        return True

    def forget(self, robot_id: int) -> None:
        """Drop what was heard from ``robot_id`` (its agent restarted)."""
        self.latest.pop(robot_id, None)
        self.received_s.pop(robot_id, None)

    def depart(self, robot_id: int, incarnation: int) -> None:
        """The robot's agent ``incarnation`` left (it said so)."""
        prev = self.latest.get(robot_id)
        if prev is not None and prev.incarnation == incarnation:
            del self.latest[robot_id]
            del self.received_s[robot_id]
            self.stats.dropped["departed"] += 1

    def select(
        self,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> list[tuple[float, Envelope]]:
        """(distance, message) of the heard neighbours, nearest first, as of ``now_s``
        (this robot's clock): a backtrack episode's remaining duration is what is left
        of it now, counted from when the message was received.

        With ``selection = "ring"`` and the team's centre known, the nearest
        robot counter-clockwise and the nearest clockwise around the centre
        are taken first.
        """
        heard = []
        stale = None
        stale_after_s = self.cfg.stale_after_s
        range_m = self.cfg.comm_range_m
        received = self.received_s
        for rid, msg in self.latest.items():
            age = now_s - received[rid]
            if age > stale_after_s:
                if stale is None:
                    stale = []
                stale.append(rid)
                continue
            pos = msg.position_m
            if position_m is not None and pos is not None:
                d = math.hypot(pos[0] - position_m[0], pos[1] - position_m[1])
                if d > range_m:
                    continue
            else:
                d = math.inf  # no positions: heard, ordered last (by id)
            heard.append((d, rid, msg))
        if stale is not None:
            for rid in stale:
                del self.latest[rid]
                del received[rid]
            self.stats.dropped["stale"] += len(stale)
        # By distance, then id (ids are unique, so the messages are never compared).
        heard.sort()
        limit = self.cfg.max_neighbours
        if (
            self.cfg.selection == "ring"
            and centre_m is not None
            and position_m is not None
            and len(heard) > limit  # with no more than the limit, all are chosen
        ):
            heard = _ring_first(heard, position_m, centre_m, limit)
        # Only the chosen are counted down (the order does not depend on it).
        chosen = []
        for d, rid, msg in heard[:limit]:
            age = now_s - received[rid]
            if age > 0.0 and msg.state.backtrack_remaining_s > 0.0:
                msg = _aged(msg, age)
            chosen.append((d, msg))
        return chosen


def _aged(msg: Envelope, age_s: float) -> Envelope:
    """``msg`` with its backtrack episode counted down by ``age_s``."""
    left = max(0.0, msg.state.backtrack_remaining_s - age_s)
    return dataclasses.replace(
        msg, state=dataclasses.replace(msg.state, backtrack_remaining_s=left)
    )


def _ring_first(
    heard: list[tuple[float, int, Envelope]],
    position_m: tuple[float, float],
    centre_m: tuple[float, float],
    limit: int,
) -> list[tuple[float, int, Envelope]]:
    """The ``limit`` chosen of ``heard`` (nearest first): the angularly nearest robot on
    each side around the centre, then the nearest others; in ``heard``'s order."""
    cx, cy = centre_m
    a0 = math.atan2(position_m[1] - cy, position_m[0] - cx)
    best: dict[bool, tuple[float, int]] = {}
    atan2, remainder, turn = math.atan2, math.remainder, 2.0 * math.pi
    for k, (_d, _rid, msg) in enumerate(heard):
        pos = msg.position_m
        if pos is None:
            continue
        da = remainder(atan2(pos[1] - cy, pos[0] - cx) - a0, turn)
        side = da > 0.0
        off = abs(da)
        if side not in best or off < best[side][0]:
            best[side] = (off, k)
    first = sorted(k for _, k in best.values())[:limit]
    taken = set(first)
    for k in range(len(heard)):
        if len(taken) >= limit:
            break
        taken.add(k)
    return [heard[k] for k in sorted(taken)]


class NeighbourBus(abc.ABC):
    """One robot's endpoint."""

    robot_id: int
    stats: BusStats

    @abc.abstractmethod
    def publish(self, msg: Envelope) -> None:
        """Send this robot's message to whoever can hear it."""

    @abc.abstractmethod
    def heard(
        self,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> list[Envelope]:
        """The neighbours' latest messages this robot uses now, nearest first.

        ``centre_m`` is the team's centre as this robot estimates it (used by
        ring selection)."""

    def await_round(self, heard: Sequence[Envelope], timeout_s: float) -> bool:
        """Wait until every robot in ``heard`` has sent its next message, or ``timeout_s``
        passed (a relay round, ``negotiation.rounds``); whether all did. This default
        waits for nothing: a bus whose caller steps the network between rounds (the
        in-memory one) has delivered them by the next ``heard``."""
        return True

    def teammates_heard(self) -> int | None:
        """How many other robots of the team this robot has a current message from
        (in range or not), as of the last ``heard()``; None if this bus cannot tell."""
        return None

    def subscribed(self) -> list[int] | None:
        """The robots whose full-rate messages this bus receives now (None: everyone's)."""
        return None

    def neighbours(
        self,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> list[NeighbourState]:
        return [m.state for m in self.heard(position_m, now_s, centre_m)]

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources."""

    def __enter__(self) -> NeighbourBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
