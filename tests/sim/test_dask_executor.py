"""Benches on a real Dask cluster (a LocalCluster of separate worker processes on
loopback): the same runs as the local pool, run for run; resume; clear errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from sim_harness.bench import execute, plan

# What a run's result holds that depends on the machine's speed, not on the run.
TIMING = {"wall_time_s", "rtf", "wall_breakdown_s"}


def comparable(rows: list[dict]) -> dict[str, dict]:
    return {r["key"]: {k: v for k, v in r["result"].items() if k not in TIMING} for r in rows}


def test_a_bench_on_dask_equals_the_same_bench_in_local_processes(tmp_path: Path) -> None:
    jobs = plan("success", "paper", seed=1, quick=True)[:2]
    local = execute(jobs, tmp_path / "local", 1, resume=False)
    seen: list[str] = []
    on_dask = execute(
        jobs,
        tmp_path / "dask",
        2,
        resume=False,
        on_done=lambda r: seen.append(r["key"]),
        executor="dask",
    )
    assert comparable(on_dask) == comparable(local)
    assert sorted(seen) == sorted(j.key for j in jobs)  # each reported as it finished
    lines = (tmp_path / "dask" / "runs.jsonl").read_text().splitlines()
    assert sorted(json.loads(ln)["key"] for ln in lines) == sorted(j.key for j in jobs)
    # Resumed, nothing runs again: the rows are those already there.
    again = execute(jobs, tmp_path / "dask", 2, resume=True, executor="dask")
    assert comparable(again) == comparable(on_dask)
    assert (tmp_path / "dask" / "runs.jsonl").read_text().splitlines() == lines


def test_executor_options_are_checked(tmp_path: Path) -> None:
    def bench(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [
                sys.executable,
                "-m",
                "sim_harness.cli",
                "bench",
                "success",
                "--quick",
                "--out",
                str(tmp_path / "b"),
                *args,
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )

    p = bench("--scheduler", "tcp://127.0.0.1:9")
    assert p.returncode == 2 and "--executor dask" in p.stderr, p.stderr
    p = bench("--executor", "dask", "--scheduler", "tcp://127.0.0.1:9")
    assert p.returncode == 2 and "no Dask scheduler at tcp://127.0.0.1:9" in p.stderr, p.stderr
