"""Trap courses (sim_harness.world.traps) and ``coopnav-sim bench traps``: the courses
block the straight way, and a team of the defaults follows the boundary out of a U
and reaches the goal within the course's time limit (real pybullet physics, the
command as a user runs it)."""

from __future__ import annotations

import json
import math

import pytest

from coopnav.core.geometry import wrap
from sim_harness.experiments import traps as bench_traps
from sim_harness.experiments.bench import columns
from sim_harness.world.traps import (
    CRUISE_MPS,
    TRAPS,
    WALL_RADIUS_M,
    time_limit_s,
    trap_arena,
    way_m,
)
from tests.sim.sim_cli import sim_cli


def _blocks(arena, x0, y0, x1, y1, half_width_m: float = 0.3) -> bool:
    """Whether some post lies across the way of a payload ``2 * half_width_m`` wide (the
    3-robot team's) along the segment (x0, y0) - (x1, y1)."""
    for o in arena.obstacles:
        dx, dy = x1 - x0, y1 - y0
        t = max(0.0, min(1.0, ((o.x_m - x0) * dx + (o.y_m - y0) * dy) / (dx * dx + dy * dy)))
        if math.hypot(x0 + t * dx - o.x_m, y0 + t * dy - o.y_m) < o.radius_m + half_width_m:
            return True
    return False


@pytest.mark.parametrize("name", TRAPS)
def test_every_course_blocks_the_straight_way_with_posts_that_do_not_touch(name: str) -> None:
    arena = trap_arena(name)
    g, s = arena.goals[0], arena.start
    assert _blocks(arena, s.x_m, s.y_m, g.x_m, g.y_m)
    # The start faces the light.
    assert abs(wrap(math.radians(s.yaw_deg) - math.atan2(g.y_m - s.y_m, g.x_m - s.x_m))) < 1e-2
    obs = arena.obstacles
    gaps = [
        math.hypot(a.x_m - b.x_m, a.y_m - b.y_m) - 2 * WALL_RADIUS_M
        for i, a in enumerate(obs)
        for b in obs[:i]
    ]
    assert min(gaps) > 0.0  # resting posts (movable bodies) do not push each other
    assert way_m(name) > arena.distance_to_goal(0)
    assert time_limit_s(name) == pytest.approx(3 * way_m(name) / CRUISE_MPS)


def test_an_unknown_course_is_named_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match="u-3"):
        trap_arena("maze")


def test_a_team_run_takes_a_trap_course_and_its_time_limit() -> None:
    import argparse

    from sim_harness.cli.options import team_options, team_spec
    from sim_harness.errors import UserError

    parser = argparse.ArgumentParser(parents=[team_options()])
    spec = team_spec(parser.parse_args(["--trap", "wall"]))
    assert spec.arena.name == "trap-wall" and spec.max_time_s == time_limit_s("wall")
    spec = team_spec(parser.parse_args(["--trap", "wall", "--max-time-s", "30"]))
    assert spec.max_time_s == 30.0
    with pytest.raises(UserError, match="choose from u-3"):
        team_spec(parser.parse_args(["--trap", "maze"]))
    with pytest.raises(UserError, match="not --arena-seed and --trap"):
        team_spec(parser.parse_args(["--trap", "wall", "--arena-seed", "2"]))


def test_the_plan_runs_the_fault_cases_on_the_last_column_only() -> None:
    cols = columns(bench_traps.DEFAULT_CONFIGS, ["paper"])
    assert [c[0] for c in cols] == [
        "configs/paper.toml",
        "configs/ablation/no_escape.toml",
        "defaults",
    ]
    jobs = bench_traps.plan(cols, seed=1, quick=False)
    clean = [c for c in bench_traps.CASES if not c.faults]
    assert len(jobs) == len(TRAPS) * (3 * len(clean) + len(bench_traps.CASES) - len(clean))
    faulty = [j for j in jobs if j.condition not in ("3", "6")]
    assert {j.config for j in faulty} == {""}  # the defaults
    assert {(j.condition, j.loss, j.fail) for j in faulty} == {
        ("3-loss-30", 0.3, 0),
        ("6-loss-30", 0.3, 0),
        ("6-failed-1", 0.0, 1),
    }
    assert all(j.path and j.max_time_s == round(time_limit_s(j.arena[5:]), 1) for j in jobs)
    assert len({j.key for j in jobs}) == len(jobs)


@pytest.fixture(scope="module")
def u3(tmp_path_factory):
    """``bench traps --quick`` with the defaults alone: one team of 3 on the 3 m U."""
    out = tmp_path_factory.mktemp("traps")
    args = ("bench", "traps", "--quick", "--config", "defaults", "--jobs", "1", "--out", str(out))
    p = sim_cli(*args, "--json", timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    return out, json.loads(p.stdout.strip().splitlines()[-1]), args


def test_a_team_follows_the_boundary_out_of_a_u_and_reaches_the_goal(u3) -> None:
    out, summary, _ = u3
    cell = summary["columns"]["defaults"]["cells"]["u-3/3"]
    assert cell["reached"] == 1 and cell["collisions_major"] == 0
    assert cell["completion_time_mean_s"] <= time_limit_s("u-3")
    assert cell["escaping_s"] > 5.0  # it followed a boundary
    assert cell["detour_ratio"] > 1.5  # round the U, not through it
    rows = json.loads((out / "results.json").read_text())["runs"]
    (row,) = rows
    follow = [p[2] for p in row["path"]]
    # It began following once, well after the start, and stopped before the goal.
    starts = [k for k in range(1, len(follow)) if follow[k] and not follow[k - 1]]
    ends = [k for k in range(1, len(follow)) if follow[k - 1] and not follow[k]]
    assert len(starts) >= 1 and len(ends) >= 1 and not follow[0] and not follow[-1]
    assert (out / "traps.png").stat().st_size > 10_000
    assert "u-3" in (out / "summary.md").read_text()


def test_bench_traps_resumes_and_refuses_options_of_other_benches(u3) -> None:
    out, summary, args = u3
    again = sim_cli(*args, "--resume", "--json", timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    resumed = json.loads(again.stdout.strip().splitlines()[-1])
    assert resumed["columns"] == summary["columns"]
    # Every run was kept: the summary says so rather than timing them at a second.
    runs = resumed["meta"]["runs"]
    assert resumed["meta"]["kept"] == runs > 0
    assert (
        f"{runs} runs ({runs} kept from an earlier command); 0 in"
        in (out / "summary.md").read_text()
    )
    bad = sim_cli("bench", "traps", "--sizes", "3,6", "--out", str(out / "x"))
    assert bad.returncode != 0 and "--sizes is not an option of `bench traps`" in bad.stderr
