"""``coopnav-sim bench faults``: the conditions it runs, its summary, and the command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim_harness.experiments import faults as fb
from tests.sim.sim_cli import sim_cli


def test_the_plan_covers_loss_latency_sensors_and_failed_robots() -> None:
    conds = fb.conditions()
    by = {g: [c for c in conds if c.group == g] for g in ("loss", "latency", "sensor", "failed")}
    assert [c.loss for c in by["loss"]] == [0.0, 0.1, 0.3, 0.5]
    # Latency up to 200 ms, once with jitter (ticks at 60 Hz).
    assert max(c.latency_ticks + c.jitter_ticks for c in by["latency"]) == 12
    assert any(c.jitter_ticks for c in by["latency"])
    assert {c.sensor for c in by["sensor"]} == set(fb.SENSOR_FAULTS)
    # Failed robots from none to all but one, for teams of 3, 6 and 9.
    for n in fb.TEAMS:
        assert sorted(c.fail for c in by["failed"] if c.robots == n) == list(range(n))
    jobs = fb.plan(conds, seed=1, quick=False)
    assert len({j.key for j in jobs}) == len(jobs)  # every run named uniquely (--resume)
    assert sum(j.condition == "loss-30" for j in jobs) == 6  # 3 arenas x 2 goals
    assert sum(j.condition == "team-9-failed-4" for j in jobs) == 2
    quick = fb.plan(fb.conditions(quick=True), seed=1, quick=True)
    assert len(quick) == len(fb.conditions(quick=True)) < len(jobs)


def test_unknown_conditions_are_named_with_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"loss-99.*choose from.*loss-0"):
        fb.select(fb.conditions(), "loss-30,loss-99")
    assert [c.name for c in fb.select(fb.conditions(), "loss-30, sensor-stuck")] == [
        "loss-30",
        "sensor-stuck",
    ]


def _row(cond: str, reached: bool, major: int = 0) -> dict:
    return {
        "job": {"condition": cond},
        "result": {
            "reached": reached,
            "collisions": {"major": major, "minor": 0},
            "completion_time_s": 50.0 if reached else None,
        },
    }


def test_the_summary_finds_where_a_team_can_no_longer_finish() -> None:
    conds = [c for c in fb.conditions() if c.robots == 3 and c.group == "failed"]
    conds += fb.select(fb.conditions(), "loss-30,loss-50")
    rows = [
        _row("team-3-failed-0", True),
        _row("team-3-failed-0", True),
        _row("team-3-failed-1", True),
        _row("team-3-failed-1", False),
        _row("team-3-failed-2", False, major=2),
        _row("team-3-failed-2", False),
        _row("loss-30", True),
        _row("loss-50", False),
    ]
    s = fb.summarise(conds, rows)
    assert s["failed_robots"]["3"] == {
        "all_finished_up_to_failed": 0,
        "none_finished_from_failed": 2,
    }
    assert s["loss_30_completed_rate"] == 1.0 and s["loss_50_completed_rate"] == 0.0
    assert s["conditions"]["team-3-failed-1"]["completed_rate"] == 0.5
    assert s["unfinished_with_major_collision"] == 1


FLOOD = "flood-15000-malformed-unkeyed"


def test_bench_faults_writes_its_table_plot_and_json(tmp_path: Path) -> None:
    out = tmp_path / "faults"
    p = sim_cli(
        "bench",
        "faults",
        "--quick",
        "--conditions",
        f"loss-50,sensor-nan,sensor-stuck,{FLOOD}",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--json",
        timeout=900,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads(p.stdout.splitlines()[-1])
    assert set(summary["conditions"]) == {"loss-50", "sensor-nan", "sensor-stuck", FLOOD}
    assert summary["runs"] == 4 and "loss_50_completed_rate" in summary
    rows = [json.loads(ln) for ln in (out / "runs.jsonl").read_text().splitlines()]
    assert {r["job"]["condition"]: r["job"]["loss"] for r in rows} == {
        "loss-50": 0.5,
        "sensor-nan": 0.0,
        "sensor-stuck": 0.0,
        FLOOD: 0.0,
    }
    # The front robot's stuck sensor: no teammate covers it, so the team stops rather
    # than drive where no working sensor sees (docs/reliability.md).
    assert summary["conditions"]["sensor-stuck"]["collisions_major"] == 0
    # A real flooding process against the team as processes, without a key: the flood
    # is dropped and counted, and costs no robot.
    flood = summary["conditions"][FLOOD]
    assert flood["completed_rate"] == 1.0 and flood["collisions_major"] == 0, flood
    (row,) = [r for r in rows if r["job"]["condition"] == FLOOD]
    f = row["result"]["flood"]
    assert f["failed"] == 0 and f["flood"]["sent"] > 100_000, f
    assert {"malformed", "wrong_version", "foreign_team", "oversized"} <= set(f["dropped"]), f
    assert "agents_stopped" in f and all("ended the run" in a for a in f["agents_stopped"]), f
    table = (out / "summary.md").read_text()
    assert "message loss 50%" in table and "half the range beams read NaN" in table
    assert "flood 15000/s, malformed, no key" in table
    assert (out / "faults.png").stat().st_size > 10_000
    # Bad input: a clear message, exit 2.
    bad = sim_cli("bench", "faults", "--conditions", "loss-7", timeout=120)
    assert bad.returncode == 2 and "unknown condition" in bad.stderr, bad.stderr
