"""Where the robots sit on the payload, for a team of any size.

Robots face the payload's forward axis and sit under its edge, half outside.
A team of three is a triangle (one robot at the front, two at the rear
corners); larger teams put a third of the robots on each end and the rest
along the sides. The payload grows with the team: its area scales with the
number of robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coopnav.core.types import Mounting

ROBOT_HALF_LENGTH_M = 0.10
ROBOT_HALF_WIDTH_M = 0.07
BASE_PAYLOAD_M = (1.0, 0.6)


@dataclass(frozen=True)
class RobotPlace:
    mounting: Mounting
    outward_rad: float  # direction the robot's sensors face, relative to the payload


@dataclass(frozen=True)
class TeamLayout:
    payload_length_m: float
    payload_width_m: float
    places: tuple[RobotPlace, ...]

    @property
    def n(self) -> int:
        return len(self.places)

    def extent_m(self) -> float:
        """Largest distance across the team (payload plus protruding robots)."""
        pts = []
        for p in self.places:
            m = p.mounting
            for dx in (-ROBOT_HALF_LENGTH_M, ROBOT_HALF_LENGTH_M):
                for dy in (-ROBOT_HALF_WIDTH_M, ROBOT_HALF_WIDTH_M):
                    pts.append((m.x_m + dx, m.y_m + dy))
        hl, hw = self.payload_length_m / 2, self.payload_width_m / 2
        pts += [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)]
        a = np.array(pts)
        return float(max(np.hypot(*(a[i] - a[j])) for i in range(len(a)) for j in range(i)))

    def radius_m(self) -> float:
        """Largest distance of any part of the team from the payload centre (robots
        at any mounting yaw: their half-diagonal added to their mounting distance)."""
        hl, hw = self.payload_length_m / 2, self.payload_width_m / 2
        robot = math.hypot(ROBOT_HALF_LENGTH_M, ROBOT_HALF_WIDTH_M)
        reach = [math.hypot(p.mounting.x_m, p.mounting.y_m) + robot for p in self.places]
        return max([math.hypot(hl, hw), *reach])


def _spread(n: int, half_span: float) -> list[float]:
    if n == 1:
        return [0.0]
    return list(np.linspace(-half_span, half_span, n))


def _side_positions(n: int, half_length: float, reverse: bool) -> list[float]:
    """x of robots along a long side: the middle for one, else spread over 60% of it.
    Listed so that robot numbers run counter-clockwise around the payload."""
    if n <= 0:
        return []
    xs = (
        [0.0]
        if n == 1
        else [float(v) for v in np.linspace(-0.6 * half_length, 0.6 * half_length, n)]
    )
    return xs[::-1] if reverse else xs


MIN_TEAM = 2
MAX_TEAM = 64  # the largest team a run, a bench or a sweep takes
LONE_ROBOT = (
    "the payload rests on the robots that carry it, and a lone robot at one edge leaves "
    "the rest of it dragging on the ground: the robot does not move it"
)


def team_layout(n: int) -> TeamLayout:
    if n < MIN_TEAM:
        raise ValueError(f"a team needs at least {MIN_TEAM} robots, got {n}: {LONE_ROBOT}")
    scale = math.sqrt(max(1.0, n / 3.0))
    length, width = BASE_PAYLOAD_M[0] * scale, BASE_PAYLOAD_M[1] * scale
    hl, hw = length / 2, width / 2
    if n == 1:
        n_front, n_rear = 1, 0
    elif n == 2:
        n_front, n_rear = 1, 1
    elif n == 3:
        n_front, n_rear = 1, 2
    else:
        n_front = math.ceil(n / 3)
        n_rear = math.ceil((n - n_front) / 2)
    n_side = n - n_front - n_rear
    n_left = math.ceil(n_side / 2)
    places: list[RobotPlace] = []
    edge_span = hw - ROBOT_HALF_WIDTH_M - 0.02
    for y in _spread(n_front, edge_span):
        places.append(RobotPlace(Mounting(hl, float(y), hl, half_width_m=hw), 0.0))
    for x in _side_positions(n_left, hl, reverse=True):
        places.append(RobotPlace(Mounting(x, hw, hl, half_width_m=hw), math.pi / 2))
    for y in reversed(_spread(n_rear, edge_span)):
        places.append(RobotPlace(Mounting(-hl, float(y), hl, half_width_m=hw), math.pi))
    n_right = n_side - n_left
    for x in _side_positions(n_right, hl, reverse=False):
        places.append(RobotPlace(Mounting(x, -hw, hl, half_width_m=hw), -math.pi / 2))
    return TeamLayout(length, width, tuple(places))
