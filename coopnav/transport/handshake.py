"""Which start of a teammate is the live one, proved without clocks.

Every agent process draws a random incarnation when it starts. A robot takes
a teammate's negotiation messages only from the incarnation it has
*verified*: that teammate's announcement (``HelloMessage`` on
``coopnav/v2/<team>/robot/<id>/hello``, signed like every message) echoes
the receiver's own current *challenge* — the receiver's incarnation and a
counter that grows within its life. The receiver's incarnation is fresh, so
an announcement that echoes it was made after the receiver started, by a
sender that was alive then; a captured announcement of an earlier life
echoes an earlier incarnation or counter and proves nothing.

- A restart is recognised the same way: a verified announcement of another
  incarnation. The receiver then forgets the old life's messages and raises
  its counter, so announcements of the old life, which echo the old
  counter, can no longer prove anything.
- ``seq`` in the announcement is the sender's last negotiation sequence
  number: messages of the verified incarnation numbered below it are
  replays, even for a receiver that has just started.
- ``seq`` also bounds what is plausible: a message numbered further beyond the
  last announced number than the sender could have counted since (at most
  ``MAX_SEQ_RATE_HZ`` a second, plus ``SEQ_SLACK``, on the receiver's clock) is
  ``implausible``, so a forger cannot take a teammate's place with a huge number
  that the teammate's own messages would never pass.
- ``bye`` in the announcement is a departure: the sender's incarnation is
  forgotten at once. A presence token that disappears is not acted on
  (anyone can declare and undeclare one); a robot that dies without a bye
  goes stale.

Nothing here reads a clock of another robot; the only clock is this
process's monotonic clock, to pace its own announcements.
"""

from __future__ import annotations

import secrets
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Annotated, Literal

from pydantic import Field

from coopnav.core.types import RobotId
from coopnav.transport.messages import PROTOCOL_VERSION, Incarnation, TeamName
from coopnav.transport.world_messages import Strict

# Echoes one announcement carries at most (one per teammate life heard lately).
MAX_ECHOES = 128
# Lives per teammate whose challenge is echoed: the verified one and the newest others.
ECHOED_LIVES = 3
HELLO_PERIOD_S = 0.5  # an announcement at least this often
HELLO_MIN_GAP_S = 0.005  # and at most this often, when a teammate's challenge changed
# The fastest a sender's message numbers can grow (a lock-step world ticks as fast as its
# agents answer), and how far beyond that a number may still be.
MAX_SEQ_RATE_HZ = 1000.0
SEQ_SLACK = 1000


def new_incarnation() -> int:
    """A random incarnation for this process start (63 bits: collisions are not a concern)."""
    return secrets.randbits(63)


class Echo(Strict):
    """A teammate's challenge, as this robot last heard it."""

    robot_id: RobotId
    incarnation: Incarnation
    challenge: int = Field(ge=0, lt=2**53)


class HelloMessage(Strict):
    """A robot's announcement: who it is now, and the challenges it has heard."""

    v: Literal[2] = PROTOCOL_VERSION
    team: TeamName
    robot_id: RobotId
    incarnation: Incarnation
    challenge: int = Field(ge=0, lt=2**53, description="grows each time a restart is verified")
    seq: int = Field(ge=0, lt=2**63, description="the sender's last negotiation message number")
    echo: Annotated[list[Echo], Field(max_length=MAX_ECHOES)] = Field(default_factory=list)
    bye: bool = False


class Handshake:
    """One robot's view of which incarnation of each teammate is live (one thread)."""

    def __init__(
        self,
        team: str,
        robot_id: int,
        incarnation: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.team = team
        self.robot_id = robot_id
        self.incarnation = incarnation
        self.challenge = 0
        # robot -> (verified incarnation, the lowest sequence number still to take)
        self.verified: dict[int, tuple[int, int]] = {}
        # (robot, incarnation) -> the highest challenge heard from that life, newest last
        self._heard: OrderedDict[tuple[int, int], int] = OrderedDict()
        self.due = True  # an announcement should go out soon (something changed)
        self._clock = clock  # this process's own, for the sequence bound only
        # robot -> (the number its verified start last announced, when it arrived here)
        self._announced: dict[int, tuple[int, float]] = {}

    def hello(self, seq: int, bye: bool = False) -> HelloMessage:
        """This robot's announcement now."""
        echoes = [
            Echo.model_construct(robot_id=r, incarnation=i, challenge=c)
            for (r, i), c in reversed(self._heard.items())
        ][:MAX_ECHOES]
        self.due = False
        return HelloMessage.model_construct(
            v=PROTOCOL_VERSION,
            team=self.team,
            robot_id=self.robot_id,
            incarnation=self.incarnation,
            challenge=self.challenge,
            seq=seq,
            echo=echoes,
            bye=bye,
        )

    def on_hello(self, h: HelloMessage) -> Literal["verified", "restart", "bye"] | None:
        """Take a teammate's announcement; what it changed, if anything."""
        rid, inc = h.robot_id, h.incarnation
        if rid == self.robot_id or h.team != self.team:
            return None
        life = (rid, inc)
        if self._heard.get(life, -1) < h.challenge:
            self._heard[life] = h.challenge
            self.due = True
        if life in self._heard:
            self._heard.move_to_end(life)
        self._forget_old_lives(rid)
        known = self.verified.get(rid)
        if h.bye:
            if known is not None and known[0] == inc:
                del self.verified[rid]
                return "bye"
            return None
        proof = next(
            (
                e
                for e in h.echo
                if e.robot_id == self.robot_id and e.incarnation == self.incarnation
            ),
            None,
        )
        if proof is None or proof.challenge != self.challenge:
            return None
        self._announced[rid] = (h.seq, self._clock())
        if known is not None and known[0] == inc:
            return None
        self.verified[rid] = (inc, h.seq)
        if known is None:
            return "verified"
        # A restart: raise the challenge, so the old life's announcements (which echo
        # the counter as it was) cannot prove the old life again.
        self.challenge += 1
        self.due = True
        return "restart"

    def _forget_old_lives(self, rid: int) -> None:
        keep = self.verified.get(rid, (None,))[0]
        lives = [life for life in self._heard if life[0] == rid and life[1] != keep]
        excess = len(lives) + (keep is not None) - ECHOED_LIVES
        for life in lives[: max(0, excess)]:  # the oldest first
            del self._heard[life]
        while len(self._heard) > MAX_ECHOES:
            self._heard.popitem(last=False)

    def admit(self, robot_id: int, incarnation: int, seq: int) -> str | None:
        """Why a teammate's negotiation message must be dropped, or ``None`` to take it."""
        known = self.verified.get(robot_id)
        if known is None or known[0] != incarnation:
            return "unverified"
        if seq < known[1]:
            return "replayed"
        said = self._announced.get(robot_id)
        if said is not None:
            since = max(0.0, self._clock() - said[1])
            if seq > said[0] + MAX_SEQ_RATE_HZ * since + SEQ_SLACK:
                return "implausible"
        return None
