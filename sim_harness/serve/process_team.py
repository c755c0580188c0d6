"""One team as separate processes on this machine, optionally under a flooding peer.

``coopnav-sim world --lockstep`` and one ``coopnav-agent --hal sim`` per robot, each
with its own Zenoh session on loopback (the world listens, the others connect to
it), with the team key the world makes for its run (or ``--insecure``), and with
``flood`` a ``coopnav-sim flood`` peer started with the agents. Used by ``bench
faults``' flood conditions, ``benchmarks/flood.py`` and the tests: the world's
result, each agent's status line and the flood's own count.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopnav.transport.zenoh_session import loopback_config_text
from sim_harness.serve.flood import FloodSpec
from sim_harness.serve.processes import free_tcp_port, tool

RUN_TIMEOUT_S = 900.0


class ProcessTeamError(RuntimeError):
    """A process of the team failed to start or to finish."""


@dataclass
class ProcessTeam:
    """The run: the world's options (``--arena``, ``--goal``, ...), the team, the flood."""

    work: Path
    world_args: list[str]
    robots: int = 3
    team: str = "flooded"
    keyed: bool = True
    flood: FloodSpec | None = None
    agent_args: list[str] = field(default_factory=list)
    timeout_s: float = RUN_TIMEOUT_S


def _start(argv: list[str], err: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=open(err, "w"),
        stdin=subprocess.DEVNULL,
        text=True,
    )


def _last_json(p: subprocess.Popen[str], timeout_s: float) -> dict[str, Any] | None:
    out, _ = p.communicate(timeout=timeout_s)
    lines = [ln for ln in (out or "").splitlines() if ln.strip()]
    try:
        return json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        return None


def named_key_file(err: Path, world: subprocess.Popen[str], timeout_s: float = 60.0) -> Path:
    """The team key file the world (writing its stderr to ``err``) names in its first
    line of output."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        lines = err.read_text().splitlines() if err.exists() else []
        if lines:
            m = re.search(r"--team-key (\S+)\)$", lines[0])
            if m is None:
                raise ProcessTeamError(f"the world's first line names no key: {lines[0]!r}")
            return Path(m.group(1))
        if world.poll() is not None:
            break
        time.sleep(0.05)
    raise ProcessTeamError(f"the world named no team key: {err.read_text()[-2000:]}")


def run_process_team(spec: ProcessTeam) -> dict[str, Any]:
    """Run the team to the end of the world's run; the world's result with ``agents``
    (each agent's status line) and ``flood`` (the flood's count, or None)."""
    w = spec.work
    w.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    (w / "world.json5").write_text(loopback_config_text(port, []))
    (w / "peer.json5").write_text(loopback_config_text(0, [port]))
    procs: list[subprocess.Popen[str]] = []
    try:
        world = _start(
            [tool("coopnav-sim"), "world", "--lockstep", "--team", spec.team,
             "--robots", str(spec.robots), "--zenoh-config", str(w / "world.json5"),
             "--out", str(w / "out"), "--json", *spec.world_args,
             *([] if spec.keyed else ["--insecure"])],
            w / "world.err",
        )  # fmt: skip
        procs.append(world)
        key = ["--team-key", str(named_key_file(w / "world.err", world))] if spec.keyed else []
        peer = ["--zenoh-config", str(w / "peer.json5")]
        flood = None
        if spec.flood is not None:
            f = spec.flood
            flood = _start(
                [tool("coopnav-sim"), "flood", "--team", spec.team, "--rate", str(f.rate_hz),
                 "--kind", f.kind, "--seconds", str(f.seconds), "--robots", str(f.robots),
                 *peer],
                w / "flood.err",
            )  # fmt: skip
            procs.append(flood)
        agents = [
            _start(
                [tool("coopnav-agent"), "--hal", "sim", "--team", spec.team,
                 "--robot", str(k), *peer, *key, *spec.agent_args],
                w / f"agent{k}.err",
            )
            for k in range(spec.robots)
        ]  # fmt: skip
        procs += agents
        result = _last_json(world, spec.timeout_s)
        if result is None:
            raise ProcessTeamError(
                f"the world gave no result: {(w / 'world.err').read_text()[-3000:]}"
            )
        result["agents"] = [_last_json(a, 60.0) for a in agents]
        result["flood"] = None
        if flood is not None:
            if flood.poll() is None:
                flood.send_signal(signal.SIGTERM)
            result["flood"] = _last_json(flood, 30.0)
        return result
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
            if p.stdout is not None:
                p.stdout.close()


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """The figures of a flooded run: completion, deadline misses, the agents' loop
    periods (worst p99 and max), their relay rounds (negotiation.rounds) and those whose
    wait timed out, and every drop by reason (the world's, the agents'
    buses' and their links' to the world)."""
    agents = [a for a in result.get("agents", []) if a]
    drops: dict[str, int] = {}

    def add(counts: dict[str, int] | None) -> None:
        for k, n in (counts or {}).items():
            drops[k] = drops.get(k, 0) + int(n)

    add(result.get("server_dropped"))
    for a in agents:
        add(a.get("bus", {}).get("dropped"))
        add(a.get("link_dropped"))
    loops = [a.get("loop", {}) for a in agents]
    rounds = [a.get("relay_rounds", {}) for a in agents]
    return {
        "reached": result.get("reached"),
        "completion_time_s": result.get("completion_time_s"),
        "collisions_major": result.get("collisions", {}).get("major"),
        "failed": result.get("failed"),
        "late_ticks": sum(result.get("late_ticks", {}).values()),
        "loop_p99_ms": max((lp.get("period_p99_ms") or 0.0 for lp in loops), default=None),
        "loop_max_ms": max((lp.get("period_max_ms") or 0.0 for lp in loops), default=None),
        "relay_rounds": sum(r.get("relayed", 0) for r in rounds),
        "relay_rounds_timed_out": sum(r.get("timed_out", 0) for r in rounds),
        "agents_stopped": [a.get("stopped") for a in agents],
        "dropped": dict(sorted(drops.items())),
        "flood": result.get("flood"),
    }
