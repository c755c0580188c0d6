"""Go-to-goal and avoid-obstacle behaviours, and the paper's Eq. 1 and Eq. 2."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from coopnav.core.config import SensingConfig
from coopnav.core.geometry import blend, wrap
from coopnav.core.types import LightReading, Mounting, ObstacleEstimate, RangeScan


def proximity_weight(d_obs_m: float | None, d_max_m: float) -> float:
    """Eq. 1 (reconstructed): w = clip(1 - d_obs/d_max, 0, 1); 0 when nothing is seen."""
    if d_obs_m is None or not math.isfinite(d_obs_m):
        return 0.0
    return min(1.0, max(0.0, 1.0 - d_obs_m / d_max_m))


def nearest_return(scan: RangeScan, d_max_m: float) -> tuple[float, float] | None:
    """(bearing in the sensor frame, range) of the nearest return within ``d_max_m``.

    Non-finite or negative ranges are treated as no return.
    """
    ranges = scan.ranges_m
    if ranges.size == 0:
        return None
    valid = np.where((ranges >= 0.0) & (ranges < d_max_m), ranges, np.inf)
    i = int(np.argmin(valid))
    d = float(valid[i])
    if not math.isfinite(d):
        return None
    return float(scan.angles_rad[i]), d


def obstacle_estimate(
    nearest: tuple[float, float] | None, yaw_rad: float, d_max_m: float, d_safe_m: float
) -> ObstacleEstimate | None:
    """The world-frame obstacle estimate from ``nearest_return``'s result."""
    if nearest is None:
        return None
    angle, d = nearest
    return ObstacleEstimate(
        theta_obs_rad=wrap(yaw_rad + angle),
        d_obs_m=d,
        weight=proximity_weight(d, d_max_m),
        too_close=d < d_safe_m,
    )


def nearest_obstacle(
    scan: RangeScan, yaw_rad: float, d_max_m: float, d_safe_m: float
) -> ObstacleEstimate | None:
    """Avoid-obstacle perception: the nearest return within ``d_max_m``, in the world frame.

    Non-finite or negative ranges are treated as no return.
    """
    return obstacle_estimate(nearest_return(scan, d_max_m), yaw_rad, d_max_m, d_safe_m)


def goal_bearing(light: LightReading | None, yaw_rad: float) -> float | None:
    """Go-to-goal perception: world-frame bearing of the light, if seen."""
    if light is None or not math.isfinite(light.bearing_rad):
        return None
    return wrap(yaw_rad + light.bearing_rad)


def repulsion_angle(
    theta_obs_rad: float, theta_goal_rad: float | None, tangent_rad: float
) -> float:
    """Direction away from the obstacle: θ_obs + π, turned by ``tangent_rad`` toward the goal.

    With ``tangent_rad = 0`` this is the paper's pure repulsion. Turning it
    toward the goal's side makes the Eq. 2 blend go *around* an obstacle that
    lies straight on the way to the goal instead of stalling in front of it.
    """
    away = theta_obs_rad + math.pi
    if tangent_rad == 0.0 or theta_goal_rad is None:
        return wrap(away)
    side = 1.0 if wrap(theta_goal_rad - theta_obs_rad) >= 0.0 else -1.0
    return wrap(away - side * tangent_rad)


def obstacle_avoid_angle(theta_goal_rad: float, theta_away_rad: float, weight: float) -> float:
    """Eq. 2: blend the goal direction with the repulsion direction by proximity weight.

    Blended as unit vectors: θ_obs_avoid = dir((1 - w)·u(θ_goal) + w·u(θ_away)).
    """
    return blend(theta_goal_rad, theta_away_rad, weight)


def by_footprint(
    seen: ObstacleEstimate, mounting: Mounting, team_yaw_rad: float, sensing: SensingConfig
) -> ObstacleEstimate:
    """``seen`` judged by its distance from the whole team's footprint
    (``sensing.footprint_clearance``): how near the team is to it, whichever part is
    nearest, is what counts."""
    gap = mounting.clearance_m(
        seen.theta_obs_rad - team_yaw_rad, seen.d_obs_m, sensing.footprint_margin_m
    )
    if gap is None:
        return seen
    gap = max(0.0, min(gap, seen.d_obs_m))
    return dataclasses.replace(
        seen,
        d_obs_m=gap,
        weight=proximity_weight(gap, sensing.d_max_m),
        too_close=gap < sensing.d_safe_m,
    )
