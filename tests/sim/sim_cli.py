"""``coopnav-sim`` as a user runs it: a separate process, its output captured."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping


def sim_cli(
    *args: str, timeout: float = 300, env: Mapping[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sim_harness.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=None if env is None else dict(env),
    )
