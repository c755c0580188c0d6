import json

import pytest

from coopnav.core.model import ConfigError
from sim_harness.world.arena import load_arena, min_gap_m, random_arena

GOOD = {
    "name": "example",
    "size_m": [20.0, 20.0],
    "obstacles": [{"x_m": 6.0, "y_m": 8.0, "radius_m": 0.6}],
    "start": {"x_m": 2.0, "y_m": 2.0, "yaw_deg": 45.0},
    "goals": [{"x_m": 17.0, "y_m": 17.0}],
    "goal_radius_m": 1.0,
}


def write(tmp_path, data):
    f = tmp_path / "arena.json"
    f.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return f


def test_the_documented_example_loads(tmp_path):
    a = load_arena(write(tmp_path, GOOD))
    assert a.obstacles[0].radius_m == 0.6
    light = a.light_for(0)
    assert (light.x_m, light.y_m) == (17.0, 17.0) and light.z_m > 0  # at the goal, raised


@pytest.mark.parametrize(
    ("patch", "field", "problem"),
    [
        (
            {"obstacles": [{"x_m": 6, "y_m": 8, "radius_m": 0}]},
            "obstacles.0.radius_m",
            "greater than 0",
        ),
        ({"goals": []}, "goals", "at least 1"),
        ({"goals": [{"x_m": 40, "y_m": 5}]}, "(top level)", "goals[0] at (40.0, 5.0) is outside"),
        ({"start": {"x_m": 2}}, "start.y_m", "Field required"),
        ({"size_m": [20]}, "size_m", ""),
        (
            {"obstacles": [{"x_m": 2.2, "y_m": 2.2, "radius_m": 0.5}]},
            "(top level)",
            "overlaps the start",
        ),
        ({"colour": "red"}, "colour", "Extra inputs"),
    ],
)
def test_errors_name_the_file_the_field_and_the_problem(tmp_path, patch, field, problem):
    f = write(tmp_path, {**GOOD, **patch})
    with pytest.raises(ConfigError) as exc:
        load_arena(f)
    msg = str(exc.value)
    assert str(f) in msg and field in msg and problem in msg


def test_not_json(tmp_path):
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_arena(write(tmp_path, "{oops"))


@pytest.mark.parametrize("seed", range(6))
def test_random_arenas_keep_the_minimum_gap_and_are_seeded(seed):
    a = random_arena(seed)
    assert min_gap_m(a) >= 2.5
    assert len(a.goals) == 5
    assert a == random_arena(seed)
    assert 20.0 <= a.size_m[0] <= 30.0
    assert all(a.distance_to_goal(g) > 10.0 for g in range(5))


def test_generator_refuses_impossible_goal_counts():
    with pytest.raises(ValueError, match="could not place 30 goals"):
        random_arena(1, size_range_m=(10.0, 10.0), n_goals=30)
