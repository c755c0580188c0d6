"""``coopnav-sim compare``: two batches of the same runs, run by run, times aside."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim_harness.cli.main import main
from sim_harness.experiments.compare import compare, report


def row(key: str, bench: str, wall: float, **result: object) -> dict:
    base = {"reached": True, "completion_time_s": 40.0, "collisions": {"major": 0, "minor": 1}}
    return {
        "key": key,
        "job": {"bench": bench, "robots": 3},
        "result": {
            **base,
            **result,
            "wall_time_s": wall,
            "rtf": 40.0 / wall,
            "wall_breakdown_s": {"agents": wall / 2, "physics": wall / 2},
        },
    }


def batch(path: Path, rows: list[dict], torn: bool = False) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    text = "".join(json.dumps(r) + "\n" for r in rows)
    (path / "runs.jsonl").write_text(text + ('{"key": "cut' if torn else ""))
    return path


def test_the_same_outcomes_at_other_speeds_are_identical(tmp_path, capsys):
    a = batch(tmp_path / "a", [row("s/1", "success", 4.0), row("c/1", "scalability", 10.0)])
    b = batch(
        tmp_path / "b", [row("c/1", "scalability", 8.0), row("s/1", "success", 2.0)], torn=True
    )
    cmp = compare(a, b / "runs.jsonl")
    assert cmp.identical and cmp.same == ["c/1", "s/1"]
    assert cmp.time_a["all"]["run_s"] == 14.0 and cmp.time_b["all"]["run_s"] == 10.0
    assert cmp.time_b["success"]["agents"] == 1.0 and cmp.time_a["scalability"]["runs"] == 1
    assert main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "2 runs in both: 2 identical" in out
    assert "| all | 2 | 14 -> 10 (0.714)" in out


def test_a_changed_outcome_or_a_missing_run_is_named(tmp_path, capsys):
    a = batch(tmp_path / "a", [row("s/1", "success", 4.0), row("s/2", "success", 4.0)])
    b = batch(
        tmp_path / "b",
        [row("s/1", "success", 4.0, collisions={"major": 1, "minor": 1}), row("s/3", "success", 1)],
    )
    cmp = compare(a, b)
    assert not cmp.identical
    assert cmp.differ == {
        "s/1": {"collisions": ({"major": 0, "minor": 1}, {"major": 1, "minor": 1})}
    }
    assert cmp.only_a == ["s/2"] and cmp.only_b == ["s/3"]
    text = report(cmp, "a", "b")
    assert "1 differ; 1 only in a, 1 only in b" in text and "s/1: collisions" in text
    assert main(["compare", str(a), str(b), "--json"]) == 1
    js = json.loads(capsys.readouterr().out)
    assert js["identical"] is False and js["differ"]["s/1"]["collisions"][1]["major"] == 1


def test_a_result_field_beyond_the_times_counts(tmp_path):
    a = batch(tmp_path / "a", [row("s/1", "success", 4.0, path_m=30.0)])
    b = batch(tmp_path / "b", [row("s/1", "success", 4.0, path_m=30.000001)])
    assert compare(a, b).differ["s/1"] == {"path_m": (30.0, 30.000001)}


@pytest.mark.parametrize(
    ("text", "says"),
    [
        (None, "no such file"),
        ("", "no runs in it"),
        ('{"key": "s/1"}\n{"key": "s/2", "result": {}}\n', ":1: run s/1 has no 'result'"),
        ('nonsense\n{"key": "s/2", "result": {}}\n', ":1: not a JSON line"),
        ('[1, 2]\n{"key": "s/2", "result": {}}\n', ":1: a run's line needs a 'key'"),
    ],
)
def test_a_file_that_is_not_a_batch_is_a_user_error(tmp_path, capsys, text, says):
    good = batch(tmp_path / "good", [row("s/1", "success", 4.0)])
    bad = tmp_path / "bad.jsonl"
    if text is not None:
        bad.write_text(text)
    assert main(["compare", str(good), str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}") and says in err
