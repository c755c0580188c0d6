"""Small helpers for running coopnav's processes on one machine: their console scripts,
free loopback ports and a process's resident memory (used by ``coopnav-sim hil``, the
process team, the benchmarks and the tests)."""

from __future__ import annotations

import shutil
import socket
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def tool(name: str) -> str:
    """The console script next to this interpreter (a venv's), else on PATH."""
    here = BIN / name
    return str(here) if here.exists() else (shutil.which(name) or name)


def free_tcp_port() -> int:
    """A TCP port on loopback that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    """A UDP port on loopback that nothing is bound to now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_mb(pid: int) -> float:
    """Process ``pid``'s resident memory (MB), from /proc (Linux); NaN when not reported."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")
