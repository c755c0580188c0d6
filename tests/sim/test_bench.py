"""The --quick benches: structure, sanity, every run accounted for, determinism, resume."""

import json

import pytest

from coopnav.config_files import PAPER_CONFIG
from sim_harness.experiments.bench import BENCHES, BenchError, columns, plan, summarise
from sim_harness.experiments.compare import compare
from sim_harness.experiments.runs import execute, load_done
from tests.sim.sim_cli import sim_cli


def test_summary_json_has_the_documented_keys_and_sane_rates(quick_all):
    _, s = quick_all
    for key in (
        "success.collision_free_rate",
        "success.minor_or_better_rate",
        "scalability.completed_rate",
        "scalability.collisions_major",
        "robustness.completed_rate",
        "convergence.cooperation",
    ):
        bench, field = key.split(".")
        assert field in s[bench], key
    for bench, field in (
        ("success", "collision_free_rate"),
        ("success", "minor_or_better_rate"),
        ("success", "failed_rate"),
        ("scalability", "completed_rate"),
        ("robustness", "completed_rate"),
        ("convergence", "cooperation"),
    ):
        assert 0.0 <= s[bench][field] <= 1.0, (bench, field)
    su = s["success"]
    assert su["collision_free_rate"] + su["minor_only_rate"] + su["failed_rate"] == pytest.approx(
        1.0
    )
    assert s["scalability"]["collisions_major"] >= 0


def test_every_planned_run_is_accounted_for(quick_all):
    out, s = quick_all
    planned = {j.key for b in BENCHES for j in plan(b, "paper", 1, quick=True, config="")}
    results = json.loads((out / "results.json").read_text())
    assert {r["key"] for r in results["runs"]} == planned
    assert s["meta"]["runs"] == len(planned)
    assert sum(s[b]["runs"] for b in BENCHES) == len(planned)
    assert set(s["by_column"]) == {"defaults"}
    lines = (out / "runs.jsonl").read_text().splitlines()
    assert len(lines) == len(planned)


def test_without_config_the_columns_are_the_papers_scheme_and_the_defaults():
    assert columns(None, ["paper"]) == [
        ("configs/paper.toml", str(PAPER_CONFIG.resolve()), "paper"),
        ("defaults", "", "paper"),
    ]
    assert [c[0] for c in columns(None, ["paper", "none"])] == [
        "configs/paper.toml, paper",
        "configs/paper.toml, none",
        "defaults, paper",
        "defaults, none",
    ]
    with pytest.raises(BenchError, match="the same configuration twice"):
        columns(["defaults", "defaults"], ["paper"])


def test_outputs_markdown_and_figures(quick_all):
    out, _ = quick_all
    md = (out / "summary.md").read_text()
    assert "| figure | paper (published) | defaults |" in md
    assert "| success: runs without collision | 88% |" in md
    assert "degree of cooperation" in md
    for fig in (
        "fig13_completion_vs_team_size.png",
        "fig14_heading_error_vs_team_size.png",
        "fig15_completion_vs_failed.png",
        "fig16_collisions_vs_failed.png",
        "fig17_convergence_error.png",
        "fig18_cooperation.png",
    ):
        assert (out / fig).read_bytes()[:4] == b"\x89PNG", fig


def test_deterministic_for_a_fixed_seed_whatever_the_job_count(quick_all, tmp_path):
    out, _ = quick_all
    first = {r["key"]: r["result"] for r in json.loads((out / "results.json").read_text())["runs"]}
    jobs = plan("success", "paper", 1, quick=True)
    rows = execute(jobs, tmp_path, n_jobs=1, resume=False)
    for row in rows:
        a, b = row["result"], first[row["key"]]
        for k in (
            "reached",
            "completion_time_s",
            "collisions",
            "heading_error_deg",
            "convergence_error_deg",
            "cooperation",
        ):
            assert a[k] == b[k], (row["key"], k)
    # The same runs again are identical in every field but their times.
    cmp = compare(out / "runs.jsonl", tmp_path / "runs.jsonl")
    assert not cmp.differ and not cmp.only_b and len(cmp.same) == len(rows)


def test_resume_keeps_finished_runs_and_does_the_rest(tmp_path):
    jobs = plan("convergence", "paper", 1, quick=True) + plan("success", "paper", 1, quick=True)[:1]
    first = execute(jobs[:1], tmp_path, n_jobs=1, resume=False)
    # A torn line from an interrupted write is ignored, and cut off before the next run.
    with (tmp_path / "runs.jsonl").open("a") as f:
        f.write('{"key": "torn')
    seen = []
    rows = execute(jobs, tmp_path, n_jobs=1, resume=True, on_done=lambda r: seen.append(r))
    assert [r["key"] for r in rows] == [j.key for j in jobs]
    assert rows[0] == first[0]  # taken from the file, not rerun
    assert len(seen) == len(jobs)
    # The file holds every run, one whole line each, as a later --resume reads it.
    assert load_done(tmp_path / "runs.jsonl") == {r["key"]: json.loads(json.dumps(r)) for r in rows}
    assert summarise("convergence", rows[:1])["runs"] == 1


def test_baselines_run_on_the_same_courses(tmp_path):
    paper = plan("success", "paper", 1, quick=True)
    ferrante = plan("success", "ferrante", 1, quick=True)
    strip = [(j.arena, j.goal, j.robots, j.fail, j.seed) for j in paper]
    assert strip == [(j.arena, j.goal, j.robots, j.fail, j.seed) for j in ferrante]
    p = sim_cli(
        "bench",
        "convergence",
        "--quick",
        "--negotiation",
        "paper,none",
        "--config",
        "defaults",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert p.returncode == 0, p.stderr[-2000:]
    s = json.loads(p.stdout.strip().splitlines()[-1])
    assert set(s["by_column"]) == {"defaults, paper", "defaults, none"}
    md = (tmp_path / "summary.md").read_text()
    assert "| figure | paper (published) | defaults, paper | defaults, none |" in md


def test_team_sizes_and_repeats_beyond_the_papers() -> None:
    jobs = plan("scalability", "paper", 1, quick=False, sizes=(20, 30), repeats=1)
    # Beyond 15 robots, the 15-robot arena scaled to the team (tests/sim/test_scaled_arenas.py).
    assert [(j.robots, j.arena) for j in jobs] == [(20, "scalability-20"), (30, "scalability-30")]
    fifteen = plan("scalability", "paper", 1, quick=False)
    assert len(fifteen) == 15 and {j.arena for j in fifteen} == {"scalability"}  # 3..15, three each
    assert len(plan("success", "paper", 1, quick=False, repeats=1)) == 25
    with pytest.raises(ValueError, match="team sizes"):
        plan("scalability", "paper", 1, quick=False, sizes=(1,))


def test_unknown_scheme_is_a_user_error(tmp_path):
    p = sim_cli("bench", "success", "--negotiation", "vote", "--out", str(tmp_path), timeout=60)
    assert p.returncode == 2 and "unknown scheme" in p.stderr and "Traceback" not in p.stderr
