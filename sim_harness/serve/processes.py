"""Small helpers for running coopnav's processes on one machine: their console scripts,
free loopback ports and a process's resident memory and CPU time (used by ``coopnav-sim
hil``, the process team, the benchmarks and the tests)."""

from __future__ import annotations

import os
import random
import shutil
import socket
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def tool(name: str) -> str:
    """The console script next to this interpreter (a venv's), else on PATH."""
    here = BIN / name
    return str(here) if here.exists() else (shutil.which(name) or name)


# Where the kernel draws ports for a bind to port 0 and for outgoing connections (Linux).
_EPHEMERAL = Path("/proc/sys/net/ipv4/ip_local_port_range")
_handed: set[int] = set()  # ports this process has handed out (not handed twice)


def _ephemeral_range() -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in _EPHEMERAL.read_text().split())
    except (OSError, ValueError):
        lo, hi = 32768, 60999  # Linux's default
    return lo, hi


def _free_port(kind: socket.SocketKind) -> int:
    """A loopback port nothing is bound to now, outside the kernel's ephemeral range: a
    port the kernel gave to a bind to port 0 goes back to its pool when the check
    closes, and any process's next outgoing connection or port-0 listener may take it
    before the process the port is for binds it (seen as a world's or a bridge's
    "address already in use"). Ports outside the range are only ever taken on request."""
    lo, hi = _ephemeral_range()
    pool = range(10000, lo) if lo > 11000 else range(hi + 1, 65536)
    rng = random.SystemRandom()
    for _ in range(200):
        port = rng.choice(pool)
        if port in _handed:
            continue
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        _handed.add(port)
        return port
    with socket.socket(socket.AF_INET, kind) as s:  # a crowded machine: the kernel's choice
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_tcp_port() -> int:
    """A TCP port on loopback that nothing listens on now (outside the ephemeral range)."""
    return _free_port(socket.SOCK_STREAM)


def free_udp_port() -> int:
    """A UDP port on loopback that nothing is bound to now (outside the ephemeral range)."""
    return _free_port(socket.SOCK_DGRAM)


def cpu_s(pid: int) -> float:
    """The CPU time process ``pid`` has used so far, user and system (s), from /proc
    (Linux), in clock ticks; OSError when there is no such process or no /proc."""
    # After the command's name in parentheses: utime and stime are the 12th and 13th.
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    """Process ``pid``'s resident memory (MB), from /proc (Linux); NaN when not reported."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")
