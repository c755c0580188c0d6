"""Circular geometry: angles are radians, world frame, counter-clockwise positive.

Everything that averages or blends headings goes through unit vectors, so that
-179° and +179° average to 180°, never to 0°.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

TWO_PI = 2.0 * math.pi


def wrap(angle_rad: float) -> float:
    """Wrap an angle to [-π, π)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def angle_diff(a_rad: float, b_rad: float) -> float:
    """Signed smallest rotation from b to a, in [-π, π)."""
    return wrap(a_rad - b_rad)


def blend(a_rad: float, b_rad: float, t: float) -> float:
    """Move from heading ``a`` toward heading ``b`` by fraction ``t`` as unit vectors.

    ``t = 0`` returns ``a``, ``t = 1`` returns ``b``. When the weighted vectors
    cancel (``a`` and ``b`` opposite and ``t = 0.5``) ``a`` is kept: the blend
    never invents a direction neither input asked for.
    """
    x = (1.0 - t) * math.cos(a_rad) + t * math.cos(b_rad)
    y = (1.0 - t) * math.sin(a_rad) + t * math.sin(b_rad)
    if x * x + y * y < 1e-18:
        return wrap(a_rad)
    return math.atan2(y, x)


def circular_mean(angles_rad: Sequence[float], weights: Sequence[float] | None = None) -> float:
    """Weighted circular mean. Raises ValueError for no angles or no positive weight."""
    if not angles_rad:
        raise ValueError("circular_mean needs at least one angle")
    if weights is None:
        weights = [1.0] * len(angles_rad)
    if len(weights) != len(angles_rad):
        raise ValueError(f"{len(angles_rad)} angles but {len(weights)} weights")
    x = y = total = 0.0
    for a, w in zip(angles_rad, weights, strict=True):
        if w < 0.0:
            raise ValueError(f"weights must be non-negative, got {w}")
        x += w * math.cos(a)
        y += w * math.sin(a)
        total += w
    if total <= 0.0:
        raise ValueError("circular_mean needs at least one positive weight")
    if x * x + y * y < 1e-18 * total * total:
        # Perfectly balanced opposite headings: keep the most influential one.
        best = max(range(len(angles_rad)), key=lambda i: weights[i])
        return wrap(angles_rad[best])
    return math.atan2(y, x)


def mean_resultant_length(angles_rad: Sequence[float]) -> float:
    """Length R in [0, 1] of the mean unit vector (1 = all equal)."""
    if not angles_rad:
        raise ValueError("mean_resultant_length needs at least one angle")
    n = len(angles_rad)
    x = sum(math.cos(a) for a in angles_rad) / n
    y = sum(math.sin(a) for a in angles_rad) / n
    return min(1.0, math.hypot(x, y))


def circular_std(angles_rad: Sequence[float]) -> float:
    """Circular standard deviation sqrt(-2 ln R), radians (0 when all agree)."""
    r = mean_resultant_length(angles_rad)
    if r <= 1e-12:
        return math.inf
    return math.sqrt(max(0.0, -2.0 * math.log(r)))
