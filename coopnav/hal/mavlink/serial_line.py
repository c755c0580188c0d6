"""A serial cable between two processes on one machine, at a real baud rate.

Two pseudo-terminal pairs: each end opens its slave's path as a serial port
(``/dev/pts/N``, as a USB serial adapter's ``/dev/ttyUSB0``); a relay thread per
direction copies bytes between the two masters no faster than the line would
carry them (8N1: ten bits a byte). Bytes offered faster than that queue up,
as in a UART's buffer, so a stream set that does not fit the baud rate shows as
a growing delay. The slaves stay open here, so an end that closes and reopens
its port does not hang the line up.
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field


@dataclass
class Direction:
    """One direction of the line and what it carried."""

    name: str
    bytes: int = 0
    overrun: int = 0  # bytes lost because the receiving end was not reading
    max_delay_s: float = 0.0  # the longest a write waited for the line
    arrivals: deque[tuple[float, int]] = field(default_factory=deque)


class SerialLine:
    def __init__(self, baud: int = 57600) -> None:
        if baud <= 0:
            raise ValueError(f"baud must be positive, got {baud}")
        self.baud = baud
        self._fds: list[int] = []
        self.a_master, a_slave = self._pair()
        self.b_master, b_slave = self._pair()
        self.a_path, self.b_path = os.ttyname(a_slave), os.ttyname(b_slave)
        self.a_to_b = Direction("a→b")
        self.b_to_a = Direction("b→a")
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._threads = [
            threading.Thread(
                target=self._relay, args=(self.a_master, self.b_master, self.a_to_b), daemon=True
            ),
            threading.Thread(
                target=self._relay, args=(self.b_master, self.a_master, self.b_to_a), daemon=True
            ),
        ]
        for t in self._threads:
            t.start()

    def _pair(self) -> tuple[int, int]:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._fds += [master, slave]
        return master, slave

    def _relay(self, src: int, dst: int, d: Direction) -> None:
        """Bytes from ``src`` to ``dst``, no faster than the line carries them."""
        byte_s = 10.0 / self.baud
        buf = bytearray()
        line_free = time.monotonic()  # when the line has carried everything sent so far
        received = sent = 0
        while not self._stop.is_set():
            timeout = 0.05 if not buf else 0.002
            r, _, _ = select.select([src], [], [], timeout)
            now = time.monotonic()
            if r:
                try:
                    data = os.read(src, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data:
                    buf += data
                    received += len(data)
                    d.arrivals.append((now, received))
            if not buf:
                line_free = now  # an idle line banks no time
                continue
            n = min(len(buf), int((now - line_free) / byte_s))
            if n <= 0:
                continue
            try:
                written = os.write(dst, bytes(buf[:n]))
            except (BlockingIOError, OSError):
                written = 0
            d.overrun += n - written  # the far end is not reading: a UART overrun
            del buf[:n]
            sent += n
            d.bytes += n
            line_free += n * byte_s
            while d.arrivals and d.arrivals[0][1] <= sent:
                t_in, _ = d.arrivals.popleft()
                d.max_delay_s = max(d.max_delay_s, now - t_in)

    def restart_counts(self) -> None:
        """Count from now (e.g. past a connecting agent's parameter burst)."""
        self._t0 = time.monotonic()
        for d in (self.a_to_b, self.b_to_a):
            d.bytes, d.max_delay_s = 0, 0.0

    def utilisation(self) -> dict[str, float]:
        """Each direction's share of the line's capacity since it opened."""
        elapsed = max(1e-9, time.monotonic() - self._t0)
        cap = self.baud / 10.0 * elapsed
        return {d.name: d.bytes / cap for d in (self.a_to_b, self.b_to_a)}

    def counters(self) -> dict[str, object]:
        return {
            "baud": self.baud,
            "utilisation": {k: round(v, 4) for k, v in self.utilisation().items()},
            "bytes": {d.name: d.bytes for d in (self.a_to_b, self.b_to_a)},
            "overrun": {d.name: d.overrun for d in (self.a_to_b, self.b_to_a)},
            "max_delay_ms": {
                d.name: round(d.max_delay_s * 1e3, 1) for d in (self.a_to_b, self.b_to_a)
            },
        }

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        for fd in self._fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        self._fds = []
