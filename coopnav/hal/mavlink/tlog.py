"""Telemetry logs (.tlog): what a MAVLink end received and sent, packet by packet.

The format of MAVProxy, QGroundControl and pymavlink's ``mavlogfile``: each
packet is an 8-byte big-endian timestamp (µs since the epoch) followed by the
packet's bytes, so ``mavlogdump.py``, MAVExplorer or
``mavutil.mavlink_connection("x.tlog")`` read it back.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class Tlog:
    """Appends packets to a .tlog; flushed at least every ``flush_s`` and on close."""

    def __init__(self, path: str | Path, flush_s: float = 0.5) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._lock = threading.Lock()
        self._flush_s = flush_s
        self._next_flush = time.monotonic() + flush_s
        self.packets = 0

    def write(self, packet: bytes | bytearray, t_s: float | None = None) -> None:
        stamp = int((time.time() if t_s is None else t_s) * 1e6) & ~3
        with self._lock:
            if self._f.closed:
                return
            self._f.write(_STAMP.pack(stamp) + bytes(packet))
            self.packets += 1
            now = time.monotonic()
            if now >= self._next_flush:
                self._f.flush()
                self._next_flush = now + self._flush_s

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.close()
