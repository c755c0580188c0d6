"""``coopnav-sim watch``: a headless client of a live view (``--live``), for a terminal.

It connects to a Foxglove WebSocket server (``coopnav-sim run --live``, ``coopnav-agent
--live``), subscribes to every channel, and counts what arrives per channel: a check,
over ssh on a robot, that a live view is up and what it serves, without the Foxglove app.
It speaks the Foxglove WebSocket protocol (``foxglove.sdk.v1``, or the older
``foxglove.websocket.v1``): text frames ``serverInfo`` and ``advertise``, a ``subscribe``
request, binary message frames (opcode 1, the subscription id, the log time, the
payload). Messages in Foxglove's protobuf schemas are decoded with the schema the server
advertises (``mcap_protobuf``), JSON ones parsed.
"""

from __future__ import annotations

import base64
import json
import struct
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


@dataclass
class Watched:
    """What a client received: per topic, the count, the schema name, the last message
    (decoded) and its log time (ns)."""

    server: str = ""
    counts: Counter[str] = field(default_factory=Counter)
    schemas: dict[str, str] = field(default_factory=dict)
    last: dict[str, Any] = field(default_factory=dict)
    last_ns: dict[str, int] = field(default_factory=dict)
    closed_by_server: bool = False

    def as_dict(self) -> dict[str, Any]:
        return {
            "server": self.server,
            "closed_by_server": self.closed_by_server,
            "channels": {
                t: {"schema": self.schemas.get(t, ""), "messages": n}
                for t, n in sorted(self.counts.items())
            },
        }


class _Decoder:
    def __init__(self, channel: dict[str, Any]) -> None:
        self.encoding = channel["encoding"]
        self.decode: Any = None
        if self.encoding == "protobuf":
            from mcap.records import Schema
            from mcap_protobuf.decoder import DecoderFactory

            schema = Schema(
                id=0,
                name=channel["schemaName"],
                encoding="protobuf",
                data=base64.b64decode(channel["schema"]),
            )
            self.decode = DecoderFactory().decoder_for("protobuf", schema)
        elif self.encoding == "json":
            self.decode = json.loads

    def __call__(self, data: bytes) -> Any:
        return self.decode(data) if self.decode is not None else data


def connect(url: str, timeout_s: float) -> Any:
    """A WebSocket connection to a live view, retried until ``timeout_s`` (a server that
    is still starting refuses at first)."""
    from websockets.sync.client import connect as ws_connect

    end = time.monotonic() + timeout_s
    while True:
        try:
            return ws_connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout_s)  # type: ignore[arg-type]
        except OSError:
            if time.monotonic() >= end:
                raise
            time.sleep(0.1)


def watch(
    url: str, seconds: float | None, connect_timeout_s: float = 10.0, decode: bool = True
) -> Watched:
    """Receive for ``seconds`` (None: until the server closes the connection)."""
    from websockets.exceptions import ConnectionClosed

    seen = Watched()
    subs: dict[int, tuple[str, _Decoder | None]] = {}
    raw: dict[str, tuple[_Decoder | None, bytes]] = {}
    next_id = 1
    end = None if seconds is None else time.monotonic() + seconds
    with connect(url, connect_timeout_s) as ws:
        while end is None or time.monotonic() < end:
            try:
                frame = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                seen.closed_by_server = True
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "serverInfo":
                    seen.server = msg.get("name", "")
                elif msg.get("op") == "advertise":
                    request = []
                    for ch in msg["channels"]:
                        subs[next_id] = (ch["topic"], _Decoder(ch) if decode else None)
                        seen.schemas[ch["topic"]] = ch.get("schemaName", "")
                        request.append({"id": next_id, "channelId": ch["id"]})
                        next_id += 1
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": request}))
                continue
            if frame[0] != MESSAGE_DATA:
                continue
            sub, ns = struct.unpack_from("<IQ", frame, 1)
            if sub not in subs:
                continue
            topic, dec = subs[sub]
            seen.counts[topic] += 1
            seen.last_ns[topic] = ns
            raw[topic] = (dec, bytes(frame[13:]))
    # Only each channel's last message is decoded: a client that decoded everything would
    # fall behind a fast run and measure itself.
    for topic, (dec, payload) in raw.items():
        seen.last[topic] = dec(payload) if dec is not None else payload
    return seen
