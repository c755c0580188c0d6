"""Trap courses: dead ends that heading straight at the light leads into.

Each course is an ordinary arena (``Arena``): its walls are rows of upright
cylinders 2 cm apart, so range rays, the light's line of sight and contacts treat
them as any other obstacle. Every course puts the start, the trap's inside and
the goal on one line (the ``u-offset`` course's line runs inside the U beside
one arm), so a team that follows the light and its local view drives into the
trap and stays at its bottom: the local minimum of every reactive scheme.

The courses (``coopnav-sim bench traps``; docs/experiments.md draws them):

- ``u-3``, ``u-6``: a U 3 m and 6 m deep, 5 m wide inside, its opening toward the
  start, the goal 2.5 m behind its bottom;
- ``wall``: a wall 16 m long across the way, the goal 2.5 m behind its middle;
- ``lips``: a cup 4 m deep and 8 m wide whose lips turn inwards by 1.5 m, leaving
  a 5 m mouth;
- ``u-offset``: a U 4 m deep set 1.5 m off the straight line, the goal behind
  its bottom where one arm meets it;
- ``two-cups``: a cup 2.5 m deep, and 5 m behind it a second one, the goal behind
  the second.
"""

from __future__ import annotations

import itertools
import math

from sim_harness.world.arena import Arena, Goal, Obstacle, Pose

WALL_RADIUS_M = 0.25  # each post of a wall
# Between neighbouring posts' centres: 2 cm apart, so resting posts do not touch (an
# arena's obstacles are movable bodies), and nothing the size of a robot passes.
WALL_PITCH_M = 2 * WALL_RADIUS_M + 0.02
GOAL_BEHIND_M = 2.5  # from the trap's far wall to the goal
APPROACH_M = 5.0  # from the start to the trap's mouth
MARGIN_M = 7.0  # free space around the trap, for the way round it

Point = tuple[float, float]
# The team's speed on a clear straight line (3 and 6 robots, measured: 0.44-0.45 m/s).
CRUISE_MPS = 0.45


def wall(a: Point, b: Point) -> list[Point]:
    """Posts from ``a`` to ``b`` (both ends included), at least ``WALL_PITCH_M`` apart."""
    n = max(1, math.floor(math.dist(a, b) / WALL_PITCH_M))
    return [(a[0] + (b[0] - a[0]) * k / n, a[1] + (b[1] - a[1]) * k / n) for k in range(n + 1)]


def polyline(*points: Point) -> list[Point]:
    posts: list[Point] = []
    for a, b in itertools.pairwise(points):
        seg = wall(a, b)
        posts += seg[1:] if posts else seg
    return posts


def u_shape(mouth_x: float, depth: float, y_low: float, y_high: float) -> list[Point]:
    """A U opening toward -x: arms from ``mouth_x`` to ``mouth_x + depth`` at ``y_low``
    and ``y_high`` (the inside between them), and its bottom at ``mouth_x + depth``."""
    bottom = mouth_x + depth
    return polyline((mouth_x, y_low), (bottom, y_low), (bottom, y_high), (mouth_x, y_high))


def _course(name: str, posts: list[Point], start: Point, goal: Point) -> Arena:
    xs = [p[0] for p in posts] + [start[0], goal[0]]
    ys = [p[1] for p in posts] + [start[1], goal[1]]
    # Shift everything so the arena's corner is the origin, with room all round.
    dx, dy = MARGIN_M - min(xs), MARGIN_M - min(ys)
    w, h = max(xs) + dx + MARGIN_M, max(ys) + dy + MARGIN_M
    sx, sy = start[0] + dx, start[1] + dy
    gx, gy = goal[0] + dx, goal[1] + dy
    return Arena(
        name=f"trap-{name}",
        size_m=(round(w, 2), round(h, 2)),
        obstacles=tuple(
            Obstacle(x_m=round(x + dx, 3), y_m=round(y + dy, 3), radius_m=WALL_RADIUS_M)
            for x, y in posts
        ),
        start=Pose(x_m=sx, y_m=sy, yaw_deg=round(math.degrees(math.atan2(gy - sy, gx - sx)), 1)),
        goals=(Goal(x_m=gx, y_m=gy),),
        goal_radius_m=1.0,
    )


