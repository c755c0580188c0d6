"""The Dask executor against local processes: the same quick bench, in one run.

The quick success and robustness benches (the defaults, 4 and 2 runs per course: 12
runs), once with ``--jobs 2`` (a local process pool) and once through a local Dask
cluster of 2 single-threaded worker processes (``--executor dask --jobs 2``), in
rounds of one of each, back to back (which goes first alternates). The machine's
speed drifts by a quarter or more from one round to the next, so each round's ratio
compares the two in the same state; ``dask_overhead`` is the median of the rounds'
ratios, and the times reported are the medians. The two benches' rows must be the same, run for
run (the executor changes nothing but where a run runs).

    python benchmarks/executor_scaling.py

Last line: JSON ``{"jobs_s", "dask_s", "dask_overhead", "ratios", "per_run_s", "runs", ...}``;
target ``dask_overhead`` <= 1.1. ``per_run_s`` is a run's mean cost on one worker,
from which docs/experiments.md gives the expected speed-up per added worker.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from targets import Target, report

TIMING = {"wall_time_s", "rtf", "wall_breakdown_s"}
REPEATS = {"success": "4", "robustness": "2"}
ROUNDS = 5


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
            # Each round runs both, the first of the two alternating from round to round.
            order = ("jobs", "dask") if k % 2 == 0 else ("dask", "jobs")
            for which in order:
                if which == "jobs":
                    jobs_s.append(bench(root / f"jobs{k}"))
                else:
                    dask_s.append(bench(root / f"dask{k}", "--executor", "dask"))
        same = rows(root / "jobs0") == rows(root / "dask0")
        runs = rows(root / "jobs0")
        walls = []
        for which in ("success", "robustness"):
            for line in (root / "jobs0" / which / "runs.jsonl").read_text().splitlines():
                walls.append(json.loads(line)["result"]["wall_time_s"])
    ratios = [q / j for j, q in zip(jobs_s, dask_s, strict=True)]
    overhead = statistics.median(ratios)
    j, q = statistics.median(jobs_s), statistics.median(dask_s)
    print(f"quick success + robustness ({len(runs)} runs), 2 workers, {ROUNDS} rounds:")
    print(f"  --jobs 2:              median {j:.1f} s  ({', '.join(f'{x:.1f}' for x in jobs_s)})")
    print(f"  --executor dask (2x1): median {q:.1f} s  ({', '.join(f'{x:.1f}' for x in dask_s)})")
    print(f"  dask / jobs per round: {', '.join(f'{r:.3f}' for r in ratios)}")
    print(f"  same rows, run for run: {same}")
    verdicts = report("targets:", [Target("dask_overhead", "<=", 1.1, overhead)])
    print(
        json.dumps(
            {
                "jobs_s": round(j, 2),
                "dask_s": round(q, 2),
                "dask_overhead": round(overhead, 3),
                "ratios": [round(r, 3) for r in ratios],
                "runs": len(runs),
                "per_run_s": round(sum(walls) / len(walls), 2),
                "same_rows": same,
                "verdicts": verdicts,
            }
        )
    )


if __name__ == "__main__":
    main()
