"""The benchmarks' target verdicts (benchmarks/targets.py)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "bench_targets", Path(__file__).parents[1] / "benchmarks" / "targets.py"
)
assert _spec is not None and _spec.loader is not None
targets = importlib.util.module_from_spec(_spec)
sys.modules["bench_targets"] = targets  # dataclasses look their module up
_spec.loader.exec_module(targets)
Target = targets.Target


def test_a_target_met_is_met_whatever_the_baseline() -> None:
    t = Target("rtf_3", ">=", 20.0, 21.5, 18.0, "bare_rtf_3")
    assert t.verdict == targets.MET
    assert t.line() == "rtf_3 >= 20: 21.5, met"


def test_a_target_the_baseline_misses_is_out_of_reach() -> None:
    t = Target("rtf_3", ">=", 20.0, 6.2, 13.0, "bare_rtf_3")
    assert t.verdict == targets.OUT_OF_REACH
    assert "out of reach on this machine" in t.line()
    assert "bare_rtf_3 is 13" in t.line()


def test_a_target_the_baseline_meets_but_the_code_misses_is_not_met() -> None:
    t = Target("round_15_ms", "<", 5.0, 7.5, 4.0, "round_15_zenoh_scoped_ms")
    assert t.verdict == targets.NOT_MET
    assert t.line() == "round_15_ms < 5: 7.5, not met"


def test_a_ratio_without_a_baseline_is_met_or_not() -> None:
    assert Target("overhead_3", "<=", 1.5, 1.5).verdict == targets.MET
    assert Target("overhead_3", "<=", 1.5, 1.51).verdict == targets.NOT_MET


def test_strict_bounds_are_strict() -> None:
    assert Target("bus_p99_us", "<", 1000.0, 1000.0).verdict == targets.NOT_MET
    # The baseline exactly at a strict bound misses it too.
    t = Target("bus_p99_us", "<", 1000.0, 1200.0, 1000.0, "zenoh_p99_us")
    assert t.verdict == targets.OUT_OF_REACH


def test_report_prints_each_line_and_gives_verdicts_by_name(
    capsys: pytest.CaptureFixture[str],
) -> None:
    verdicts = targets.report(
        "targets:", [Target("a", ">=", 1.0, 2.0), Target("b", "<", 1.0, 2.0, 3.0, "bare_b")]
    )
    assert capsys.readouterr().out.splitlines() == [
        "targets:",
        "  a >= 1: 2, met",
        "  b < 1: 2, out of reach on this machine: the baseline bare_b is 3 in the same run",
    ]
    assert verdicts == {"a": targets.MET, "b": targets.OUT_OF_REACH}


def test_bad_targets_are_refused_with_their_name() -> None:
    with pytest.raises(ValueError, match="target x: unknown comparison '=='"):
        Target("x", "==", 1.0, 1.0)
    with pytest.raises(ValueError, match="target x: a limit needs the baseline's name"):
        Target("x", "<", 1.0, 1.0, 2.0)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_the_latency_benchmarks_cpu_time_of_a_process_is_its_own_count(monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parents[1] / "benchmarks"))
    import os
    import time

    import transport_latency

    pid = [os.getpid()]
    c0, p0 = transport_latency.cpu_ms(pid), time.process_time()
    while time.process_time() - p0 < 0.3:  # busy: user time
        pass
    c1, p1 = transport_latency.cpu_ms(pid), time.process_time()
    assert c0 is not None and c1 is not None
    # /proc counts in clock ticks (10 ms): the same 300 ms to within a few ticks.
    assert abs((c1 - c0) - (p1 - p0) * 1e3) < 40.0
    assert transport_latency.cpu_ms([2**22 + 12345]) is None  # no such process
