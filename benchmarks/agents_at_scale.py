"""A team of agent processes at scale against the same team in one process (not in the
test run).

On the scalability bench's course for the team's size (``scalability-N``: the 15-robot
arena scaled by the team's extent beyond 15), back to back in one run:

- one process: ``coopnav-sim run`` (the in-memory bus, every robot's controller in
  the process that steps pybullet);
- processes: ``coopnav-sim world --lockstep`` and one ``coopnav-agent --hal sim`` per
  robot, each with its own Zenoh session on loopback and the team key the world makes
  (``sim_harness.serve.process_team``): every control step waits for every agent's
  answer.

    python benchmarks/agents_at_scale.py [--robots 30] [--max-time-s 60] [--config FILE]
        [--out out/agents_at_scale]

``--config``: the controller configuration of both teams (e.g. configs/large_team.toml,
whose negotiation rounds each agent runs over Zenoh).

Per run: reached, completion (simulated s), collisions, the convergence error, the wall
time, and the wall time per round (one control step of the whole team: the wall time over
the simulated time times the control rate); for the processes the lock-step deadline
misses and the agents' control-loop periods. Last line: JSON of both runs and the ratio
of their time per round.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from sim_harness.experiments.jobs import scalability_arena
from sim_harness.serve.process_team import ProcessTeam, run_process_team, summary
from sim_harness.serve.processes import tool
from sim_harness.world.physics import PhysicsConfig

CONTROL_HZ = PhysicsConfig().control_hz


def per_round_ms(result: dict[str, Any]) -> float | None:
    sim_s, wall_s = result.get("sim_time_s"), result.get("wall_time_s")
    if not sim_s or not wall_s:
        return None
    return 1000.0 * wall_s / (sim_s * CONTROL_HZ)


def row(name: str, r: dict[str, Any], wall_s: float) -> dict[str, Any]:
    out = {
        "name": name,
        "reached": r.get("reached"),
        "completion_time_s": r.get("completion_time_s"),
        "sim_time_s": r.get("sim_time_s"),
        "collisions": r.get("collisions"),
        "convergence_error_deg": r.get("convergence_error_deg"),
        "wall_s": round(wall_s, 1),
        "per_round_ms": per_round_ms(r),
    }
    print(
        f"{name}: reached {out['reached']}, completion {out['completion_time_s']} s "
        f"(simulated {out['sim_time_s']}), collisions {out['collisions']}, convergence "
        f"{out['convergence_error_deg']}°, wall {out['wall_s']} s, "
        f"{out['per_round_ms']} ms a round",
        flush=True,
    )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=30)
    ap.add_argument(
        "--max-time-s", type=float, default=60.0, help="simulated seconds of each run at most"
    )
    ap.add_argument("--config", type=Path, default=None, help="controller configuration")
    ap.add_argument("--out", type=Path, default=Path("out/agents_at_scale"))
    args = ap.parse_args()
    config = [] if args.config is None else ["--config", str(args.config.resolve())]
    args.out.mkdir(parents=True, exist_ok=True)
    arena = args.out / f"scalability-{args.robots}.json"
    arena.write_text(scalability_arena(args.robots).model_dump_json(indent=1))
    course = ["--arena", str(arena), "--max-time-s", str(args.max_time_s)]

    t0 = time.monotonic()
    one = subprocess.run(
        [
            tool("coopnav-sim"),
            "run",
            *course,
            "--robots",
            str(args.robots),
            *config,
            "--json",
            "--out",
            str(args.out / "one"),
        ],
        capture_output=True,
        text=True,
    )  # fmt: skip  (exit status 1: the goal not reached; the result is printed either way)
    if not one.stdout.strip():
        raise SystemExit(f"coopnav-sim run gave no result: {one.stderr[-2000:]}")
    single = row(
        "one process", json.loads(one.stdout.strip().splitlines()[-1]), time.monotonic() - t0
    )

    t0 = time.monotonic()
    r = run_process_team(
        ProcessTeam(args.out / "processes", course, robots=args.robots, team="scale",
                    agent_args=config, timeout_s=args.max_time_s * 20)
    )  # fmt: skip
    procs = row("processes", r, time.monotonic() - t0)
    s = summary(r)
    procs.update(
        late_ticks=s["late_ticks"],
        failed=s["failed"],
        loop_p99_ms=s["loop_p99_ms"],
        loop_max_ms=s["loop_max_ms"],
        relay_rounds=s["relay_rounds"],
        relay_rounds_timed_out=s["relay_rounds_timed_out"],
    )
    print(
        f"processes: late ticks {procs['late_ticks']}, failed {procs['failed']}, agents' "
        f"loop p99 {procs['loop_p99_ms']} ms (max {procs['loop_max_ms']}), relay rounds "
        f"{procs['relay_rounds']} ({procs['relay_rounds_timed_out']} timed out)",
        flush=True,
    )
    ratio = (
        procs["per_round_ms"] / single["per_round_ms"]
        if procs["per_round_ms"] and single["per_round_ms"]
        else None
    )
    print(f"time per round, processes / one process: {ratio}")
    print(json.dumps({"robots": args.robots, "one": single, "processes": procs, "ratio": ratio}))


if __name__ == "__main__":
    sys.exit(main())
