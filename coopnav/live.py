"""A live view: the Foxglove WebSocket server that serves what a process logs as it runs.

Shared by the simulation (``coopnav-sim run/demo/world/hil --live``, the whole scene from
the process that owns the physics) and a robot (``coopnav-agent --live``, the robot's own
view). The server is the Foxglove SDK's (``foxglove-sdk``, the ``[live]`` extra; ``[sim]``
has it): it speaks the Foxglove WebSocket protocol to the Foxglove app, serving every
channel of one SDK context.

It binds to loopback (``127.0.0.1``) unless told another address: the protocol has no
authentication, so anyone who reaches the port sees the robots' positions, scans and
messages (and a team key's protection of the bus does not extend to it). To watch a
robot from another machine, tunnel the port (``ssh -L 8765:127.0.0.1:8765 robot``) or
bind to an address only a trusted network reaches (docs/viewing.md).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
INSTALL_HINT = "pip install 'coopnav[live]' (or the [sim] extra, which has it)"

log = logging.getLogger("coopnav.live")


class LiveError(ValueError):
    """A live view that cannot start: a bad address, the SDK missing, the port taken."""


@dataclass(frozen=True)
class LiveAddress:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_address(text: str) -> LiveAddress:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` (loopback), or ``HOST`` (port 8765); port 0
    takes a free port."""
    text = text.strip()
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = (DEFAULT_HOST, text) if text.isdigit() else (text, str(DEFAULT_PORT))
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise LiveError(
            f"--live {text!r}: the port {port_text!r} is not a number (give HOST:PORT, "
            f"e.g. {DEFAULT_ADDRESS})"
        ) from None
    if not 0 <= port <= 65535:
        raise LiveError(f"--live {text!r}: the port must be between 0 and 65535, got {port}")
    return LiveAddress(host, port)


def require_sdk() -> Any:
    """The ``foxglove`` module, or a LiveError that names the extra to install."""
    try:
        import foxglove
    except ImportError:
        raise LiveError(
            f"--live needs the Foxglove SDK, which is not installed: {INSTALL_HINT}"
        ) from None
    return foxglove


class LiveView:
    """A WebSocket server on one Foxglove SDK context. ``on_subscribe(topic)`` is called
    (on the server's thread) when a client subscribes to a channel: a caller re-logs what
    it logs only once (an arena) so that a client that joins late sees it too. A slow
    client never slows the caller: the server drops that client's oldest messages."""

    def __init__(
        self,
        context: Any,
        address: LiveAddress,
        name: str,
        on_subscribe: Callable[[str], None] | None = None,
    ) -> None:
        foxglove = require_sdk()
        from foxglove.websocket import ServerListener

        callback = on_subscribe
        self.subscribed = threading.Event()  # a client has subscribed to some channel
        subscribed = self.subscribed

        class _Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                log.info("live view: client %s subscribed to %s", client.id, channel.topic)
                subscribed.set()
                if callback is not None:
                    callback(channel.topic)

        try:
            self.server = foxglove.start_server(
                name=name,
                host=address.host,
                port=address.port,
                context=context,
                server_listener=_Listener(),
            )
        except Exception as exc:  # the SDK raises its own error for a port in use
            raise LiveError(f"--live {address}: cannot serve there: {exc}") from exc
        self.address = LiveAddress(address.host, self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.address}"

    def announce(self) -> str:
        return (
            f"live view: {self.url} (Foxglove: Open connection -> Foxglove WebSocket; "
            "docs/viewing.md)"
        )

    def wait_for_client(self, timeout_s: float) -> bool:
        """Block until a client subscribes, or ``timeout_s``; whether one did."""
        if self.subscribed.wait(timeout_s):
            # The client subscribes channel by channel: let its first requests land.
            self.subscribed.wait(0.5)
            return True
        return False

    def stop(self) -> None:
        self.server.stop()
