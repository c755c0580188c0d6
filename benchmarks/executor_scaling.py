"""The Dask executor against local processes: the same quick bench, in one run.

The quick success and robustness benches (the defaults, 4 and 2 runs per course: 16
runs), once with ``--jobs 2``
(a local process pool) and once through a local Dask cluster of 2 single-threaded
worker processes (``--executor dask --jobs 2``), interleaved three times so both
see the machine in the same state; the time of each is the fastest of its three
(a run's time varies by a quarter from one round to the next on a shared
machine). The two benches' rows must be the same, run for run (the executor
changes nothing but where a run runs).

    python benchmarks/executor_scaling.py

Last line: JSON ``{"jobs_s", "dask_s", "dask_overhead", "per_run_s", "runs", ...}``;
target ``dask_overhead`` <= 1.1. ``per_run_s`` is a run's mean cost on one worker,
from which docs/experiments.md gives the expected speed-up per added worker.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from targets import Target, report

TIMING = {"wall_time_s", "rtf", "wall_breakdown_s"}
REPEATS = {"success": "4", "robustness": "2"}
ROUNDS = 3


def bench(out: Path, *executor: str) -> float:
    """Seconds for the quick success and robustness benches with ``executor``'s options."""
    t0 = time.perf_counter()
    for which in ("success", "robustness"):
        subprocess.run(
            [
                sys.executable,
                "-m",
                "sim_harness.cli",
                "bench",
                which,
                "--quick",
                "--config",
                "defaults",
                "--jobs",
                "2",
                "--repeats",
                REPEATS[which],
                *executor,
                "--out",
                str(out / which),
                "--json",
            ],
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    return time.perf_counter() - t0


def rows(out: Path) -> dict[str, dict]:
    got = {}
    for which in ("success", "robustness"):
        for line in (out / which / "runs.jsonl").read_text().splitlines():
            r = json.loads(line)
            got[r["key"]] = {k: v for k, v in r["result"].items() if k not in TIMING}
    return got


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="coopnav-executors-") as d:
        root = Path(d)
        jobs_s, dask_s = [], []
        for k in range(ROUNDS):
            jobs_s.append(bench(root / f"jobs{k}"))
            dask_s.append(bench(root / f"dask{k}", "--executor", "dask"))
        same = rows(root / "jobs0") == rows(root / "dask0")
        runs = rows(root / "jobs0")
        walls = []
        for which in ("success", "robustness"):
            for line in (root / "jobs0" / which / "runs.jsonl").read_text().splitlines():
                walls.append(json.loads(line)["result"]["wall_time_s"])
    j, q = min(jobs_s), min(dask_s)
    print(f"quick success + robustness ({len(runs)} runs), 2 workers:")
    print(f"  --jobs 2:              {j:.1f} s  ({', '.join(f'{x:.1f}' for x in jobs_s)})")
    print(f"  --executor dask (2x1): {q:.1f} s  ({', '.join(f'{x:.1f}' for x in dask_s)})")
    print(f"  same rows, run for run: {same}")
    verdicts = report("targets:", [Target("dask_overhead", "<=", 1.1, q / j)])
    print(
        json.dumps(
            {
                "jobs_s": round(j, 2),
                "dask_s": round(q, 2),
                "dask_overhead": round(q / j, 3),
                "runs": len(runs),
                "per_run_s": round(sum(walls) / len(walls), 2),
                "same_rows": same,
                "verdicts": verdicts,
            }
        )
    )


if __name__ == "__main__":
    main()
