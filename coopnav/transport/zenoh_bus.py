"""The neighbour bus over Zenoh, peer to peer.

Each robot publishes its negotiation messages on
``coopnav/v2/<team>/robot/<id>/state`` every tick and, at most every
``beacon_period_s``, again on ``.../robot/<id>/beacon``. It hears every
teammate's beacon and subscribes to the state keys of only the robots it may
use (the neighbours it chose and the next nearest in range), or, with
beacons off, to every state key of its team. It announces its incarnation on
``.../robot/<id>/hello`` and takes a teammate's messages only from the
incarnation that teammate's announcement proved live
(``coopnav.transport.handshake``); leaving, it says ``bye`` there. Its
presence is also a liveliness token
``@coopnav/v2/<team>/agent/<id>/<incarnation>``, for discovery and
diagnostics only: a token anyone may declare is not acted on. Zenoh delivers on its own
threads; the callbacks only check and queue, and the agent's thread decodes
the queue at ``heard()``, so the selection rule (team, order, staleness,
range, ``max_neighbours`` nearest first) is the same ``NeighbourSelector`` the
in-memory bus uses.

Zenoh's callbacks run only the cheap checks (``coopnav.transport.gate``: size,
version and team, MAC, the handshake's incarnation and number read in place, a
rate limit per key) and queue what passes; ``poll()`` decodes at most
``decode_budget`` of it per tick, the newest. A bus given a listener (a thread
that reacts to messages as they come: an echo, a relay) decodes on arrival
instead, on Zenoh's thread, while the tick's budget lasts, and hands each new
message to the listener at once, outside the bus's lock (a listener may publish;
it may be called from several of Zenoh's threads); beyond the budget messages
are queued as without one. ``wait()`` blocks the agent's thread until something
is queued.

Drops, all counted in ``stats.dropped`` and never raised: ``oversized``,
``unauthenticated`` (team key set and the tag is missing or wrong),
``malformed``, ``non_finite``, ``wrong_version``, ``key_mismatch`` (the
message's robot is not the key's), ``foreign_team``, ``unverified`` (not from
the sender's verified incarnation), ``replayed`` (numbered below what the
sender announced), ``implausible`` (numbered beyond what it could have
counted), ``rate_limited``, ``over_budget``, ``out_of_order``, ``stale``,
``departed`` (the sender said bye).
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.bus import BusConfig, BusStats, NeighbourBus, NeighbourSelector
from coopnav.transport.gate import Gate, negotiation_prefix, world_prefix
from coopnav.transport.handshake import HELLO_MIN_GAP_S, HELLO_PERIOD_S, Handshake, HelloMessage
from coopnav.transport.messages import (
    MAX_MESSAGE_BYTES,
    MESSAGE_VERSION,
    PROTOCOL_VERSION,
    Envelope,
    MessageError,
    decode,
)
from coopnav.transport.receive import check_origin
from coopnav.transport.world_messages import MAX_WORLD_MESSAGE_BYTES, decode_world, encode_world
from coopnav.transport.zenoh_session import undeclare_all

log = logging.getLogger(__name__)
# A negotiation message's first fields after its team, in the canonical encoding
# (messages.Envelope.encode): its start (incarnation) and its number, read in place.
_STATE_HEAD = re.compile(rb'"incarnation":(\d{1,20}),"seq":(\d{1,20}),')

# Key expressions whose robot number is remembered; beyond that (a peer
# publishing on ever new keys under the team's wildcard) each is parsed anew.
_MAX_SENDER_KEYS = 4096


class ZenohBus(NeighbourBus):
    def __init__(
        self,
        session: zenoh.Session,
        team: str,
        robot_id: int,
        incarnation: int,
        cfg: BusConfig | None = None,
        key: TeamKey | None = None,
        listener: Callable[[Envelope], None] | None = None,
        wake: threading.Event | None = None,
    ) -> None:
        self.session = session
        self.team = team
        self.robot_id = robot_id
        self.incarnation = incarnation
        self.cfg = cfg or BusConfig()
        self.key = key
        self.stats = BusStats()
        self._listener = listener
        # Set (on Zenoh's thread) whenever something is queued for poll(): a thread that
        # reacts to messages as they come waits on it instead of polling on a timer.
        self.wake = wake if wake is not None else threading.Event()
        self._selector = NeighbourSelector(robot_id, team, self.cfg, self.stats)
        # Which incarnation of each teammate is live (read in place by the cheap checks).
        self._handshake = Handshake(team, robot_id, incarnation)
        # The cheap checks on Zenoh's threads (coopnav.transport.gate), then a bounded queue.
        self._state_gate = Gate(
            key,
            MAX_MESSAGE_BYTES,
            negotiation_prefix(MESSAGE_VERSION, team),
            rate_hz=self.cfg.rate_limit_hz,
            refuse=self._refuse_state,
        )
        self._hello_gate = Gate(
            key, MAX_WORLD_MESSAGE_BYTES, world_prefix(PROTOCOL_VERSION, team),
            rate_hz=self.cfg.rate_limit_hz,
        )  # fmt: skip
        self._inbox: deque[tuple[str, str, bytes]] = deque(maxlen=4 * self.cfg.decode_budget)
        self._lock = threading.Lock()
        self._inline = 0  # messages decoded on arrival since the last poll()
        self._closed = False
        self._now_s = -math.inf  # this robot's clock at the last heard()
        self._key_expr = keys.state_key(team, robot_id)
        # The robot number of each key expression heard (a key is parsed once).
        self._senders: dict[str, int | None] = {}
        # One session per robot: its own messages are not delivered back to it (a
        # local delivery would run our callback inside every publish).
        self._pub = session.declare_publisher(
            self._key_expr, express=True, allowed_destination=zenoh.Locality.REMOTE
        )
        # Full-rate subscriptions: to the whole team, or with beacons to the robots
        # this one may use (robot id -> subscriber, changed by heard()).
        self._state_subs: dict[int, Any] = {}
        self._beacon_pub = None
        self._beacon_t_s = -math.inf
        if self.cfg.beacon_period_s > 0.0:
            self._selector.copies = True
            self._beacon_key = keys.beacon_key(team, robot_id)
            self._beacon_pub = session.declare_publisher(
                self._beacon_key, express=True, allowed_destination=zenoh.Locality.REMOTE
            )
            self._sub = session.declare_subscriber(
                keys.beacon_wildcard(team), self._on_beacon, allowed_origin=zenoh.Locality.REMOTE
            )
        else:
            self._sub = session.declare_subscriber(
                keys.state_wildcard(team), self._on_sample, allowed_origin=zenoh.Locality.REMOTE
            )
        self._hello_key = keys.hello_key(team, robot_id)
        self._hello_pub = session.declare_publisher(
            self._hello_key, express=True, allowed_destination=zenoh.Locality.REMOTE
        )
        self._hello_sub = session.declare_subscriber(
            keys.hello_wildcard(team), self._on_hello, allowed_origin=zenoh.Locality.REMOTE
        )
        self._hello_wall_s = -math.inf  # this process's monotonic clock, for pacing only
        self._seq = 0  # the last sequence number published
        self._token = session.liveliness().declare_token(
            keys.agent_presence_key(team, robot_id, incarnation)
        )

    # -- receive (Zenoh threads): the cheap checks only ---------------------
    def _sender(self, key_expr: str) -> int | None:
        """The robot number in a key expression (each parsed once)."""
        sender = self._senders.get(key_expr, -1)
        if sender == -1:
            sender = keys.robot_id_of(key_expr)
            if len(self._senders) < _MAX_SENDER_KEYS:
                self._senders[key_expr] = sender
        return sender

    def _refuse_state(self, key_expr: str, data: bytes) -> str | None:
        """The handshake's rule, read at its place in the canonical encoding before any
        decoding: only the incarnation this robot verified, numbered from what its
        announcement said (``Handshake.admit`` checks it again after decoding)."""
        head = _STATE_HEAD.match(data, len(self._state_gate.prefix))
        if head is None:
            return "malformed"
        inc, seq = int(head[1]), int(head[2])
        known = self._handshake.verified.get(self._sender(key_expr))  # type: ignore[arg-type]
        if known is None or known[0] != inc:
            return "unverified"
        return "replayed" if seq < known[1] else None

    def accept(self, key_expr: str, payload: bytes, kind: str = "msg") -> bytes | None:
        """Check one received payload cheaply (``coopnav.transport.gate``) and queue it
        (as ``kind``: "msg", "copy" for a beacon, or "hello") for ``poll`` to decode;
        the message, or None when it is dropped (counted) or this robot's own."""
        if self._sender(key_expr) == self.robot_id:
            return None  # our own message
        gate = self._hello_gate if kind == "hello" else self._state_gate
        data = gate.admit(key_expr, payload)
        if data is None:
            return None
        if self._listener is not None and self._take_now(kind, key_expr, data):
            return data
        inbox = self._inbox
        if len(inbox) == inbox.maxlen:
            self._state_gate.drop("over_budget")  # the oldest goes
        inbox.append((kind, key_expr, data))
        self.wake.set()
        return data

    def _on_sample(self, sample: zenoh.Sample, kind: str = "msg") -> None:
        try:
            self.accept(str(sample.key_expr), sample.payload.to_bytes(), kind)
        except Exception:  # never let a bad sample take down Zenoh's thread
            log.exception("dropping a sample that could not be handled")
            self._state_gate.drop("malformed")

    def _on_beacon(self, sample: zenoh.Sample) -> None:
        self._on_sample(sample, "copy")

    def _on_hello(self, sample: zenoh.Sample) -> None:
        self._on_sample(sample, "hello")

    # -- the agent's thread -----------------------------------------------
    def _decode(self, kind: str, key_expr: str, data: bytes) -> Envelope | HelloMessage:
        """A queued message, decoded and checked against its key. Raises MessageError."""
        sender = self._sender(key_expr)
        if kind == "hello":
            hello = decode_world(data, HelloMessage)
            check_origin(hello.team, hello.robot_id, self.team, sender)
            return hello
        env = decode(data)
        check_origin(env.team, env.robot_id, self.team, sender)
        return env

    def _take_now(self, kind: str, key_expr: str, data: bytes) -> bool:
        """With a listener, on Zenoh's thread: decode on arrival while this tick's decode
        budget lasts, and hand a new message to the listener at once (no wait for the
        agent's thread); False once the budget is spent (the message is queued)."""
        with self._lock:
            if self._closed or self._inline >= self.cfg.decode_budget:
                return False
            self._inline += 1
            item = self._take(kind, key_expr, data, self._now_s)
        if item is not None:
            self._listener(item)  # type: ignore[misc]
        return True

    def _take(self, kind: str, key_expr: str, data: bytes, now_s: float) -> Envelope | None:
        """One message that passed the cheap checks, decoded, admitted and offered to the
        selector (under the lock); the envelope when the listener should see it."""
        try:
            item = self._decode(kind, key_expr, data)
        except MessageError as exc:
            self.stats.dropped[exc.reason] += 1
            return None
        if isinstance(item, HelloMessage):
            self._take_hello(item)
            return None
        why = self._handshake.admit(item.state.robot_id, item.incarnation, item.seq)
        if why is not None:
            self.stats.dropped[why] += 1
            return None
        fresh = self._selector.offer(item, now_s, copy=kind == "copy")
        return item if fresh and self._listener is not None else None

    def poll(self, now_s: float | None = None) -> None:
        """Decode what Zenoh has delivered and passed the cheap checks into the selector
        and the counters, as received at ``now_s`` (this robot's clock; default: the last
        ``heard()``'s): the newest of it, up to ``decode_budget`` a tick less what was
        decoded on arrival since the last poll (older ones are dropped as
        ``over_budget``)."""
        with self._lock:
            if now_s is None:
                now_s = self._now_s
            inbox, dropped = self._inbox, self.stats.dropped
            self.wake.clear()  # before taking: what comes after sets it again
            taken = [inbox.popleft() for _ in range(len(inbox))]
            over = len(taken) - max(0, self.cfg.decode_budget - self._inline)
            self._inline = 0
            if over > 0:
                dropped["over_budget"] += over
                taken = taken[over:]
            fresh = [m for m in (self._take(*t, now_s) for t in taken) if m is not None]
            for gate in (self._state_gate, self._hello_gate):
                for reason, n in gate.take().items():
                    dropped[reason] += n
        # Outside the lock: a listener may publish (an echo, a relay).
        for item in fresh:
            self._listener(item)  # type: ignore[misc]

    def queued(self) -> int:
        """How many received messages wait for ``poll`` (passed the cheap checks, not yet
        decoded)."""
        with self._lock:
            return len(self._inbox)

    def wait(self, timeout_s: float) -> bool:
        """Block until something has been queued for ``poll`` (or ``timeout_s`` passed);
        whether it has."""
        return self.wake.wait(timeout_s)

    def await_round(self, heard: Sequence[Envelope], timeout_s: float) -> bool:
        """Wait until every robot in ``heard`` has sent a message newer than the one heard
        (its next negotiation round), or ``timeout_s`` (wall clock) passed; whether all
        did. A robot that fell silent or left costs the wait, nothing more."""
        if not heard or timeout_s <= 0.0:
            return not heard
        was = {m.state.robot_id: (m.incarnation, m.seq) for m in heard}
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll()
            with self._lock:
                latest = self._selector.latest
                waiting = [
                    r
                    for r, key in was.items()
                    if (m := latest.get(r)) is not None and (m.incarnation, m.seq) == key
                ]
            if not waiting:
                return True
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            # What is decoded on arrival (a listener's bus) sets no wake: look again soon.
            self.wake.wait(left if self._listener is None else min(left, 0.001))

    def _take_hello(self, hello: HelloMessage) -> None:
        rid, inc = hello.robot_id, hello.incarnation
        event = self._handshake.on_hello(hello)
        if event == "restart":
            self._selector.forget(rid)
            log.info("robot %d restarted (incarnation %d)", rid, inc)
        elif event == "bye":
            self._selector.depart(rid, inc)
        elif event == "verified":
            log.debug("robot %d: incarnation %d verified", rid, inc)

    def teammates_heard(self) -> int | None:
        with self._lock:
            return len(self._selector.latest)

    def publish(self, msg: Envelope) -> None:
        if self._closed:
            return
        data = msg.encode()
        self._pub.put(seal(self.key, self._key_expr, data))
        self.stats.sent += 1
        self._seq = msg.seq
        self.announce()
        if self._beacon_pub is not None and not (
            0.0 <= msg.t_s - self._beacon_t_s < self.cfg.beacon_period_s
        ):
            self._beacon_pub.put(seal(self.key, self._beacon_key, data))
            self._beacon_t_s = msg.t_s

    def announce(self, bye: bool = False) -> bool:
        """Publish this robot's announcement if one is due: every ``HELLO_PERIOD_S``, or
        sooner (at most every ``HELLO_MIN_GAP_S``) when a teammate's challenge changed."""
        now = time.monotonic()
        gap = now - self._hello_wall_s
        with self._lock:
            hs = self._handshake
            if not (bye or gap >= HELLO_PERIOD_S or (hs.due and gap >= HELLO_MIN_GAP_S)):
                return False
            data = encode_world(hs.hello(self._seq, bye=bye))
        self._hello_pub.put(seal(self.key, self._hello_key, data))
        self._hello_wall_s = now
        return True

    def verified(self) -> dict[int, int]:
        """Each teammate's incarnation this robot has verified."""
        with self._lock:
            return {r: inc for r, (inc, _) in self._handshake.verified.items()}

    def heard(
        self,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> list[Envelope]:
        self._now_s = now_s
        self.poll(now_s)
        with self._lock:
            chosen = [m for _, m in self._selector.select(position_m, now_s, centre_m)]
            if self._beacon_pub is not None and not self._closed:
                self._subscribe_to(self._wanted(chosen, position_m))
            return chosen

    def subscribed(self) -> list[int] | None:
        """The robots whose full-rate messages this bus receives (None: all of them)."""
        if self._beacon_pub is None:
            return None
        with self._lock:
            return sorted(self._state_subs)

    def _wanted(self, chosen: list[Envelope], position_m: tuple[float, float] | None) -> set[int]:
        """The chosen neighbours and the nearest other robot in range: the one most
        likely to be chosen next, already at full rate when it is."""
        wanted = {m.robot_id for m in chosen}
        spare = None
        best = self.cfg.comm_range_m
        for rid, m in self._selector.latest.items():
            if rid in wanted or m.position_m is None or position_m is None:
                continue
            d = math.hypot(m.position_m[0] - position_m[0], m.position_m[1] - position_m[1])
            if d <= best:
                best, spare = d, rid
        if spare is not None:
            wanted.add(spare)
        return wanted

    def _subscribe_to(self, wanted: set[int]) -> None:
        subs = self._state_subs
        for rid in [r for r in subs if r not in wanted]:
            subs.pop(rid).undeclare()
        for rid in wanted:
            if rid not in subs:
                subs[rid] = self.session.declare_subscriber(
                    keys.state_key(self.team, rid),
                    self._on_sample,
                    allowed_origin=zenoh.Locality.REMOTE,
                )

    def close(self) -> None:
        """Say bye, undeclare the token, subscribers and publishers (the session stays
        open)."""
        if self._closed:
            return
        self._closed = True
        try:
            self.announce(bye=True)
        except zenoh.ZError as exc:  # the session may already be closed
            log.debug("no bye sent: %s", exc)
        with self._lock:
            subs = list(self._state_subs.values())
            self._state_subs.clear()
        entities = [self._token, self._hello_sub, self._hello_pub, self._sub, *subs, self._pub]
        if self._beacon_pub is not None:
            entities.append(self._beacon_pub)
        undeclare_all(entities, log)  # the session may already be closed
        self.poll()
