"""A batch of runs and its log, ``runs.jsonl``: each finished run is appended as it
finishes, whichever worker ran it, and ``--resume`` skips the runs already there,
so an interrupted experiment loses nothing it finished."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sim_harness.experiments.executor import Runner
from sim_harness.experiments.jobs import Job


def load_done(path: Path) -> dict[str, dict[str, Any]]:
    """Finished runs in ``runs.jsonl`` (a torn last line from an interrupt is ignored)."""
    done: dict[str, dict[str, Any]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue
            done[row["key"]] = row
    return done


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
    if not resume and log.exists():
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
