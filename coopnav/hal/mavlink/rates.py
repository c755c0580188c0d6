"""The rates a robot really sends its streams at, for staleness windows that follow them
(three periods of each stream, measured) rather than fixed numbers."""

from __future__ import annotations

STALE_PERIODS = 3.0  # a stream is stale after this many of its measured periods
MAX_FRESH_S = 5.0


class RateMeter:
    """Each stream's period as received (a running mean of the gaps between arrivals), for
    staleness windows that follow what the robot really sends."""

    def __init__(self) -> None:
        self._last: dict[str, float] = {}
        self._period: dict[str, float] = {}

    def arrived(self, stream: str, t: float) -> None:
        last = self._last.get(stream)
        self._last[stream] = t
        if last is None or t <= last:
            return
        gap = t - last
        old = self._period.get(stream)
        self._period[stream] = gap if old is None else 0.8 * old + 0.2 * gap

    def window(self, stream: str, floor_s: float) -> float:
        """How long a reading of ``stream`` stays usable: three of its periods, at least
        ``floor_s`` and at most MAX_FRESH_S."""
        p = self._period.get(stream)
        return floor_s if p is None else min(MAX_FRESH_S, max(floor_s, STALE_PERIODS * p))

    def rates_hz(self) -> dict[str, float]:
        return {k: round(1.0 / v, 2) for k, v in sorted(self._period.items()) if v > 0}
