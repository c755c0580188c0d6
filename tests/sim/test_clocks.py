"""No shared clock: a team whose robots' clocks are offset from each other by large
amounts and drift behaves like a team with one clock (in-memory bus, real pybullet)."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_harness.episode.record import load_record
from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec
from sim_harness.world.arena import load_arena
from tests.multiproc.team import backtracking_ticks, facing_obstacle_arena

OFFSETS_S = (0.0, 1000.0, -37.0)
DRIFT_PPM = (0.0, 100.0, -100.0)


def _run(tmp: Path, name: str, **clocks: tuple[float, ...]) -> tuple[dict, dict]:
    arena = load_arena(facing_obstacle_arena(tmp / "arena.json"))
    out = tmp / name
    result = run_team(RunSpec(arena=arena, robots=3, seed=3, out_dir=out, plot=False, **clocks))
    return result, load_record(out / "record.mcap")


def test_offset_and_drifting_clocks_behave_like_one_clock(tmp_path: Path) -> None:
    one, rec_one = _run(tmp_path, "one")
    own, rec_own = _run(tmp_path, "own", clock_offsets_s=OFFSETS_S, clock_drift_ppm=DRIFT_PPM)
    assert one["reached"] and own["reached"]
    assert own["collisions"] == one["collisions"] == {"major": 0, "minor": 0}
    assert own["completion_time_s"] == pytest.approx(one["completion_time_s"], abs=0.5)
    # The team backtracks from the obstacle, uniformly, for one episode's length: a
    # clock 100 ppm slow may keep one robot in it one tick longer, no more.
    (bt_one, mixed_one), (bt_own, mixed_own) = (
        backtracking_ticks(rec_one),
        backtracking_ticks(rec_own),
    )
    assert 55 <= bt_one <= bt_own <= bt_one + 2
    assert mixed_own <= mixed_one + 2 <= 6
    # Every robot heard both others all along: no message was judged stale.
    for rec in (rec_one, rec_own):
        pairs = [{(h["receiver"], h["sender"]) for h in m["heard"]} for m in rec["/neighbours"]]
        everyone = {(i, j) for i in range(3) for j in range(3) if i != j}
        assert all(p == everyone for p in pairs[5:])
