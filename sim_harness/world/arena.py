"""Arenas are data: size, circular obstacles, start pose, goals, goal radius, light.

Coordinates in metres, origin at one corner of the arena. The light sits at
the goal, raised by ``light_height_m``, unless a goal names its own light.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from coopnav.config_files import load_model


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Obstacle(_M):
    x_m: float = Field(allow_inf_nan=False)
    y_m: float = Field(allow_inf_nan=False)
    radius_m: float = Field(gt=0.0, le=10.0)


class Pose(_M):
    x_m: float = Field(allow_inf_nan=False)
    y_m: float = Field(allow_inf_nan=False)
    yaw_deg: float = Field(0.0, allow_inf_nan=False)


class Light(_M):
    x_m: float = Field(allow_inf_nan=False)
    y_m: float = Field(allow_inf_nan=False)
    z_m: float = Field(1.0, gt=0.0, le=50.0)


class Goal(_M):
    x_m: float = Field(allow_inf_nan=False)
    y_m: float = Field(allow_inf_nan=False)
    light: Light | None = None


class Arena(_M):
    name: str = Field(min_length=1, max_length=200)
    size_m: tuple[float, float]
    obstacles: tuple[Obstacle, ...] = ()
    start: Pose
    goals: tuple[Goal, ...] = Field(min_length=1)
    goal_radius_m: float = Field(1.0, gt=0.0, le=20.0)
    light_height_m: float = Field(1.0, gt=0.0, le=50.0)

    @model_validator(mode="after")
    def _inside(self) -> Arena:
        w, h = self.size_m
        if not (1.0 <= w <= 500.0 and 1.0 <= h <= 500.0):
            raise ValueError(f"size_m must be between 1 and 500 m on each side, got {self.size_m}")

        def check(label: str, x: float, y: float) -> None:
            if not (0.0 <= x <= w and 0.0 <= y <= h):
                raise ValueError(f"{label} at ({x}, {y}) is outside the arena (0..{w}, 0..{h})")

        check("start", self.start.x_m, self.start.y_m)
        for k, g in enumerate(self.goals):
            check(f"goals[{k}]", g.x_m, g.y_m)
        for k, o in enumerate(self.obstacles):
            check(f"obstacles[{k}]", o.x_m, o.y_m)
            if math.hypot(o.x_m - self.start.x_m, o.y_m - self.start.y_m) < o.radius_m + 0.8:
                raise ValueError(f"obstacles[{k}] overlaps the start (the team needs 0.8 m)")
        return self

    def light_for(self, goal_index: int) -> Light:
        g = self.goal(goal_index)
        return g.light or Light(x_m=g.x_m, y_m=g.y_m, z_m=self.light_height_m)

    def goal(self, goal_index: int) -> Goal:
        if not 0 <= goal_index < len(self.goals):
            raise ValueError(
                f"goal {goal_index} does not exist: arena {self.name!r} has "
                f"{len(self.goals)} goal(s), numbered 0..{len(self.goals) - 1}"
            )
        return self.goals[goal_index]

    def distance_to_goal(self, goal_index: int) -> float:
        g = self.goal(goal_index)
        return math.hypot(g.x_m - self.start.x_m, g.y_m - self.start.y_m)

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json", exclude_none=True), indent=2)


def load_arena(path: str | Path) -> Arena:
    """Load and validate an arena file; ConfigError names the file, field and problem."""
    return load_model(Arena, path)


def random_arena(
    seed: int,
    size_range_m: tuple[float, float] = (20.0, 30.0),
    n_goals: int = 5,
    min_gap_m: float = 2.5,
    density: float = 0.06,
    radius_range_m: tuple[float, float] = (0.3, 0.8),
) -> Arena:
    """A seeded random arena in which obstacles leave gaps of at least ``min_gap_m``.

    The start is near one corner facing the arena's centre; goals lie in the
    far half. ``density`` is obstacles per square metre of free candidate area
    before rejection.
    """
    rng = np.random.default_rng(seed)
    w = float(rng.uniform(*size_range_m))
    h = float(rng.uniform(*size_range_m))
    start = (2.0, 2.0)
    goals: list[tuple[float, float]] = []
    attempts = 0
    while len(goals) < n_goals and attempts < 10000:
        attempts += 1
        x, y = float(rng.uniform(2.0, w - 2.0)), float(rng.uniform(2.0, h - 2.0))
        if math.hypot(x - start[0], y - start[1]) < 0.55 * math.hypot(w, h):
            continue
        if any(math.hypot(x - gx, y - gy) < 3.0 for gx, gy in goals):
            continue
        goals.append((round(x, 2), round(y, 2)))
    if len(goals) < n_goals:
        raise ValueError(
            f"could not place {n_goals} goals 3 m apart in the far half of a "
            f"{w:.1f} x {h:.1f} m arena (placed {len(goals)}); use a larger "
            f"arena or fewer goals"
        )
    obstacles: list[tuple[float, float, float]] = []
    target = int(density * w * h)
    attempts = 0
    while len(obstacles) < target and attempts < 50 * target + 100:
        attempts += 1
        r = float(rng.uniform(*radius_range_m))
        x, y = float(rng.uniform(r, w - r)), float(rng.uniform(r, h - r))
        if math.hypot(x - start[0], y - start[1]) < r + 2.5:
            continue
        if any(math.hypot(x - gx, y - gy) < r + 2.0 for gx, gy in goals):
            continue
        if any(math.hypot(x - ox, y - oy) < r + orad + min_gap_m for ox, oy, orad in obstacles):
            continue
        obstacles.append((round(x, 2), round(y, 2), round(r, 2)))
    cx, cy = w / 2, h / 2
    yaw = math.degrees(math.atan2(cy - start[1], cx - start[0]))
    return Arena(
        name=f"random-{seed}",
        size_m=(round(w, 2), round(h, 2)),
        obstacles=tuple(Obstacle(x_m=x, y_m=y, radius_m=r) for x, y, r in obstacles),
        start=Pose(x_m=start[0], y_m=start[1], yaw_deg=round(yaw, 1)),
        goals=tuple(Goal(x_m=x, y_m=y) for x, y in goals),
        goal_radius_m=1.0,
    )


def min_gap_m(arena: Arena) -> float:
    """Smallest surface-to-surface gap between two obstacles (inf with fewer than two)."""
    obs = arena.obstacles
    best = math.inf
    for i in range(len(obs)):
        for j in range(i + 1, len(obs)):
            a, b = obs[i], obs[j]
            best = min(best, math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) - a.radius_m - b.radius_m)
    return best
