"""Each benchmark's targets against what it measured, and whether this machine can meet them.

An absolute target (a real-time factor, a latency) may be out of this
machine's reach whatever the code does: a full team run cannot be faster
than bare pybullet stepping the same world, and the bus cannot be faster
than bare Zenoh carrying the same traffic. Such a target names the same
run's baseline as its ``limit``; when the baseline itself misses the target,
the verdict says so instead of "not met".
"""

from __future__ import annotations

import operator
from collections.abc import Callable, Iterable
from dataclasses import dataclass

_OPS: dict[str, Callable[[float, float], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}

MET = "met"
NOT_MET = "not_met"
OUT_OF_REACH = "out_of_reach_here"


@dataclass(frozen=True)
class Target:
    """``name op bound`` (e.g. ``rtf_3 >= 20``) with the value measured.

    ``limit``: the value the same run's baseline reached, which bounds what any
    code can reach on this machine (``limit_name`` says which baseline)."""

    name: str
    op: str
    bound: float
    value: float
    limit: float | None = None
    limit_name: str = ""

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise ValueError(f"target {self.name}: unknown comparison {self.op!r}")
        if self.limit is not None and not self.limit_name:
            raise ValueError(f"target {self.name}: a limit needs the baseline's name")

    @property
    def verdict(self) -> str:
        holds = _OPS[self.op]
        if holds(self.value, self.bound):
            return MET
        if self.limit is not None and not holds(self.limit, self.bound):
            return OUT_OF_REACH
        return NOT_MET

    def line(self) -> str:
        head = f"{self.name} {self.op} {self.bound:g}: {self.value:.4g}"
        if self.verdict == MET:
            return f"{head}, met"
        if self.verdict == OUT_OF_REACH:
            return (
                f"{head}, out of reach on this machine: the baseline {self.limit_name} "
                f"is {self.limit:.4g} in the same run"
            )
        return f"{head}, not met"


def report(heading: str, targets: Iterable[Target]) -> dict[str, str]:
    """Print ``heading`` and a line per target; each target's verdict by name (for the
    benchmark's JSON line)."""
    targets = list(targets)
    print(heading)
    for t in targets:
        print(f"  {t.line()}")
    return {t.name: t.verdict for t in targets}
