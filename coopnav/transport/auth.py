"""Message authentication with a team key.

A tag is HMAC-SHA256 over the key expression and the payload, truncated to
16 bytes, carried as the Zenoh attachment. A peer without the key cannot
produce a tag the team accepts; binding the key expression stops a message
signed for one robot's key being replayed on another's. Replays of a
robot's own messages are rejected by sequence number and incarnation
(``NeighbourSelector``).
"""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

TAG_BYTES = 16
MIN_KEY_BYTES = 16


class TeamKeyError(ValueError):
    """A team key file is missing, unreadable or too short."""


class TeamKey:
    def __init__(self, secret: bytes) -> None:
        if len(secret) < MIN_KEY_BYTES:
            raise TeamKeyError(
                f"a team key needs at least {MIN_KEY_BYTES} bytes, got {len(secret)}"
            )
        self._secret = secret

    @classmethod
    def from_file(cls, path: str | Path) -> TeamKey:
        """The key file's contents, stripped of surrounding whitespace (any text or bytes).

        Generate one with ``python -c "import secrets; print(secrets.token_hex(32))" > team.key``.
        """
        p = Path(path)
        try:
            data = p.read_bytes().strip()
        except OSError as exc:
            raise TeamKeyError(f"{p}: cannot read team key: {exc.strerror}") from None
        try:
            return cls(data)
        except TeamKeyError as exc:
            raise TeamKeyError(f"{p}: {exc}") from None

    def sign(self, key_expr: str, payload: bytes) -> bytes:
        mac = hmac.new(self._secret, key_expr.encode(), hashlib.sha256)
        mac.update(b"\0")
        mac.update(payload)
        return mac.digest()[:TAG_BYTES]

    def verify(self, key_expr: str, payload: bytes, tag: bytes | None) -> bool:
        if tag is None or len(tag) != TAG_BYTES:
            return False
        return hmac.compare_digest(self.sign(key_expr, payload), tag)
