"""The period grid shared by the agent, the bridge and the world server (coopnav.pacing)."""

from __future__ import annotations

import itertools

import pytest

from coopnav.pacing import Pacer


def _ticks(work: list[float], period: float) -> tuple[list[float], Pacer]:
    """Tick starts on a virtual clock: each tick takes ``work[k]``, then the pacer waits."""
    clock = [0.0]

    def sleep(s: float) -> None:
        clock[0] += s

    pacer = Pacer(period, clock=lambda: clock[0])
    starts = []
    for w in work:
        starts.append(clock[0])
        clock[0] += w
        pacer.wait(sleep)
    return starts, pacer


def test_late_ticks_do_not_lower_the_rate() -> None:
    # Every 10th tick takes 1.4 periods: the next starts at once, the one after on the grid.
    period = 0.010
    starts, pacer = _ticks([0.014 if k % 10 == 9 else 0.002 for k in range(300)], period)
    assert (starts[-1] - starts[0]) / (len(starts) - 1) == pytest.approx(period, abs=1e-9)
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert max(gaps) == pytest.approx(0.014) and pacer.restarts == 0


def test_a_stall_of_more_than_a_period_starts_the_grid_again() -> None:
    period = 0.010
    work = [0.035 if k == 50 else 0.002 for k in range(100)]
    starts, pacer = _ticks(work, period)
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps[50] == pytest.approx(0.035)  # the stall itself
    assert all(g == pytest.approx(period) for g in gaps[51:])  # no burst to catch up
    assert pacer.restarts == 1


def test_a_pacer_needs_a_positive_period() -> None:
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="positive"):
            Pacer(bad)
