"""The sim backend's remote port: a robot process's link to the world server that
owns its robot's physics.

Implements the sim HAL backend's port (``SimPort``) over Zenoh: ``sense()``
waits for the world server's next sensor frame for this robot, ``actuate()``
sends the command for that frame's tick, the clock is the frame's sim time.
The world server is found by team name and robot number (the key space in
docs/zenoh.md).

Freshness: the link announces this agent's incarnation (``JoinMessage``)
until frames addressed to it arrive, and again whenever they pause for
``JOIN_PERIOD_S``; it takes only those frames, and serves the
one run they belong to; its commands and reports carry that run and the tick
they answer. A frame must follow the last one by at most
``MAX_TICK_JUMP`` ticks and advance the sim time by at most
``MAX_TICK_S`` per tick, unless the last one is older than
``RESYNC_AFTER_S`` of this process's clock. A world server that stays silent
past ``frame_timeout_s``, or whose presence token goes and no frame follows
within ``PRESENCE_GRACE_S``, raises ``LinkLostError``; an ``end`` of this
run raises ``RunEnded``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from typing import Any

import zenoh

from coopnav.core.types import Mounting
from coopnav.hal.base import (
    ActuatorCommand,
    ActuatorLimits,
    EndOfRun,
    LinkLostError,
    SensorFrame,
)
from coopnav.hal.registry import OpenRobot, RobotContext
from coopnav.hal.sim.config_sim import SimHALConfig
from coopnav.hal.sim.sim import SimHAL
from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.gate import Gate, int_after, world_prefix
from coopnav.transport.messages import PROTOCOL_VERSION, MessageError
from coopnav.transport.receive import check_origin
from coopnav.transport.world_messages import (
    MAX_WORLD_MESSAGE_BYTES,
    ActMessage,
    EndMessage,
    JoinMessage,
    M,
    ReportMessage,
    SenseMessage,
    TickReport,
    decode_world,
    encode_world,
)
from coopnav.transport.zenoh_session import undeclare_all

log = logging.getLogger(__name__)

JOIN_PERIOD_S = 0.2  # the join announcement again, while no frame for this agent came
PRESENCE_GRACE_S = 1.0  # the world's token went: a frame within this says it is still there
MAX_TICK_JUMP = 600  # ticks one frame may skip
MAX_TICK_S = 1.0  # sim time one tick may advance
RESYNC_AFTER_S = 1.0  # after this long without a frame, the next one may jump further


class RunEnded(EndOfRun):
    """The world server ended the run (goal reached or time up)."""


class WorldLink:
    def __init__(
        self,
        session: zenoh.Session,
        team: str,
        robot_id: int,
        incarnation: int,
        key: TeamKey | None = None,
        frame_timeout_s: float = 5.0,
    ) -> None:
        self.team = team
        self.robot_id = robot_id
        self.incarnation = incarnation
        self.key = key
        self.frame_timeout_s = frame_timeout_s
        self.dropped: Counter[str] = Counter()
        self._cv = threading.Condition()
        self._latest: SenseMessage | None = None
        self._latest_wall_s = -float("inf")  # this process's clock when it arrived
        self._run: str | None = None  # the run this agent serves, from its first frame
        self._consumed_tick = -1
        self._tick = -1
        self._t_s = 0.0
        self._ended: str | None = None
        self._left_wall_s: float | None = None  # when the world's presence token went
        self._world_seen = False
        self._end_key = keys.world_end_key(team)
        self._gate = Gate(key, MAX_WORLD_MESSAGE_BYTES, world_prefix(PROTOCOL_VERSION, team),
                          refuse=self._refuse)  # fmt: skip
        self._act_key = keys.act_key(team, robot_id)
        self._report_key = keys.report_key(team, robot_id)
        self._join_key = keys.join_key(team, robot_id)
        # The answers wait for room in Zenoh's send queue rather than being dropped
        # (its default for data): a lock-step world waits for both, and on a starved
        # machine the second of two back-to-back puts found the queue full. An agent
        # sends two answers per frame it got, so it cannot fill a stalled world's link.
        block = zenoh.CongestionControl.BLOCK
        self._act_pub = session.declare_publisher(
            self._act_key, express=True, congestion_control=block
        )
        self._report_pub = session.declare_publisher(
            self._report_key, express=True, congestion_control=block
        )
        self._join_pub = session.declare_publisher(self._join_key, express=True)
        self._join_data = encode_world(
            JoinMessage(team=team, robot_id=robot_id, incarnation=incarnation)
        )
        self._join_wall_s = -float("inf")
        self._subs = [
            session.declare_subscriber(keys.sense_key(team, robot_id), self._on_sense),
            session.declare_subscriber(keys.world_end_key(team), self._on_end),
            session.liveliness().declare_subscriber(
                keys.world_presence_key(team), self._on_world_presence, history=True
            ),
        ]
        self.limits: ActuatorLimits | None = None  # the world's, from its first frame
        self.range_reach_m: float | None = None
        self.mounting: Mounting | None = None
        self.team_size: int | None = None  # as the world server says
        self.first: SenseMessage | None = None
        self._unreadable = 0  # payloads on this robot's frame key that did not decode

    # -- Zenoh threads -----------------------------------------------------
    def gate_drops(self) -> Counter[str]:
        """What the cheap checks dropped (``dropped`` holds the rest)."""
        return self._gate.counts()

    def _refuse(self, key_expr: str, data: bytes) -> str | None:
        """The cheap checks of a frame or an end (coopnav.transport.gate), before any
        decoding: of this agent's run, once it has one; a frame addressed to this start
        of the agent."""
        at = len(self._gate.prefix)
        run = self._run
        if run is not None and data.find(b'"run":"%s"' % run.encode(), at) < 0:
            return "wrong_run"
        if key_expr == self._end_key:
            return None
        to = int_after(data, b'","to":', at)
        if to != self.incarnation:
            return "not_addressed"
        # Its tick, as the frame rules below judge it (so that frames that cannot be
        # taken do not spend the key's rate limit that the world's own frames need).
        last, tick = self._latest, int_after(data, b',"tick":', at)
        if last is not None and tick is not None:
            if tick <= last.tick:
                return "out_of_order"
            recent = time.monotonic() - self._latest_wall_s < RESYNC_AFTER_S
            if recent and tick - last.tick > MAX_TICK_JUMP:
                return "implausible"
        return None

    def _decoded(self, sample: zenoh.Sample, model: type[M]) -> M | None:
        """The checked message, or ``None`` with its drop counted."""
        data = self._gate.screen(str(sample.key_expr), sample.payload.to_bytes())
        if isinstance(data, str):
            # A world with a key this agent lacks (or the other way round).
            self._unreadable += data in ("unauthenticated", "malformed", "foreign_team")
            return None
        try:
            return decode_world(data, model)
        except MessageError as exc:
            self._unreadable += 1
            self.dropped[exc.reason] += 1
            return None

    def _on_sense(self, sample: zenoh.Sample) -> None:
        msg = self._decoded(sample, SenseMessage)
        if msg is None:
            return
        try:
            check_origin(msg.team, msg.robot_id, self.team, self.robot_id)
        except MessageError as exc:
            self.dropped[exc.reason] += 1
            return
        if msg.to != self.incarnation:
            self.dropped["not_addressed"] += 1  # for another start of this robot's agent
            return
        now = time.monotonic()
        with self._cv:
            if self._run is None:
                self._run = msg.run
            elif msg.run != self._run:
                self.dropped["wrong_run"] += 1
                return
            last = self._latest
            if last is not None:
                if msg.tick <= last.tick:
                    self.dropped["out_of_order"] += 1
                    return
                ticks = msg.tick - last.tick
                if now - self._latest_wall_s < RESYNC_AFTER_S and (
                    ticks > MAX_TICK_JUMP or not 0.0 <= msg.t_s - last.t_s <= ticks * MAX_TICK_S
                ):
                    self.dropped["implausible"] += 1
                    return
            self._latest = msg
            self._latest_wall_s = now
            self._left_wall_s = None
            self._cv.notify_all()

    def _on_end(self, sample: zenoh.Sample) -> None:
        msg = self._decoded(sample, EndMessage)
        if msg is None:
            return
        with self._cv:
            if msg.team != self.team or self._run is None or msg.run != self._run:
                self.dropped["wrong_run"] += 1  # another run's end (or a replay of one)
                return
            self._ended = msg.reason
            self._cv.notify_all()

    def _on_world_presence(self, sample: zenoh.Sample) -> None:
        # Anyone may declare and undeclare a token: its going is confirmed by the
        # frames stopping (``PRESENCE_GRACE_S``), and a frame for this agent refutes it.
        with self._cv:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._left_wall_s = time.monotonic()
            else:
                self._world_seen = True
            self._cv.notify_all()

    def _join(self) -> None:
        """Ask for this robot's frames (again), at most every ``JOIN_PERIOD_S``."""
        now = time.monotonic()
        if now - self._join_wall_s >= JOIN_PERIOD_S:
            self._join_wall_s = now
            try:
                self._put(self._join_pub, self._join_key, self._join_data)
            except zenoh.ZError as exc:
                raise LinkLostError(f"cannot ask the world server for frames: {exc}") from exc

    # -- the agent's thread ------------------------------------------------
    def _next(self, timeout_s: float) -> SenseMessage:
        end = time.monotonic() + timeout_s
        ready = lambda: (  # noqa: E731
            self._ended is not None
            or (self._latest is not None and self._latest.tick > self._consumed_tick)
        )
        waited = False
        while True:
            # Until frames for this agent come, and whenever they pause: a world that
            # stopped sending to this incarnation (it had not answered in time) resumes.
            if self._latest is None or waited:
                self._join()
            with self._cv:
                now = time.monotonic()
                left = self._left_wall_s
                slice_end = min(end, now + JOIN_PERIOD_S)
                if left is not None:
                    slice_end = min(slice_end, left + PRESENCE_GRACE_S)
                ok = self._cv.wait_for(ready, timeout=max(0.0, slice_end - now))
                now = time.monotonic()
                if self._ended is not None:
                    raise RunEnded(f"the world server ended the run ({self._ended})")
                left = self._left_wall_s
                if not ok and left is not None and now - left >= PRESENCE_GRACE_S:
                    raise LinkLostError(
                        f"team {self.team!r}: the world server left (its presence token "
                        f"went and no frame followed in {PRESENCE_GRACE_S:g} s)"
                    )
                if ok or now >= end:
                    break
                waited = True
        with self._cv:
            if not ready() or self._latest is None:
                if self._latest is None and (self._unreadable or self._world_seen):
                    # A world that does not answer this robot's requests: one that serves
                    # no such robot, or one whose key this agent does not have (its
                    # unauthenticated requests are dropped).
                    why = (
                        f"the world server of team {self.team!r} is there but sent no frame "
                        "this agent could read: "
                        + (
                            "it signs with a team key (the default) and this agent has none "
                            "(--team-key FILE: the file the world names in its first line of "
                            "output)"
                            if self.key is None
                            else "its team key is not this agent's (the world names its key "
                            "file in its first line of output), or it runs --insecure"
                        )
                        + f"; or its --robots does not count robot {self.robot_id}"
                    )
                elif self._world_seen:
                    why = "the world server stopped answering"
                else:
                    why = (
                        f"no world server of team {self.team!r} was found: is `coopnav-sim "
                        f"world --team {self.team}` running, with a Zenoh configuration that "
                        "reaches this one?"
                    )
                raise LinkLostError(
                    f"no sensor frame for robot {self.robot_id} of team {self.team!r} in "
                    f"{timeout_s:g} s: {why}"
                )
            msg = self._latest
            self._consumed_tick = msg.tick
            return msg

    def wait_ready(self, timeout_s: float = 30.0) -> SenseMessage:
        """Wait for the first frame; take the robot's mounting and limits from it."""
        msg = self._next(timeout_s)
        self._consumed_tick = msg.tick - 1  # hand the same frame to the first sense()
        self.first = msg
        self.mounting = msg.mounting.to_mounting()
        self.team_size = msg.team_size
        self.limits = msg.limits
        self.range_reach_m = msg.range_reach_m
        self._t_s = msg.t_s
        return msg

    @property
    def tick(self) -> int:
        return self._tick

    def clock(self) -> float:
        return self._t_s

    def sense(self, index: int) -> SensorFrame:
        msg = self._next(self.frame_timeout_s)
        self._tick = msg.tick
        self._t_s = msg.t_s
        return msg.to_frame()

    def _put(self, pub: zenoh.Publisher, key_expr: str, data: bytes) -> None:
        pub.put(seal(self.key, key_expr, data))

    def actuate(self, index: int, cmd: ActuatorCommand) -> None:
        if self._tick < 0:
            return  # no frame answered yet: nothing is driving
        msg = ActMessage(
            team=self.team,
            robot_id=self.robot_id,
            run=self._run,
            incarnation=self.incarnation,
            tick=self._tick,
            steering_rad=cmd.steering_rad,
            drive_force_n=cmd.drive_force_n,
        )
        try:
            self._put(self._act_pub, self._act_key, encode_world(msg))
        except zenoh.ZError as exc:
            raise LinkLostError(f"cannot send the command: {exc}") from exc

    def report(self, report: TickReport, bus: dict[str, object] | None = None) -> None:
        if self._run is None:
            return  # no frame answered yet
        msg = ReportMessage.model_construct(
            v=2,
            team=self.team,
            robot_id=self.robot_id,
            run=self._run,
            incarnation=self.incarnation,
            tick=self._tick,
            report=report,
            bus=bus,
        )
        self._put(self._report_pub, self._report_key, encode_world(msg))

    def close(self) -> None:
        undeclare_all([*self._subs, self._act_pub, self._report_pub, self._join_pub], log)


