"""What a received payload must pass before anything decodes it: the cheap checks.

Every coopnav receiver (an agent's neighbour bus, the world server, an agent's
link to its world) runs a ``Gate`` in Zenoh's callback, on every payload, in
order, each step cheaper than what it protects:

1. the size (``oversized``), before any MAC is computed;
2. the version and team, as the first bytes of the canonical encoding
   (``{"v":3,"msg":{"team":"T",...`` for a negotiation message,
   ``{"v":2,"team":"T",...`` for a world message): ``malformed`` (not a
   coopnav message), ``wrong_version``, ``foreign_team``;
3. the team key's MAC over the key expression and the message
   (``unauthenticated``), with a key;
4. the receiver's own field checks (``Gate.refuse``: a teammate's unverified
   incarnation, another run, a frame for another agent start), read at fixed
   places of the canonical encoding;
5. a token bucket per key expression (``rate_limited``): the key names the robot
   that sent the message, the only sender identity there is without a key.

A flood of anything a receiver must drop then costs a few comparisons per
payload, whatever it holds, and a flood that passes every check (a teammate
gone wild, or, without a key, a forger copying a live robot's incarnation) is
held to the bucket's rate per key. What passes is decoded by the receiver
(``coopnav.transport.receive``). Drops are counted here (``dropped``), with a
lock: Zenoh may call back on several threads; ``take`` hands them to the
receiver's own counters.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable

from coopnav.transport.auth import TAG_BYTES, TeamKey, unseal

# Payloads per second and burst a key may deliver to one receiver: several times
# the fastest legitimate stream (a lock-step world ticks as fast as its agents
# answer, a few hundred ticks a second on a fast machine).
RATE_LIMIT_HZ = 1000.0
RATE_BURST = 200
# Keys with a bucket of their own; beyond that (a peer publishing on ever new keys
# under a wildcard) new keys share one.
MAX_KEYS = 4096
_VERSION = b'{"v":'


def burst_for(rate_hz: float) -> int:
    """A key's bucket at ``rate_hz``: a fifth of a second's worth (``RATE_BURST`` at the
    default rate), what a receiver that stalled may get from its queue at once."""
    return max(1, round(RATE_BURST * rate_hz / RATE_LIMIT_HZ))


def negotiation_prefix(version: int, team: str) -> bytes:
    """The first bytes of every negotiation message of ``team`` (messages.Envelope.encode)."""
    return b'{"v":%d,"msg":{"team":"%s",' % (version, team.encode())


def world_prefix(version: int, team: str) -> bytes:
    """The first bytes of every world message of ``team`` (world_messages.encode_world)."""
    return b'{"v":%d,"team":"%s",' % (version, team.encode())


class Gate:
    """The cheap checks of one receiver (see the module's docstring)."""

    def __init__(
        self,
        key: TeamKey | None,
        max_bytes: int,
        prefix: bytes,
        *,
        rate_hz: float = RATE_LIMIT_HZ,
        burst: int | None = None,
        refuse: Callable[[str, bytes], str | None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if burst is None:  # a fifth of a second at the rate
            burst = burst_for(rate_hz)
        if not (rate_hz > 0.0 and burst >= 1):
            raise ValueError(f"rate limit must be positive, got {rate_hz} Hz, burst {burst}")
        self.key = key
        self.limit = max_bytes + (TAG_BYTES if key is not None else 0)
        self.prefix = prefix
        self._version = prefix[: prefix.index(b",") + 1]  # {"v":N,
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self.refuse = refuse
        self._clock = clock
        self._buckets: dict[str, list[float]] = {}  # key -> [tokens, when last filled]
        self._lock = threading.Lock()
        self.dropped: Counter[str] = Counter()

    def drop(self, reason: str) -> None:
        with self._lock:
            self.dropped[reason] += 1

    def admit(self, key_expr: str, payload: bytes) -> bytes | None:
        """The message in ``payload`` received on ``key_expr`` if it passes every check
        (unsealed), else ``None`` with the reason counted."""
        out = self.screen(key_expr, payload)
        return out if isinstance(out, bytes) else None

    def screen(self, key_expr: str, payload: bytes) -> bytes | str:
        """The message in ``payload`` (unsealed) if it passes every check, else the
        reason it is dropped (counted)."""
        why = self._check(key_expr, payload)
        if why is None:
            data = unseal(self.key, key_expr, payload)
            if data is None:
                why = "unauthenticated"
            elif self.refuse is not None:
                why = self.refuse(key_expr, data)
            if why is None and not self._spend(key_expr):
                why = "rate_limited"
            if why is None:
                assert data is not None
                return data
        self.drop(why)
        return why

    def _check(self, key_expr: str, payload: bytes) -> str | None:
        if len(payload) > self.limit:
            return "oversized"
        if payload.startswith(self.prefix):
            return None
        if not payload.startswith(self._version):
            # Another version in the canonical layout ({"v":N,), or not a coopnav message.
            n = int_after(payload[:24], _VERSION)
            canonical = n is not None and payload.startswith(b'{"v":%d,' % n)
            return "wrong_version" if canonical else "malformed"
        return "foreign_team" if b'"team":"' in payload[: len(self.prefix)] else "malformed"

    def _spend(self, key_expr: str) -> bool:
        now = self._clock()
        with self._lock:
            bucket = self._buckets.get(key_expr)
            if bucket is None:
                if len(self._buckets) >= MAX_KEYS:
                    key_expr = "*"  # the shared bucket of keys beyond MAX_KEYS
                    bucket = self._buckets.get(key_expr)
                if bucket is None:
                    bucket = self._buckets[key_expr] = [self.burst, now]
            tokens = min(self.burst, bucket[0] + (now - bucket[1]) * self.rate_hz)
            bucket[1] = now
            if tokens < 1.0:
                bucket[0] = tokens
                return False
            bucket[0] = tokens - 1.0
            return True

    def counts(self) -> Counter[str]:
        """The drops counted so far (since the last ``take``)."""
        with self._lock:
            return Counter(self.dropped)

    def take(self) -> Counter[str]:
        """The drops counted since the last ``take``."""
        with self._lock:
            taken, self.dropped = self.dropped, Counter()
        return taken


def int_after(data: bytes, marker: bytes, start: int = 0) -> int | None:
    """The non-negative integer right after ``marker`` (first found from ``start``) in
    ``data``, or None: a field read at its place in the canonical encoding."""
    i = data.find(marker, start)
    if i < 0:
        return None
    i += len(marker)
    j = i
    n = len(data)
    while j < n and 48 <= data[j] <= 57 and j - i < 20:
        j += 1
    return int(data[i:j]) if j > i else None
