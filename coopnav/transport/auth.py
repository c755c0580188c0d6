"""Message authentication with a team key.

A tag is a keyed BLAKE2b MAC (16 bytes) over the key expression and the
message, appended to the message in the Zenoh payload (``seal``/``unseal``).
A peer without the key cannot produce a tag the team accepts; binding the key
expression stops a message signed for one robot's key being replayed on
another's. Replays of a robot's own messages are rejected by incarnation and
sequence number: the handshake's ``admit`` (coopnav.transport.handshake) takes a
teammate's message only from the incarnation that answered this robot's challenge,
and never one older than the newest already taken.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from pathlib import Path

TAG_BYTES = 16
MIN_KEY_BYTES = 16
_MAX_PREFIXES = 4096
MAKE_KEY = (
    "python -c 'import secrets; print(secrets.token_hex(32))' > team.key && chmod 600 team.key"
)


class TeamKeyError(ValueError):
    """A team key file is missing, unreadable or too short."""


class TeamKey:
    def __init__(self, secret: bytes) -> None:
        if len(secret) < MIN_KEY_BYTES:
            raise TeamKeyError(
                f"a team key needs at least {MIN_KEY_BYTES} bytes, got {len(secret)}"
            )
        # BLAKE2b takes keys of up to 64 bytes; a longer secret is hashed down to one.
        self._secret = secret if len(secret) <= 64 else hashlib.blake2b(secret).digest()
        # The MAC state after the key and a key expression, per key expression: a
        # tag then costs one copy and the message (the key block is hashed once).
        self._prefixes: dict[str, hashlib.blake2b] = {}

    @classmethod
    def from_file(cls, path: str | Path) -> TeamKey:
        """The key file's contents, stripped of surrounding whitespace (any text or bytes).

        Generate one with ``python -c "import secrets; print(secrets.token_hex(32))" > team.key``
        (``MAKE_KEY``), or take the one ``coopnav-sim world`` makes for its run.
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

    @classmethod
    def make_file(cls, path: str | Path) -> TeamKey:
        """A new random key (32 bytes, as hex text) written to ``path``, readable by its
        owner only (a previous file there is replaced)."""
        p = Path(path)
        text = secrets.token_hex(32)
        try:
            fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(fd, "w") as f:
                os.fchmod(f.fileno(), 0o600)
                f.write(text + "\n")
        except OSError as exc:
            raise TeamKeyError(f"{p}: cannot write team key: {exc.strerror}") from None
        return cls(text.encode())

    def sign(self, key_expr: str, payload: bytes) -> bytes:
        prefix = self._prefixes.get(key_expr)
        if prefix is None:
            prefix = hashlib.blake2b(key_expr.encode(), key=self._secret, digest_size=TAG_BYTES)
            prefix.update(b"\0")
            if len(self._prefixes) < _MAX_PREFIXES:
                self._prefixes[key_expr] = prefix
        mac = prefix.copy()
        mac.update(payload)
        return mac.digest()

    def verify(self, key_expr: str, payload: bytes, tag: bytes | None) -> bool:
        if tag is None or len(tag) != TAG_BYTES:
            return False
        return hmac.compare_digest(self.sign(key_expr, payload), tag)


def seal(key: TeamKey | None, key_expr: str, data: bytes) -> bytes:
    """The payload to publish: the message, followed by its tag when the team has a key."""
    return data if key is None else data + key.sign(key_expr, data)


def unseal(key: TeamKey | None, key_expr: str, payload: bytes) -> bytes | None:
    """The message inside a received payload, or ``None`` if its tag is missing or wrong."""
    if key is None:
        return payload
    data, tag = payload[:-TAG_BYTES], payload[-TAG_BYTES:]
    if len(payload) <= TAG_BYTES or not key.verify(key_expr, data, tag):
        return None
    return data
