"""What the live view and the record's scene cost a run: real-time factors in one run.

For teams of 3 and 15 robots on random arena 1, goal 1, the same in-process team run
(``run_team``, deterministic: every mode drives the same path) three ways, interleaved,
best of ``--repeat`` each (as timeit does; this machine's speed drifts):

- data: the record's data channels only (``RunSpec.scene=False``, as the benches run);
- scene: the default record, with the Foxglove scene (docs/viewing.md);
- live: the scene served by ``--live``'s WebSocket server, with a client connected and
  subscribed to every channel for the whole run (``coopnav-sim watch`` in its own
  process, as the Foxglove app would be).

Target: live_cost_N = rtf(scene) / rtf(live) <= 1.1 (issue: the live view costs the run
little). Also printed: scene_cost_N = rtf(data) / rtf(scene), and the record's size per
simulated minute with and without the scene. Last line: JSON with every figure and the
targets' verdicts (benchmarks/targets.py).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from targets import Target, report

from coopnav.live import LiveAddress
from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec
from sim_harness.serve.processes import free_tcp_port as free_port
from sim_harness.world.arena import random_arena

SIZES = (3, 15)
MODES = ("data", "scene", "live")
BIN = Path(sys.executable).parent


def one_run(n: int, mode: str, sim_s: float) -> dict[str, Any]:
    """One run in ``mode``: its real-time factor, record size, and what a client got."""
    with tempfile.TemporaryDirectory(prefix="coopnav-live-") as d:
        live = LiveAddress("127.0.0.1", free_port()) if mode == "live" else None
        client = None
        if live is not None:
            client = subprocess.Popen(
                [str(BIN / "coopnav-sim"), "watch", str(live), "--seconds", "0"],
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
        spec = RunSpec(
            arena=random_arena(1),
            goal_index=1,
            robots=n,
            max_time_s=sim_s,
            out_dir=Path(d),
            plot=False,
            scene=mode != "data",
            live=live,
            live_wait_s=60.0 if live is not None else 0.0,  # the client sees the whole run
        )
        result = run_team(spec)
        size = (Path(d) / "record.mcap").stat().st_size
        received = None
        if client is not None:
            out, _ = client.communicate(timeout=60)
            seen = json.loads(out.strip().splitlines()[-1])
            received = sum(c["messages"] for c in seen["channels"].values())
            if not received or not seen["closed_by_server"]:
                raise RuntimeError(f"the live client received nothing: {seen}")
    return {
        "rtf": result["sim_time_s"] / result["wall_time_s"],
        "sim_s": result["sim_time_s"],
        "mb_per_sim_min": size / 1e6 / (result["sim_time_s"] / 60.0),
        "client_messages": received,
        "record_s": result["wall_breakdown_s"]["record"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=40.0, help="simulated seconds per run")
    ap.add_argument(
        "--repeat", type=int, default=5, help="runs of each mode, interleaved; the best counts"
    )
    args = ap.parse_args()
    out: dict[str, Any] = {}
    targets: list[Target] = []
    print(
        f"{'team':>5s}{'data RTF':>10s}{'scene RTF':>11s}{'live RTF':>10s}"
        f"{'scene cost':>12s}{'live cost':>11s}{'MB/sim-min data':>17s}{'scene':>8s}"
        f"{'client msgs':>13s}"
    )
    for n in SIZES:
        best: dict[str, dict[str, Any]] = {}
        for _ in range(args.repeat):
            for mode in MODES:
                r = one_run(n, mode, args.sim_s)
                if mode not in best or r["rtf"] > best[mode]["rtf"]:
                    best[mode] = r
        data, scene, live = (best[m] for m in MODES)
        scene_cost = data["rtf"] / scene["rtf"]
        live_cost = scene["rtf"] / live["rtf"]
        targets.append(Target(f"live_cost_{n}", "<=", 1.1, live_cost))
        out[f"rtf_data_{n}"] = round(data["rtf"], 2)
        out[f"rtf_scene_{n}"] = round(scene["rtf"], 2)
        out[f"rtf_live_{n}"] = round(live["rtf"], 2)
        out[f"scene_cost_{n}"] = round(scene_cost, 3)
        out[f"live_cost_{n}"] = round(live_cost, 3)
        out[f"mb_per_sim_min_data_{n}"] = round(data["mb_per_sim_min"], 2)
        out[f"mb_per_sim_min_scene_{n}"] = round(scene["mb_per_sim_min"], 2)
        out[f"client_messages_{n}"] = live["client_messages"]
        print(
            f"{n:5d}{data['rtf']:10.2f}{scene['rtf']:11.2f}{live['rtf']:10.2f}"
            f"{scene_cost:11.3f}x{live_cost:10.3f}x{data['mb_per_sim_min']:17.2f}"
            f"{scene['mb_per_sim_min']:8.2f}{live['client_messages']:13d}"
        )
    out["targets"] = report("targets:", targets)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
