"""The scalability bench's courses for large teams: the 15-robot arena scaled to the team."""

from __future__ import annotations

import math

import pytest

from sim_harness.experiments.bench import plan, summarise
from sim_harness.experiments.bench_report import markdown
from sim_harness.experiments.jobs import arena_for, convergence_arena, scalability_arena
from sim_harness.world.arena import min_gap_m
from sim_harness.world.team import team_layout


def test_teams_up_to_15_keep_the_arena_as_it_was():
    base = scalability_arena()
    for n in (3, 6, 15):
        assert scalability_arena(n) == base
    jobs = plan("scalability", "paper", 1, quick=False)
    assert {j.arena for j in jobs} == {"scalability"}
    assert sorted({j.robots for j in jobs}) == [3, 6, 9, 12, 15]


@pytest.mark.parametrize("n", [20, 30, 48, 64])
def test_a_larger_team_gets_the_arena_scaled_with_the_same_margin(n):
    base, big = scalability_arena(), scalability_arena(n)
    margin = min_gap_m(base) / team_layout(15).extent_m()
    assert margin > 1.25  # the narrowest gap is a quarter wider than the team
    assert min_gap_m(big) / team_layout(n).extent_m() == pytest.approx(margin, rel=2e-3)
    f = team_layout(n).extent_m() / team_layout(15).extent_m()
    assert big.size_m[0] == pytest.approx(base.size_m[0] * f, abs=1e-3)
    assert big.distance_to_goal(0) == pytest.approx(base.distance_to_goal(0) * f, abs=5e-3)
    assert len(big.obstacles) == len(base.obstacles)
    assert big.start.yaw_deg == base.start.yaw_deg
    assert math.isclose(big.light_height_m, base.light_height_m * f)
    assert big.goal_radius_m == pytest.approx(base.goal_radius_m * f, abs=1e-3)
    assert arena_for(f"scalability-{n}") == big
    assert big.name == f"scalability-{n}"


def test_sizes_up_to_64_plan_on_their_own_courses():
    jobs = plan("scalability", "paper", 1, quick=False, repeats=1, sizes=(3, 15, 20, 30, 48, 64))
    assert [(j.robots, j.arena) for j in jobs] == [
        (3, "scalability"),
        (15, "scalability"),
        (20, "scalability-20"),
        (30, "scalability-30"),
        (48, "scalability-48"),
        (64, "scalability-64"),
    ]
    with pytest.raises(ValueError, match="between 2 and 64"):
        plan("scalability", "paper", 1, quick=False, sizes=(65,))


@pytest.mark.parametrize("n", [6, 30, 64])
def test_the_convergence_course_is_scaled_to_a_larger_team(n):
    base, big = convergence_arena(), convergence_arena(n)
    f = team_layout(n).extent_m() / team_layout(3).extent_m()
    (ob,), (big_ob,) = base.obstacles, big.obstacles
    assert big_ob.radius_m == pytest.approx(ob.radius_m * f, abs=1e-3)
    # The obstacle sits as far off the straight line, for the team's size, as for 3 robots.
    off = (ob.y_m - base.start.y_m) / team_layout(3).extent_m()
    assert (big_ob.y_m - big.start.y_m) / team_layout(n).extent_m() == pytest.approx(off, rel=1e-2)
    assert big.distance_to_goal(0) == pytest.approx(base.distance_to_goal(0) * f, abs=5e-3)
    assert big.goals[0].light.z_m == pytest.approx(base.goals[0].light.z_m * f)
    assert big.goal_radius_m == pytest.approx(base.goal_radius_m * f, abs=1e-3)
    assert arena_for(f"convergence-{n}") == big


def test_the_convergence_bench_runs_each_size_on_its_course_and_summarises_each():
    jobs = plan("convergence", "paper", 1, quick=False, repeats=2, sizes=(3, 30))
    assert [(j.robots, j.arena) for j in jobs] == [
        (3, "convergence"),
        (3, "convergence"),
        (30, "convergence-30"),
        (30, "convergence-30"),
    ]
    assert {(j.robots, j.arena) for j in plan("convergence", "paper", 1, quick=False)} == {
        (3, "convergence")
    }

    def row(n, conv, major):
        return {
            "job": {"robots": n},
            "result": {"reached": True, "cooperation": 0.9, "collisions": {"major": major}},
            "avoidance": {
                "convergence_error_deg": conv,
                "convergence_error_max_deg": 2 * conv,
                "cooperation": 0.95,
            },
        }

    s = summarise("convergence", [row(3, 1.0, 0), row(3, 3.0, 0), row(30, 4.0, 1)])
    assert s["convergence_error_deg"] == pytest.approx(8.0 / 3)
    assert s["by_team_size"][3]["convergence_error_deg"] == pytest.approx(2.0)
    assert s["by_team_size"][30]["convergence_error_deg"] == pytest.approx(4.0)
    assert s["by_team_size"][30]["collisions_major"] == 1
    assert "by_team_size" not in summarise("convergence", [row(3, 1.0, 0)])
    table = markdown({"defaults": {"convergence": s}}, 1.0)
    assert "Convergence (defaults): by team size" in table
    assert "| 30 | 100% | 4.00 | 8.00 | 95% | 1 |" in table
