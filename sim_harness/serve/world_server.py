"""The world server: owns a team's pybullet world and serves each robot to its agent process.

Agents (``coopnav-agent --hal sim``) find their world by team name and robot
number over Zenoh (docs/zenoh.md). Each tick the server sends every served robot
its sensor frame (the same sim HAL and sensor noise a batch run uses), applies the
commands that come back, and records and reports the run as ``coopnav-sim run`` does.

Modes:

- lock-step: the world steps when every live agent has answered the current tick (its
  report arrived) or ``deadline_s`` of wall time passes. An agent that misses the
  deadline is *late*, counted in ``late_ticks``: the world waits for it
  (``late="wait"``, the default: simulated time does not pass, so a loaded machine
  runs the same run) or steps with its last command (``late="last"``). An agent silent
  for longer than ``gone_after_s`` is *gone*: a failed robot (no steering, no drive,
  wheels drag) until it answers again (``failed``: the robots that did not come back).
- real-time: the world steps at ``rate`` × real time whatever the agents do; commands
  apply as they arrive; an agent silent for ``silent_after_s`` is a failed robot until
  it answers again.

Freshness (docs/zenoh.md): each run has a random run id, carried by every message of the
run. An agent asks for its robot's frames with its incarnation (``JoinMessage``); the
server addresses that robot's frames to the incarnation it serves and to those that
asked since (the last ``MAX_CANDIDATES``; frames go to those that asked within
``CANDIDATE_TTL_S``), and an asking incarnation is served from its first answer of this
run to a current tick (an answer to a frame of this run addressed to it proves it live,
however long it took). Answers of another run, of an incarnation not asked for, to a
tick already answered or no longer current, are dropped and counted. A presence token
that goes is not acted on by itself (anyone may undeclare one): it names the reason when
the robot then misses its deadline or falls silent.

All Zenoh callbacks only queue; pybullet is touched by the server's thread.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import zenoh

from coopnav.hal.base import ActuatorCommand, HalError
from coopnav.pacing import Pacer
from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.gate import Gate, world_prefix
from coopnav.transport.messages import PROTOCOL_VERSION, MessageError
from coopnav.transport.receive import check_origin
from coopnav.transport.world_messages import (
    MAX_WORLD_MESSAGE_BYTES,
    ActMessage,
    EndMessage,
    JoinMessage,
    MountingWire,
    ReportMessage,
    SenseMessage,
    TickReport,
    decode_world,
    encode_world,
    new_run_id,
)
from coopnav.transport.zenoh_session import undeclare_all
from sim_harness.episode.run import robot_hal, run_loop
from sim_harness.episode.spec import RunSpec
from sim_harness.serve.served import (
    AGENT_MESSAGES,
    CANDIDATE_TTL_S,
    MAX_CANDIDATES,
    REALTIME_REPORT_LAG,
    Mode,
    Served,
    answer_drop,
    has_answered,
    refusal,
    why_silent,
)
from sim_harness.world.physics import World

log = logging.getLogger(__name__)

END_GRACE_S = 0.3
# Lock-step: an agent silent this long (wall time) is gone, its robot failed.
GONE_AFTER_S = 2.0
Late = Literal["wait", "last"]


class WorldServer:
    def __init__(
        self,
        spec: RunSpec,
        team: str,
        session: zenoh.Session,
        *,
        mode: Mode = "lockstep",
        key: TeamKey | None = None,
        deadline_s: float = 0.5,
        join_timeout_s: float = 30.0,
        rate: float = 1.0,
        silent_after_s: float = 0.5,
        late: Late = "wait",
        gone_after_s: float = GONE_AFTER_S,
    ) -> None:
        if deadline_s <= 0 or join_timeout_s < 0 or rate <= 0 or silent_after_s <= 0:
            raise ValueError(
                "deadline, rate and silence timeout must be positive, join timeout >= 0"
            )
        if gone_after_s < deadline_s:
            raise ValueError(
                f"the gone grace ({gone_after_s:g} s) must be at least the deadline "
                f"({deadline_s:g} s)"
            )
        if late not in ("wait", "last"):
            raise ValueError(f"late must be 'wait' or 'last', got {late!r}")
        self.spec = spec
        self.team = team
        self.session = session
        self.mode = mode
        self.key = key
        self.deadline_s = deadline_s
        self.join_timeout_s = join_timeout_s
        self.rate = rate
        self.silent_after_s = silent_after_s
        self.late = late
        self.gone_after_s = gone_after_s
        # Ticks each robot's agent answered after the deadline, or not at all (lock-step).
        self.late_ticks: Counter[int] = Counter()
        self.dropped: Counter[str] = Counter()
        self.events: list[str] = []  # who joined, failed, answered again, and when
        self.faults: list[str] = []
        self._inbox: deque[tuple[str, Any]] = deque()
        self._cv = threading.Condition()
        self.tick = -1
        self.run_id = new_run_id()
        self._run_field = b',"run":"%s",' % self.run_id.encode()
        self._gate = Gate(key, MAX_WORLD_MESSAGE_BYTES, world_prefix(PROTOCOL_VERSION, team),
                          refuse=self._refuse)  # fmt: skip
        self.served: dict[int, Served] = {}
        self.dead: set[int] = set()
        self._entities: list[Any] = []

    # -- Zenoh threads: decode, check and queue ----------------------------
    def _queue(self, kind: str, item: Any) -> None:
        with self._cv:
            self._inbox.append((kind, item))
            self._cv.notify_all()

    def _refuse(self, key_expr: str, data: bytes) -> str | None:
        at = len(self._gate.prefix)
        return refusal(self.served, self._run_field, at, key_expr, data, self.tick)

    def _on_agent_message(self, sample: zenoh.Sample) -> None:
        """An agent's ``act``, ``report`` or ``join``: checked, decoded and queued."""
        key_expr = str(sample.key_expr)
        kind = key_expr.rsplit("/", 1)[-1]
        model = AGENT_MESSAGES.get(kind)
        if model is None:
            return  # not a key the server subscribed to for this
        data = self._gate.admit(key_expr, sample.payload.to_bytes())
        if data is None:
            return
        try:
            msg = decode_world(data, model)
            check_origin(msg.team, msg.robot_id, self.team, keys.robot_id_of(key_expr))
        except MessageError as exc:
            self._queue("drop", exc.reason)
            return
        self._queue(kind, msg)

    def _on_presence(self, sample: zenoh.Sample) -> None:
        who = keys.presence_of(str(sample.key_expr))
        if who is None:
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            self._queue("gone", who)

    # -- the server's thread ----------------------------------------------
    def _revive(self, k: int, inc: int) -> None:
        s = self.served[k]
        if not s.live:
            s.live = True
            self.world.io.failed.discard(k)
            self.dead.discard(k)
            self.events.append(f"t={self.world.t_s:.2f}s robot {k} answering (agent {inc})")
            log.info("robot %d answering (agent incarnation %d)", k, inc)

    def _fail(self, k: int, why: str) -> None:
        s = self.served[k]
        if s.live:
            s.live = False
            s.sent = None
            self.world.io.fail(k)
            self.dead.add(k)
            self.events.append(f"t={self.world.t_s:.2f}s robot {k} failed: {why}")
            self.faults.append(f"robot {k} at t={self.world.t_s:.2f}s: {why}")
            log.warning("robot %d is a failed robot: %s", k, why)

    def _take(self, msg: ActMessage | ReportMessage) -> Served | None:
        """The served robot ``msg`` answers for, or ``None`` with the drop counted."""
        s = self.served.get(msg.robot_id)
        why = "not_served" if s is None else answer_drop(s, msg, self.run_id, self.tick, self.mode)
        if why is not None:
            self.dropped[why] += 1
            return None
        return s

    def _drain(self) -> None:
        """Apply what is queued now (a flood that keeps the queue full cannot hold it)."""
        self.dropped.update(self._gate.take())
        for _ in range(len(self._inbox)):
            with self._cv:
                if not self._inbox:
                    return
                kind, item = self._inbox.popleft()
            if kind == "drop":
                self.dropped[item] += 1
            elif kind == "gone":
                k, inc = item
                s = self.served.get(k)
                if s is not None and inc == s.incarnation:
                    s.left_wall_s = time.monotonic()
            elif kind == "join":
                self._take_join(item)
            elif kind == "act":
                s = self._take(item)
                if s is None:
                    continue
                s.act_tick = item.tick
                self._revive(item.robot_id, item.incarnation)
                try:
                    s.sent = s.hal.write(ActuatorCommand(item.steering_rad, item.drive_force_n))
                except HalError as exc:
                    log.error("robot %d: command not applied: %s", item.robot_id, exc)
                s.last_answer_wall_s = time.monotonic()
                s.left_wall_s = None
            else:  # report
                s = self._take(item)
                if s is None:
                    continue
                s.report, s.report_tick, s.bus = item.report, item.tick, item.bus
                s.last_answer_wall_s = time.monotonic()
                s.left_wall_s = None

    def _take_join(self, msg: JoinMessage) -> None:
        s = self.served.get(msg.robot_id)
        if s is None:
            self.dropped["not_served"] += 1
            return
        inc = msg.incarnation
        if inc == s.incarnation:
            return
        fresh = inc not in s.candidates
        s.candidates[inc] = time.monotonic()
        s.candidates.move_to_end(inc)
        while len(s.candidates) > MAX_CANDIDATES:
            s.candidates.popitem(last=False)
        if fresh and s.frame is not None:
            self._send_frame(msg.robot_id, s, inc)  # this tick's frame, not the next one's

    def _publish_frames(self, read: bool = True) -> None:
        """This tick's frame of every served robot, to each incarnation it is for
        (``read``: read it from the HAL; else send the one read already)."""
        now = time.monotonic()
        for k, s in self.served.items():
            if read or s.frame is None:
                s.frame = s.hal.read()
            asking = [inc for inc, asked in s.candidates.items() if now - asked <= CANDIDATE_TTL_S]
            for inc in ([] if s.incarnation is None else [s.incarnation]) + asking:
                self._send_frame(k, s, inc)

    def _send_frame(self, k: int, s: Served, to: int) -> None:
        assert s.frame is not None
        msg = SenseMessage.of_frame(
            s.frame,
            team=self.team,
            robot_id=k,
            run=self.run_id,
            to=to,
            tick=self.tick,
            mounting=s.mounting,
            team_size=self.spec.robots,
            limits=s.hal.limits,
            range_reach_m=s.hal.range_reach_m,
        )
        block = self.mode == "lockstep" and s.live  # waits for room: docs/zenoh.md
        self._put(keys.sense_key(self.team, k), encode_world(msg), block)

    def _put(self, key_expr: str, data: bytes, block: bool = True) -> None:
        """Sealed; ``block``: wait for room in Zenoh's send queue, else drop when full."""
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.session.put(key_expr, seal(self.key, key_expr, data), congestion_control=cc)

    def _wait(self, until_wall_s: float, done: Callable[[], bool]) -> None:
        """Apply what arrives until ``done()`` or the wall clock reaches ``until_wall_s``."""
        while True:
            self._drain()
            if done():
                return
            left = until_wall_s - time.monotonic()
            if left <= 0:
                return
            with self._cv:
                if not self._inbox:
                    self._cv.wait(timeout=left)

    def _answered(self) -> bool:
        return all(has_answered(s, self.tick) for s in self.served.values() if s.live)

    def _records(self) -> dict[int, tuple[TickReport, ActuatorCommand]]:
        """What each live robot's agent did for this tick. In real time an agent may
        answer a tick or two late; its latest report stands for the tick meanwhile."""
        oldest = self.tick if self.mode == "lockstep" else self.tick - REALTIME_REPORT_LAG
        return {
            k: (s.report, s.sent)
            for k, s in self.served.items()
            if s.live and s.report is not None and s.sent is not None and s.report_tick >= oldest
        }

    def _join(self) -> None:
        """Tick 0: offer every robot its first frame until all have answered or time is up."""
        self.tick = 0
        end = time.monotonic() + self.join_timeout_s
        # Every robot, live or not yet: a robot is live from its command, and on its report
        # alone the world would step with that robot failed for the first tick.
        everyone = lambda: all(has_answered(s, 0) for s in self.served.values())  # noqa: E731
        first = True
        while True:
            self._publish_frames(read=first)
            first = False
            self._wait(min(end, time.monotonic() + 0.2), everyone)
            if everyone() or time.monotonic() >= end:
                break
        missing = sorted(k for k, s in self.served.items() if not s.live)
        if missing:
            log.warning(
                "no agent answered for robots %s within %.0f s; they start as failed robots",
                missing,
                self.join_timeout_s,
            )
            self.events.append(f"robots {missing} had no agent at the start")
            self.faults.append(f"robots {missing}: no agent at the start")

    # -- the run loop's driver (sim_harness.episode.run.TeamDriver) ------------------
    def begin(self, world: World, failed: list[int]) -> None:
        """Serve every robot that is not failed from the start; wait for the agents."""
        spec = self.spec
        self.world = world
        self.dead = set(range(spec.robots))
        self.served = {}
        for k, place in enumerate(world.layout.places):
            world.io.fail(k)  # until its agent answers
            if k in failed:
                continue
            hal = robot_hal(spec, world, k)
            hal.configure()
            hal.activate()
            self.served[k] = Served(hal, MountingWire.of(place.mounting))
        team, s = self.team, self.session
        self._entities = [
            s.liveliness().declare_token(keys.world_presence_key(team)),
            s.declare_subscriber(keys.act_wildcard(team), self._on_agent_message),
            s.declare_subscriber(keys.report_wildcard(team), self._on_agent_message),
            s.declare_subscriber(keys.join_wildcard(team), self._on_agent_message),
            s.liveliness().declare_subscriber(
                keys.agent_presence_wildcard(team), self._on_presence, history=True
            ),
        ]
        self._join()
        self._pacer = Pacer(1.0 / (spec.physics.control_hz * self.rate))
        self._first = True

    def commands(self, world: World) -> dict[int, tuple[TickReport, ActuatorCommand]]:
        """Serve this tick's frames (tick 0's went out while joining) and apply the
        commands that come back: until every live agent answered or the deadline
        (lock-step), or until the wall clock's next period (real time)."""
        if not self._first:
            self.tick += 1
            self._publish_frames()
        self._first = False
        if self.mode == "lockstep":
            self._lockstep_wait()
        else:
            self._wait(self._pacer.advance(), lambda: False)  # coopnav.pacing's catch-up rule
            now = time.monotonic()
            for k, sv in self.served.items():
                if sv.live and now - sv.last_answer_wall_s > self.silent_after_s:
                    self._fail(k, why_silent(sv, f"silent for {self.silent_after_s:g} s"))
        return self._records()

    def _lockstep_wait(self) -> None:
        """Wait for this tick's answers: to the deadline; then, for a late agent, to the
        gone grace (``late="wait"``) or not at all (``"last"``: its robot steps with its
        last command). An agent silent for longer than the grace is gone."""
        start = time.monotonic()
        self._wait(start + self.deadline_s, self._answered)
        late = [k for k, sv in self.served.items() if sv.live and not has_answered(sv, self.tick)]
        if not late:
            return
        for k in late:
            if not self.late_ticks[k]:
                log.info("robot %d: no answer within the %g s deadline (late)", k, self.deadline_s)
            self.late_ticks[k] += 1
        if self.late == "wait":
            self._wait(start + self.gone_after_s, self._answered)
        now = time.monotonic()
        for k in late:
            sv = self.served[k]
            silent_s = now - sv.last_answer_wall_s
            if sv.live and not has_answered(sv, self.tick) and silent_s >= self.gone_after_s - 1e-3:
                self._fail(k, why_silent(sv, f"silent for {self.gone_after_s:g} s"))

    def end(self, reason: str) -> None:
        """Tell the agents the run is over, and let that reach them before the presence
        token goes, so they exit as "run ended", not "world server lost"."""
        self._put(
            keys.world_end_key(self.team),
            encode_world(EndMessage(team=self.team, run=self.run_id, reason=reason)),
        )
        time.sleep(END_GRACE_S)

    def close(self) -> None:
        undeclare_all(self._entities, log)
        self._entities = []
        for sv in self.served.values():
            sv.hal.close()

    def extra(self) -> dict[str, Any]:
        self.dropped.update(self._gate.take())
        return {
            "events": self.events,
            "mode": self.mode,
            "team": self.team,
            "ticks": self.tick + 1,
            "late_ticks": {str(k): n for k, n in sorted(self.late_ticks.items())},
            "server_dropped": dict(self.dropped),
            "transport": {str(k): sv.bus for k, sv in self.served.items() if sv.bus is not None},
        }

    def run(
        self,
        out_dir: Path | None = None,
        progress: Callable[[float, float, float], None] | None = None,
    ) -> dict[str, Any]:
        """Serve one run to the agents; the result is ``coopnav-sim run``'s, with the
        server's own fields (events, mode, ticks, drops, each agent's bus counters)."""
        return run_loop(self.spec, self, out_dir, progress)
