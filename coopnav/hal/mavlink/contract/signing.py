"""MAVLink 2 signing that a forged packet cannot lock out (``harden_signing``): the key
file, the signing clock and the counters of refused packets."""

from __future__ import annotations

import hashlib
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from types import MethodType
from typing import Any


# -- MAVLink 2 signing ----------------------------------------------------------
class SigningKeyError(ValueError):
    """The signing key file is missing or not a 32-byte key."""


def read_signing_key(path: str | Path) -> bytes:
    """A 32-byte MAVLink 2 signing key from a file: 64 hex digits (whitespace ignored),
    or 32 raw bytes."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"--signing-key {p}: {exc.strerror or exc}") from None
    text = raw.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = raw
    if len(key) != 32:
        raise SigningKeyError(
            f"--signing-key {p}: need a 32-byte key (64 hex digits), got {len(key)} bytes"
        )
    return key


SIGNING_EPOCH_S = 1420070400  # MAVLink 2 signing timestamps: 10 µs units since 2015


def signing_now() -> int:
    return int((time.time() - SIGNING_EPOCH_S) * 100_000)


@dataclass
class SigningCounters:
    good: int = 0
    forged: int = 0  # the signature does not verify
    replayed: int = 0  # a valid signature, but not newer than the stream's last
    stale_stream: int = 0  # a new stream whose timestamp is over a minute old
    unsigned: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


_SIGN_TS = struct.Struct("<IH")


def harden_signing(conn: Any, key: bytes, counters: SigningCounters) -> None:
    """MAVLink 2 signing on ``conn`` with ``key``: outgoing packets signed, incoming
    packets accepted only with a valid signature.

    pymavlink's own check stores a stream's timestamp before it checks the
    signature, so one forged packet with a far-future timestamp makes every real
    packet after it "old". Here the signature is checked first and the stream's
    timestamp advanced only for a packet that verifies."""
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None)
    conn.mav.signing.timestamp = max(conn.mav.signing.timestamp, signing_now())

    def check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_comp: int) -> bool:
        s = mav.signing
        h = hashlib.sha256()
        h.update(s.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            counters.forged += 1
            return False
        tlow, thigh = _SIGN_TS.unpack(bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        stream = (msgbuf[-13], src_system, src_comp)
        last = s.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            counters.replayed += 1
            return False
        if last is None and timestamp + 6_000_000 < s.timestamp:
            counters.stale_stream += 1
            return False
        s.stream_timestamps[stream] = timestamp
        s.timestamp = max(s.timestamp, timestamp)
        counters.good += 1
        return True

    conn.mav.check_signature = MethodType(check_signature, conn.mav)
    # Unsigned packets: counted, then refused (pymavlink raises "Invalid signature").
    conn.mav.signing.allow_unsigned_callback = _RefuseCounted(counters)


class _RefuseCounted:
    """pymavlink asks this about every packet without a valid signature; a forged or
    replayed one is already counted by the check, an unsigned one is counted here."""

    def __init__(self, counters: SigningCounters) -> None:
        self.counters = counters
        self._seen = 0

    def __call__(self, mav: Any, _msg_id: int) -> bool:
        c = self.counters
        failed = c.forged + c.replayed + c.stale_stream
        if failed > self._seen:
            self._seen = failed  # a signed packet that failed its check
        else:
            c.unsigned += 1
        return False
