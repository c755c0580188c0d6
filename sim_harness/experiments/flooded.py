"""``bench faults``' flood conditions: the team as separate processes (a lock-step world
server and one agent per robot over Zenoh on loopback, ``sim_harness.serve.process_team``)
with a ``coopnav-sim flood`` peer for the whole run, with the team key the world makes
and without one. The row's result is the world's, with the flood's figures
(``process_team.summary``: deadline misses, the agents' control-loop period, drops by
reason, the flood's own rate)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim_harness.serve.flood import FloodSpec
from sim_harness.serve.process_team import ProcessTeam, run_process_team, summary

if TYPE_CHECKING:
    from sim_harness.world.arena import Arena

FLOOD_S = 3600.0  # longer than any run: the flood stops with the run


def parse_flood(text: str) -> tuple[float, str, bool]:
    """(rate, kind, keyed) of a job's ``flood`` field, "RATE:KIND:keyed|unkeyed"."""
    rate, kind, keying = text.split(":")
    if keying not in ("keyed", "unkeyed"):
        raise ValueError(f"flood {text!r}: the last part must be keyed or unkeyed")
    return float(rate), kind, keying == "keyed"


def run_flooded(flood: str, arena: Arena, goal: int, seed: int, robots: int) -> dict[str, Any]:
    """One run of a team of ``robots`` processes on ``arena`` to ``goal`` under ``flood``
    ("RATE:KIND:keyed|unkeyed"); the world's result with the flood's figures."""
    rate, kind, keyed = parse_flood(flood)
    with tempfile.TemporaryDirectory(prefix="coopnav-flood-") as d:
        work = Path(d)
        (work / "arena.json").write_text(arena.to_json())
        world = ["--arena", str(work / "arena.json"), "--goal", str(goal), "--seed", str(seed)]
        spec = FloodSpec("flooded", rate, kind, FLOOD_S, robots)  # type: ignore[arg-type]
        result = run_process_team(ProcessTeam(work, world, robots=robots, keyed=keyed, flood=spec))
    figures = summary(result)
    keep = (
        "reached", "completion_time_s", "sim_time_s", "collisions", "failed", "failed_ids",
        "recovered_ids", "late_ticks", "heading_error_deg", "cooperation", "wall_time_s",
    )  # fmt: skip
    out = {k: result.get(k) for k in keep}
    out["flood"] = figures
    out["faults"] = len(result.get("faults", []))
    return out
