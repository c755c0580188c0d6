import json

import pytest

from sim_harness.world.arena import Arena, Goal, Obstacle, Pose
from tests.sim.sim_cli import sim_cli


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


@pytest.fixture(scope="session")
def quick_all(tmp_path_factory):
    """``coopnav-sim bench all --quick`` with the defaults in local processes: its folder
    and its JSON line (test_bench; test_dask_executor compares its rows)."""
    out = tmp_path_factory.mktemp("bench")
    p = sim_cli(
        "bench",
        "all",
        "--quick",
        "--config",
        "defaults",  # one column: test_baselines_run_on_the_same_courses runs two
        "--jobs",
        "2",
        "--out",
        str(out),
        "--json",
        timeout=600,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return out, json.loads(p.stdout.strip().splitlines()[-1])
