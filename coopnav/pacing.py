"""A fixed grid of periods on this process's monotonic clock: the pacing of the
agent's unpaced control loop (coopnav.agent.cli), the firmware bridge's streams
and failsafes (firmware_bridge.bridge) and the world server's real-time steps
(sim_harness.serve.world_server).

The catch-up rule: a tick that starts late (woken late, or the machine busy) is
followed by one on the grid, so the rate holds; once more than a whole period
behind, the grid starts again from now instead of ticking back to back to catch
up. Restarting after every overrun instead would cost each late tick a period
and lower the rate on a busy machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Pacer:
    """Ticks every ``period_s`` on ``clock`` (default: ``time.monotonic``), starting now."""

    def __init__(self, period_s: float, clock: Callable[[], float] | None = None) -> None:
        if not period_s > 0.0:
            raise ValueError(f"a pacing period must be positive, got {period_s}")
        self.period_s = period_s
        self.clock = clock if clock is not None else time.monotonic
        self.next_s = self.clock()
        self.restarts = 0  # how often the grid started again (more than a period behind)

    def advance(self) -> float:
        """The next tick's time: one period after the last one, or now when that is more
        than a period past already (the grid starts again)."""
        self.next_s += self.period_s
        now = self.clock()
        if now - self.next_s > self.period_s:
            self.next_s = now
            self.restarts += 1
        return self.next_s

    def wait(self, sleep: Callable[[float], object] | None = None) -> None:
        """Advance, and sleep until the next tick's time (``sleep(seconds)``: default
        ``time.sleep``; an ``Event.wait`` wakes early when set)."""
        delay = self.advance() - self.clock()
        if delay > 0.0:
            (sleep or time.sleep)(delay)
