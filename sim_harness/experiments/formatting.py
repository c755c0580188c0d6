"""How the experiments' tables show numbers and reruns."""

from __future__ import annotations

import math
from typing import Any


def fmt(x: Any, pct: bool = False, digits: int = 1) -> str:
    if x is None:
        return "–"
    if isinstance(x, float) and math.isnan(x):
        return "–"
    if pct:
        return f"{100 * x:.0f}%"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def runs_note(runs: int, wall_s: float, rerun: int = 0, kept: int = 0) -> str:
    """``54 runs in 590 s``; with ``kept`` runs taken from an earlier command
    (``--resume``), ``54 runs (50 kept from an earlier command); 4 in 40 s``."""
    if not kept:
        return f"{runs} runs in {wall_s:.0f} s{rerun_note(rerun)}"
    return (
        f"{runs} runs ({kept} kept from an earlier command); {runs - kept} in {wall_s:.0f} s"
        f"{rerun_note(rerun)}"
    )


def rerun_note(rerun: int) -> str:
    """`` (2 runs started again: their worker died)``, or nothing."""
    if not rerun:
        return ""
    return f" ({rerun} run{'s' if rerun != 1 else ''} started again: their worker died)"
