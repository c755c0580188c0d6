"""A peer on the team's network that captures what the team says and says it again.

    python replayer.py CONFIG TEAM SECONDS [--capture FILE] [--replay FILE]
                       [--echo DELAY_S] [--presence] [--ready FILE]

It holds no team key; it sees the payloads as they travel (tags included) and
sends them back unchanged on their own keys, as a hostile peer with a
recording of the team would:

- ``--capture FILE``: every payload on the team's keys, to FILE (one run).
- ``--replay FILE``: FILE's payloads, a kind at a time in turn, over and over, for
  SECONDS (an earlier run's messages sent into this one).
- ``--echo DELAY_S``: every payload of this run again, DELAY_S later.
- ``--presence``: declare and undeclare, every 0.2 s, a liveliness token on
  the key of every presence token seen (the world's and each agent's).
- ``--ready FILE``: made once the peer hears the team (a presence token), so the
  caller can start the agents with the peer already listening.

SIGTERM ends it early (the capture is still written). Its last stdout line is
JSON: what it captured and sent, by message kind.
"""

from __future__ import annotations

import base64
import json
import signal
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path

import zenoh

from coopnav.transport import keys
from coopnav.transport.zenoh_session import open_session


def kind_of(key_expr: str) -> str:
    return key_expr.rsplit("/", 1)[-1]


def main() -> None:
    conf, team, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    args = sys.argv[4:]

    def opt(name: str) -> str | None:
        return args[args.index(name) + 1] if name in args else None

    capture, replay, echo = opt("--capture"), opt("--replay"), opt("--echo")
    s = open_session(conf)
    lock = threading.Lock()
    captured: list[tuple[str, bytes]] = []
    later: deque[tuple[float, str, bytes]] = deque()
    tokens: set[str] = set()
    counts: dict[str, Counter[str]] = {"captured": Counter(), "sent": Counter()}
    delay = float(echo) if echo is not None else None

    def on_sample(sample: zenoh.Sample) -> None:
        key, data = str(sample.key_expr), sample.payload.to_bytes()
        with lock:
            counts["captured"][kind_of(key)] += 1
            if capture is not None:
                captured.append((key, data))
            if delay is not None:
                later.append((time.monotonic() + delay, key, data))

    def on_token(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            with lock:
                tokens.add(str(sample.key_expr))

    entities = [
        s.declare_subscriber(
            f"{keys.PREFIX}/{team}/**", on_sample, allowed_origin=zenoh.Locality.REMOTE
        ),
        s.liveliness().declare_subscriber(
            f"{keys.PRESENCE_PREFIX}/{team}/**", on_token, history=True
        ),
    ]
    ready = opt("--ready")
    if ready is not None:
        # Ready once this peer hears the team (the world's presence token): its
        # subscriptions then reach the agents before they start and ask for frames.
        until = time.monotonic() + 20.0
        while time.monotonic() < until:
            with lock:
                if tokens:
                    break
            time.sleep(0.01)
        Path(ready).touch()
    # An earlier run's messages by kind, sent a kind at a time in turn: every kind reaches
    # the team within the first milliseconds of this run (in the capture's own order its
    # end came last, at ~2000 a second later than this run's own end).
    by_kind: dict[str, list[tuple[str, bytes]]] = {}
    if replay is not None:
        for line in Path(replay).read_text().splitlines():
            key, data = json.loads(line)
            by_kind.setdefault(kind_of(key), []).append((key, base64.b64decode(data)))
    kinds = sorted(by_kind)
    old_count = sum(len(v) for v in by_kind.values())

    def old_message(i: int) -> tuple[str, bytes]:
        of_kind = by_kind[kinds[i % len(kinds)]]
        return of_kind[(i // len(kinds)) % len(of_kind)]

    end = time.monotonic() + seconds
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    next_presence = time.monotonic()
    i = 0
    try:
        while time.monotonic() < end and not stop.is_set():
            now = time.monotonic()
            with lock:
                due = []
                while later and later[0][0] <= now:
                    due.append(later.popleft()[1:])
            for key, data in due:
                s.put(key, data)
                counts["sent"][kind_of(key)] += 1
            for _ in range(min(old_count, 4)):  # an earlier run's messages: ~2000 a second
                key, data = old_message(i)
                i += 1
                s.put(key, data)
                counts["sent"][kind_of(key)] += 1
            if "--presence" in args and now >= next_presence:
                next_presence = now + 0.2
                with lock:
                    seen = sorted(tokens)
                for key in seen:
                    s.liveliness().declare_token(key).undeclare()
                    counts["sent"]["presence"] += 1
            time.sleep(0.002)
    finally:
        for e in entities:
            e.undeclare()
        s.close()
    if capture is not None:
        with Path(capture).open("w") as f:
            for key, data in captured:
                f.write(json.dumps([key, base64.b64encode(data).decode()]) + "\n")
    print(json.dumps({k: dict(v) for k, v in counts.items()}), flush=True)


if __name__ == "__main__":
    main()
