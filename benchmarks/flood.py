"""A team of processes under a flooding peer, against the same team undisturbed (not in the
test run).

The lock-step world of three robots (``coopnav-sim world``, arena seed 1, goal 1) and
three ``coopnav-agent --hal sim`` processes, with the team key the world makes and
without one (``--insecure``), undisturbed and under ``coopnav-sim flood`` for the whole
run at each rate (``--rates``, payloads a second) and kind (``malformed``,
``well-formed``). Runs go back to back in one process, each baseline first: compare
only within one run of this script.

    python benchmarks/flood.py [--rates 15000,50000] [--kinds malformed,well-formed]
                               [--keys keyed,unkeyed] [--out out/flood]

Per run: completion (simulated s) and its ratio to the undisturbed run with the same
key setting, the lock-step deadline misses (``late_ticks``), failed robots, the worst
agent's control-loop period p99 and max, and every drop by reason. Targets (per
flooded run): completion within 10 % of the undisturbed run, no deadline miss, no
failed robot, and the control loop's p99 within 1.5 times the undisturbed run's.
Last line: JSON of every run and the targets' verdicts.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from targets import Target, report

from sim_harness.serve.flood import FloodSpec
from sim_harness.serve.process_team import ProcessTeam, run_process_team, summary

WORLD = ["--arena-seed", "1", "--goal", "1"]


def one(out: Path, name: str, keyed: bool, flood: FloodSpec | None) -> dict:
    t0 = time.monotonic()
    r = run_process_team(ProcessTeam(out / name, WORLD, keyed=keyed, flood=flood))
    s = summary(r)
    s["wall_s"] = round(time.monotonic() - t0, 1)
    s["name"] = name
    print(
        f"{name}: reached {s['reached']}, completion {s['completion_time_s']} s, late ticks "
        f"{s['late_ticks']}, failed {s['failed']}, loop p99 {s['loop_p99_ms']} ms "
        f"(max {s['loop_max_ms']}), flood {(s['flood'] or {}).get('rate_hz')}/s, dropped "
        f"{s['dropped']}",
        flush=True,
    )
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rates", default="15000,50000")
    ap.add_argument("--kinds", default="malformed,well-formed")
    ap.add_argument("--keys", default="keyed,unkeyed")
    ap.add_argument("--out", type=Path, default=Path("out/flood"))
    args = ap.parse_args()
    rates = [float(x) for x in args.rates.split(",")]
    kinds = args.kinds.split(",")
    runs: list[dict] = []
    targets: list[Target] = []
    for keying in args.keys.split(","):
        keyed = keying == "keyed"
        base = one(args.out, f"{keying}-undisturbed", keyed, None)
        runs.append(base)
        for rate in rates:
            for kind in kinds:
                spec = FloodSpec("flooded", rate, kind, 3600.0)  # type: ignore[arg-type]
                s = one(args.out, f"{keying}-{kind}-{int(rate)}", keyed, spec)
                runs.append(s)
                name = s["name"]
                done = s["completion_time_s"] or float("inf")
                targets += [
                    Target(f"{name}_completion_ratio", "<=", 1.1,
                           done / base["completion_time_s"]),
                    Target(f"{name}_late_ticks", "<=", 0, s["late_ticks"]),
                    Target(f"{name}_failed", "<=", 0, s["failed"]),
                    Target(f"{name}_loop_p99_ratio", "<=", 1.5,
                           s["loop_p99_ms"] / base["loop_p99_ms"]),
                ]  # fmt: skip
    verdicts = report("targets:", targets)
    print(json.dumps({"runs": runs, "targets": verdicts}))


if __name__ == "__main__":
    main()
