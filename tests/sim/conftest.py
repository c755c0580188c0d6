import pytest

from sim_harness.arena import Arena, Goal, Obstacle, Pose


def arena(obstacles=(), goal=(14.0, 5.0), start=(2.0, 5.0, 0.0), size=(18.0, 10.0)):
    return Arena(
        name="test",
        size_m=size,
        obstacles=tuple(Obstacle(x_m=x, y_m=y, radius_m=r) for x, y, r in obstacles),
        start=Pose(x_m=start[0], y_m=start[1], yaw_deg=start[2]),
        goals=(Goal(x_m=goal[0], y_m=goal[1]),),
    )


@pytest.fixture
def make_arena():
    return arena
