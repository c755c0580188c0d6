"""runs.jsonl, the log of a batch: read back as --resume reads it, and mended before
runs are appended to it after an interrupt."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from sim_harness.errors import UserError
from sim_harness.experiments.jobs import Job
from sim_harness.experiments.runs import execute, load_done, mend


def line(key: str) -> str:
    return json.dumps({"key": key, "job": {}, "result": {"completed": True}}) + "\n"


class InstantRunner:
    """Hands back a row for each job at once (the batch's real runs are in test_bench)."""

    rerun = 0

    def __init__(self) -> None:
        self.ran: list[str] = []

    def run(self, todo: list[Job], keep: Any) -> None:
        for j in todo:
            self.ran.append(j.key)
            keep({"key": j.key, "job": {}, "result": {"completed": True}})

    def close(self, abort: bool = False) -> None:
        pass


def jobs(n: int) -> list[Job]:
    return [Job("success", "paper", "random:1", 0, 3, 0, seed) for seed in range(n)]


A, B, C = (j.key for j in jobs(3))


def test_a_torn_last_line_is_ignored_and_cut_off_before_appending(tmp_path: Path):
    log = tmp_path / "runs.jsonl"
    log.write_text(line(A) + line(B)[:20])
    assert list(load_done(log)) == [A]
    runner = InstantRunner()
    rows = execute(jobs(3), tmp_path, 1, resume=True, runner=runner)  # type: ignore[arg-type]
    assert runner.ran == [B, C]  # A kept, the torn B done again
    assert [r["key"] for r in rows] == [A, B, C]
    # Every line of the file is whole: the run after the torn line is not glued to it.
    assert [json.loads(x)["key"] for x in log.read_text().splitlines()] == [A, B, C]
    assert list(load_done(log)) == [A, B, C]


@pytest.mark.parametrize(
    ("tail", "mended"),
    [("", ""), (line("b"), line("b")), (line("b").rstrip("\n"), line("b")), ('{"key": "b', "")],
)
def test_mend_leaves_whole_lines(tmp_path: Path, tail: str, mended: str):
    log = tmp_path / "runs.jsonl"
    log.write_text(line("a") + tail)
    assert mend(log) == (tail != mended)
    assert log.read_text() == line("a") + mended


def test_mend_of_no_file_or_an_empty_one_changes_nothing(tmp_path: Path):
    log = tmp_path / "runs.jsonl"
    assert not mend(log) and not log.exists()
    log.write_text("")
    assert not mend(log) and log.read_text() == ""


@pytest.mark.parametrize(
    ("middle", "says"),
    [
        ("nonsense\n", ":2: not a JSON line"),
        ("[1, 2]\n", ":2: a run's line needs a 'key'"),
        ('{"key": "x"}\n', ":2: run x has no 'result'"),
    ],
)
def test_a_damaged_line_is_named_and_nothing_is_run(tmp_path: Path, middle: str, says: str):
    log = tmp_path / "runs.jsonl"
    text = line(A) + middle + line(B)
    log.write_text(text)
    runner = InstantRunner()
    with pytest.raises(UserError, match=re.escape(f"{log}{says}")):
        execute(jobs(3), tmp_path, 1, resume=True, runner=runner)  # type: ignore[arg-type]
    assert runner.ran == [] and log.read_text() == text  # the batch is left as it was


def test_without_resume_the_log_starts_afresh(tmp_path: Path):
    log = tmp_path / "runs.jsonl"
    log.write_text(line(B) + "nonsense")
    execute(jobs(1), tmp_path, 1, resume=False, runner=InstantRunner())  # type: ignore[arg-type]
    assert log.read_text() == line(A)


def test_a_damaged_last_line_with_its_newline_is_not_taken_for_a_torn_one(tmp_path: Path):
    """A run is written as one line with its newline: a bad last line that has its
    newline was not cut short by an interrupt, and is named."""
    log = tmp_path / "runs.jsonl"
    log.write_text(line(A) + '{"key": "b\n')
    with pytest.raises(UserError, match=re.escape(f"{log}:2: not a JSON line")):
        load_done(log)