Course = tuple[list[Point], list[Point]]  # the posts, and the way (start ... goal)


def _u(depth: float) -> Course:
    mouth, bottom = APPROACH_M, APPROACH_M + depth
    way = [(0.0, 0.0), (bottom - 1, 0.0), (mouth - 1, 3.5), (bottom + 1, 3.5)]
    return u_shape(mouth, depth, -2.5, 2.5), [*way, (bottom + GOAL_BEHIND_M, 0.0)]


def _wall() -> Course:
    x = APPROACH_M + 2.0
    way = [(0.0, 0.0), (x - 1, 0.0), (x - 1, 9.0), (x + 1, 9.0), (x + GOAL_BEHIND_M, 0.0)]
    return wall((x, -8.0), (x, 8.0)), way


def _lips() -> Course:
    mouth, depth = APPROACH_M, 4.0
    bottom = mouth + depth
    posts = polyline(
        (mouth, -2.5),
        (mouth, -4.0),
        (bottom, -4.0),
        (bottom, 4.0),
        (mouth, 4.0),
        (mouth, 2.5),
    )
    way = [(0.0, 0.0), (bottom - 1, 0.0), (mouth - 1, 0.0), (mouth - 1, 5.0), (bottom + 1, 5.0)]
    return posts, [*way, (bottom + GOAL_BEHIND_M, 0.0)]


def _u_offset() -> Course:
    mouth, depth = APPROACH_M, 4.0
    bottom = mouth + depth
    # The inside spans y = -1 .. 4: the straight line (y = 0) runs 1 m from the low arm.
    posts = u_shape(mouth, depth, -1.0, 4.0)
    way = [(0.0, 0.0), (bottom - 1, 0.0), (mouth - 1, 5.0), (bottom + 1, 5.0)]
    return posts, [*way, (bottom + GOAL_BEHIND_M, -1.0)]


def _two_cups() -> Course:
    first, depth, between = APPROACH_M, 2.5, 5.0
    second = first + depth + between
    posts = u_shape(first, depth, -2.5, 2.5) + u_shape(second, depth, -2.5, 2.5)
    way = [(0.0, 0.0), (first + depth - 1, 0.0), (first - 1, 3.5), (first + depth + 1, 3.5)]
    way += [(second + depth - 1, 0.0), (second - 1, 3.5), (second + depth + 1, 3.5)]
    return posts, [*way, (second + depth + GOAL_BEHIND_M, 0.0)]


_BUILDERS = {
    "u-3": lambda: _u(3.0),
    "u-6": lambda: _u(6.0),
    "wall": _wall,
    "lips": _lips,
    "u-offset": _u_offset,
    "two-cups": _two_cups,
}
TRAPS = tuple(_BUILDERS)


def _built(name: str) -> Course:
    if name not in _BUILDERS:
        raise ValueError(f"unknown trap course {name!r}; choose from {', '.join(TRAPS)}")
    return _BUILDERS[name]()


def trap_arena(name: str) -> Arena:
    """The trap course ``name`` (one of ``TRAPS``)."""
    posts, way = _built(name)
    return _course(name, posts, way[0], way[-1])


def way_m(name: str) -> float:
    """The length of the way a team without a map drives on course ``name``: into the
    dead end (it cannot know it is one before it is there), back out, round the trap
    on its farther side with 1 m to spare, and to the goal (the path of a Bug follower
    that chose the longer side)."""
    _, way = _built(name)
    return sum(math.dist(a, b) for a, b in itertools.pairwise(way))


def time_limit_s(name: str) -> float:
    """The course's time limit: three times that way's length at cruise speed."""
    return 3.0 * way_m(name) / CRUISE_MPS
