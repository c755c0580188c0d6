"""A batch of runs and its log, ``runs.jsonl``: each finished run is appended as it
finishes, whichever worker ran it, and ``--resume`` skips the runs already there,
so an interrupted experiment loses nothing it finished."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim_harness.errors import UserError
from sim_harness.experiments.executor import Runner
from sim_harness.experiments.jobs import Job


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """The finished runs in ``runs.jsonl`` by key (none if there is no file).

    A last line without its newline that is not whole JSON (a write cut short by an
    interrupt) is not a run and is ignored. Any other line that is not a run (JSON with
    its ``key`` and ``result``) raises UserError naming the file and the line: the batch
    is damaged, and resuming it or comparing it would silently lose that run."""
    done: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return done
    text = path.read_text()
    lines = text.splitlines()
    torn = not text.endswith("\n")  # each run is written as one line and its newline
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if torn and n == len(lines):
                continue  # cut short by an interrupt
            raise UserError(
                f"{path}:{n}: not a JSON line (a damaged batch: remove the line to run "
                "that run again, or start afresh without --resume)"
            ) from None
        if not (isinstance(row, dict) and isinstance(row.get("key"), str)):
            raise UserError(f"{path}:{n}: a run's line needs a 'key'")
        if not isinstance(row.get("result"), dict):
            raise UserError(f"{path}:{n}: run {row['key']} has no 'result'")
        done[row["key"]] = row
    return done


def mend(path: Path) -> bool:
    """Make ``runs.jsonl`` end on a whole line before runs are appended to it: a last
    line cut short by an interrupt is cut off (its run is done again), and a whole last
    line missing only its newline gets it. Whether the file was changed."""
    if not path.exists():
        return False
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return False
    start = data.rfind(b"\n") + 1
    try:
        whole = isinstance(json.loads(data[start:]), dict)
    except ValueError:
        whole = False
    with path.open("r+b") as f:
        if whole:
            f.seek(0, 2)
            f.write(b"\n")
        else:
            f.truncate(start)
    return True


def execute(
    jobs: list[Job],
    out_dir: Path,
    n_jobs: int,
    resume: bool,
    on_done: Callable[[dict[str, Any]], None] | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    stats: dict[str, Any] | None = None,
    runner: Runner | None = None,
) -> list[dict[str, Any]]:
    """Run the jobs (skipping finished ones with ``resume``); rows in plan order.

    The runs go to ``runner`` if given (kept open by the caller for several batches),
    else to a runner of ``executor`` (``local`` or ``dask``, sim_harness.experiments.executor) with
    ``n_jobs`` workers and the Dask ``scheduler``, closed at the end. Each row is
    appended to ``runs.jsonl`` as it finishes, whichever ran it. ``stats`` (if given)
    gets ``rerun``: the runs started again because the worker running them died."""
    own = runner is None
    if runner is None:
        runner = Runner(executor, n_jobs, scheduler)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "runs.jsonl"
    done = load_done(log) if resume else {}
    if resume:
        mend(log)  # the next run's line starts on a line of its own
    elif log.exists():
        log.unlink()
    todo = [j for j in jobs if j.key not in done]
    rerun_before = runner.rerun
    aborted = True
    try:
        with log.open("a") as f:

            def keep(row: dict[str, Any]) -> None:
                done[row["key"]] = row
                f.write(json.dumps(row) + "\n")
                f.flush()
                if on_done is not None:
                    on_done(row)

            for j in jobs:
                if j.key in done and on_done is not None:
                    on_done(done[j.key])
            runner.run(todo, keep)
        aborted = False
    finally:
        if own:
            runner.close(abort=aborted)
    if stats is not None:
        stats["rerun"] = stats.get("rerun", 0) + runner.rerun - rerun_before
    return [done[j.key] for j in jobs]
