"""Perceptions for chains of controllers (the chain itself is
``sim_harness.cli.negotiate.Chain``)."""

from __future__ import annotations

import math

import numpy as np

from coopnav.core import LightReading, Perception, RangeScan
from sim_harness.cli.negotiate import Chain

__all__ = ["Chain", "perception", "scan_with_obstacle"]


def scan_with_obstacle(bearing_rad: float | None, distance_m: float) -> RangeScan:
    angles = np.linspace(-math.pi / 2, math.pi / 2, 25)
    ranges = np.full(angles.shape, np.inf)
    if bearing_rad is not None:
        ranges[int(np.argmin(np.abs(angles - bearing_rad)))] = distance_m
    return RangeScan(angles, ranges)


def perception(
    yaw: float = 0.0,
    goal_rel: float | None = None,
    obstacle_rel: float | None = None,
    d_obs: float = 1.0,
) -> Perception:
    light = LightReading(goal_rel) if goal_rel is not None else None
    return Perception(yaw_rad=yaw, scan=scan_with_obstacle(obstacle_rel, d_obs), light=light)
