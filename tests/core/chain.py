"""A chain of controllers exchanging messages with one round of latency (no physics)."""

from __future__ import annotations

import math

import numpy as np

from coopnav.core import (
    ControllerConfig,
    LightReading,
    Mounting,
    Perception,
    RangeScan,
    RobotController,
)

DT = 1.0 / 60.0


def scan_with_obstacle(bearing_rad: float | None, distance_m: float) -> RangeScan:
    angles = np.linspace(-math.pi / 2, math.pi / 2, 25)
    ranges = np.full(angles.shape, np.inf)
    if bearing_rad is not None:
        ranges[int(np.argmin(np.abs(angles - bearing_rad)))] = distance_m
    return RangeScan(angles, ranges)


class Chain:
    """Robot i hears robots i-1 and i+1 (at most two neighbours)."""

    def __init__(
        self,
        n: int,
        cfg: ControllerConfig | None = None,
        initial_headings: list[float] | None = None,
    ) -> None:
        self.cfg = cfg or ControllerConfig()
        init = initial_headings or [0.0] * n
        self.robots = [
            RobotController(
                i,
                Mounting(x_m=0.5 - i / max(1, n - 1), y_m=0.0, half_length_m=0.5),
                self.cfg,
                initial_heading_rad=init[i],
            )
            for i in range(n)
        ]
        self.t = 0.0
        self.outputs = []

    def neighbours_of(self, i: int):
        out = []
        for j in (i - 1, i + 1):
            if 0 <= j < len(self.robots) and self.robots[j].message is not None:
                out.append(self.robots[j].message)
        return out

    def round(self, perceptions: list[Perception]):
        inbox = [self.neighbours_of(i) for i in range(len(self.robots))]
        self.outputs = [
            r.step(p, nb, self.t) for r, p, nb in zip(self.robots, perceptions, inbox, strict=True)
        ]
        self.t += DT
        return self.outputs

    @property
    def headings(self) -> list[float]:
        return [r.theta_social_rad for r in self.robots]


def perception(
    yaw: float = 0.0,
    goal_rel: float | None = None,
    obstacle_rel: float | None = None,
    d_obs: float = 1.0,
) -> Perception:
    light = LightReading(goal_rel) if goal_rel is not None else None
    return Perception(yaw_rad=yaw, scan=scan_with_obstacle(obstacle_rel, d_obs), light=light)
