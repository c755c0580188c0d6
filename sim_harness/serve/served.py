"""The robots a world server serves, and which agent answers it takes: the freshness
rules of docs/zenoh.md. Each run has a random run id carried by every message of
the run; an answer of another run, of an incarnation that did not ask, to a tick
already answered (a replay) or no longer current is dropped under its reason."""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Literal

from coopnav.hal.base import ActuatorCommand, RobotHAL, SensorFrame
from coopnav.transport import keys
from coopnav.transport.gate import int_after
from coopnav.transport.world_messages import (
    ActMessage,
    JoinMessage,
    MountingWire,
    ReportMessage,
    TickReport,
)

log = logging.getLogger("sim_harness.serve.world_server")

Mode = Literal["lockstep", "realtime"]
REALTIME_REPORT_LAG = 3  # ticks
REJOIN_LAG = 30  # ticks a robot coming back may answer late in lock-step
MAX_CANDIDATES = 4  # incarnations that asked for one robot's frames, served at once
CANDIDATE_TTL_S = 3.0  # an incarnation that asked is sent frames this long after


# An agent's messages to the server, by the last part of their key.
AGENT_MESSAGES: dict[str, type[ActMessage] | type[ReportMessage] | type[JoinMessage]] = {
    "act": ActMessage,
    "report": ReportMessage,
    "join": JoinMessage,
}


@dataclass
class Served:
    """One robot the server serves, and what its agent last did."""

    hal: RobotHAL
    mounting: MountingWire
    incarnation: int | None = None  # the agent start served
    # Incarnations that asked for frames since, newest last (-> when they last asked)
    candidates: OrderedDict[int, float] = field(default_factory=OrderedDict)
    live: bool = False  # answering: its physics follows its commands
    sent: ActuatorCommand | None = None
    act_tick: int = -1
    report: TickReport | None = None
    report_tick: int = -1
    last_answer_wall_s: float = -math.inf
    left_wall_s: float | None = None  # when its agent's presence token went
    bus: dict[str, Any] | None = None
    frame: SensorFrame | None = None  # this tick's


def answer_drop(
    s: Served, msg: ActMessage | ReportMessage, run_id: str, tick: int, mode: Mode
) -> str | None:
    """Why an agent's answer (``act`` or ``report``) for robot ``s`` must be dropped at the
    world's ``tick`` of run ``run_id``, or None to take it. An incarnation that asked
    and answers a current frame takes the robot over (``s`` changes). Where a replayed
    answer is rejected: ``replayed`` (a tick answered already), ``wrong_run``."""
    last_tick = s.act_tick if isinstance(msg, ActMessage) else s.report_tick
    if msg.run != run_id:
        return "wrong_run"  # another run's answer (a replay)
    inc = msg.incarnation
    # In lock-step a live robot answers the current tick; one coming back (a failed
    # robot, or another start of its agent) may answer one of the last
    # ``REJOIN_LAG``, since the world does not wait for it.
    if mode == "lockstep":
        current = s.live and inc == s.incarnation
        oldest = tick if current else tick - REJOIN_LAG
    else:
        oldest = tick - REALTIME_REPORT_LAG
    if msg.tick > tick:
        return "implausible"  # a tick not served yet
    if msg.tick < oldest:
        return "late"
    if inc != s.incarnation:
        if inc not in s.candidates:
            return "unverified"  # not an incarnation that asked
        # The incarnation that asked answered this run's current frame: it is live.
        del s.candidates[inc]
        if s.incarnation is not None:
            log.info("robot %d: agent incarnation %d took over", msg.robot_id, inc)
        s.incarnation = inc
        s.act_tick = s.report_tick = -1
    elif msg.tick <= last_tick:
        return "replayed"  # this tick was answered already
    return None


def has_answered(s: Served, tick: int) -> bool:
    """Both the command and the report of ``tick``: they travel on two keys, which Zenoh
    may deliver on two threads in either order."""
    return s.report_tick >= tick and s.act_tick >= tick


def why_silent(s: Served, silence: str) -> str:
    """Why robot ``s`` is failed: ``silence``, and that its agent's presence token went."""
    return f"its agent left ({silence})" if s.left_wall_s is not None else silence


def refusal(
    served: dict[int, Served], run_field: bytes, at: int, key_expr: str, data: bytes, tick: int
) -> str | None:
    """The world's cheap checks of an agent's message (coopnav.transport.gate), before
    any decoding: it is for a robot the world serves (``not_served``), and an answer
    carries this run's id (``run_field``, read from byte ``at`` on; ``wrong_run``) and a
    tick the world could take at its ``tick`` (``implausible``, ``late``: as
    ``answer_drop`` judges them), so answers that cannot be taken do not spend the
    rate limit its agent's own answers need."""
    if keys.robot_id_of(key_expr) not in served:
        return "not_served"
    if key_expr.endswith("/join"):
        return None
    if data.find(run_field, at) < 0:
        return "wrong_run"
    answered = int_after(data, b',"tick":', at)
    if answered is not None:
        if answered > tick:
            return "implausible"
        if answered < tick - REJOIN_LAG:
            return "late"
    return None
