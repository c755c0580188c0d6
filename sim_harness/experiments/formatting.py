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


def rerun_note(rerun: int) -> str:
    """`` (2 runs started again: their worker died)``, or nothing."""
    if not rerun:
        return ""
    return f" ({rerun} run{'s' if rerun != 1 else ''} started again: their worker died)"