def open_robot(cfg: SimHALConfig, ctx: RobotContext) -> OpenRobot:
    """Robot ``ctx.robot_id`` of the world server of team ``ctx.team``, reached over the
    process's Zenoh session: waits for the world's first frame, which says where the
    robot sits on the payload, the team's size and the platform's limits."""
    if ctx.session is None:
        raise ValueError("the sim backend's remote port needs a Zenoh session")
    link = WorldLink(
        ctx.session, ctx.team, ctx.robot_id, ctx.incarnation, ctx.key, cfg.frame_timeout_s
    )
    try:
        hal = SimHAL(cfg.model_copy(update={"robot_id": ctx.robot_id}), link)
        hal.configure()  # waits for the first frame (connect_timeout_s)
    except BaseException:
        link.close()
        raise
    assert link.mounting is not None

    def after_tick(rec: Any, bus: dict[str, Any]) -> None:
        link.report(TickReport.of(rec.output, rec.frame.light, rec.heard), bus)

    return OpenRobot(
        hal=hal,
        mounting=link.mounting,
        initial_heading_rad=link.first.yaw_rad - link.mounting.yaw_rad,
        team_size=link.team_size,
        paced=True,
        after_tick=after_tick,
        counters=lambda: {"link_dropped": dict(link.dropped + link.gate_drops())},
        close=link.close,
        report=link.report,
    )
