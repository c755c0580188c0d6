"""Real processes on loopback: a world server and agents, each with its own Zenoh session.

Multicast scouting is off; every process connects to the world server's
explicit endpoint and gossip finds the rest (peer to peer).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopnav.transport import keys
from coopnav.transport.world_messages import SenseMessage, decode_world
from coopnav.transport.zenoh_session import loopback_config_text, open_session
from sim_harness.serve.processes import free_tcp_port as free_port

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[2]


def short_arena(path: Path, goal_x_m: float = 8.5) -> Path:
    """A short course with an obstacle just off the straight line to the goal."""
    path.write_text(
        json.dumps(
            {
                "name": "short",
                "size_m": [goal_x_m + 4.0, 8.0],
                "obstacles": [{"x_m": 5.5, "y_m": 4.3, "radius_m": 0.4}],
                "start": {"x_m": 2.0, "y_m": 4.0, "yaw_deg": 0.0},
                "goals": [{"x_m": goal_x_m, "y_m": 4.0}],
                "goal_radius_m": 1.0,
            }
        )
    )
    return path


def facing_obstacle_arena(path: Path) -> Path:
    """A short course whose team meets an obstacle close enough to backtrack from it."""
    path.write_text(
        json.dumps(
            {
                "name": "facing",
                "size_m": [14.0, 8.0],
                "obstacles": [{"x_m": 4.0, "y_m": 4.2, "radius_m": 0.9}],
                "start": {"x_m": 2.0, "y_m": 4.0, "yaw_deg": 0.0},
                "goals": [{"x_m": 10.0, "y_m": 4.0}],
                "goal_radius_m": 1.0,
            }
        )
    )
    return path


def backtracking_ticks(record: dict[str, Any]) -> tuple[int, int]:
    """(ticks in which some robot backtracks, ticks in which the robots disagree)."""
    states = [{r["state"] for r in m["robots"]} for m in record["/robots"]]
    return sum("backtrack" in s for s in states), sum(len(s) > 1 for s in states)


@dataclass
class Team:
    """The Zenoh configurations, key and processes of one team under test."""

    dir: Path
    name: str
    port: int = field(default_factory=free_port)
    procs: list[subprocess.Popen[str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.world_conf = self.dir / "world.json5"
        self.world_conf.write_text(loopback_config_text(self.port, []))
        self.peer_conf = self.dir / "peer.json5"
        self.peer_conf.write_text(loopback_config_text(0, [self.port]))
        self.key = self.dir / "team.key"
        self.key.write_text(os.urandom(32).hex())

    def _start(self, args: list[str], log: str) -> subprocess.Popen[str]:
        p = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=open(self.dir / log, "w"),  # noqa: SIM115 - closed with the process
            text=True,
            cwd=ROOT,
        )
        self.procs.append(p)
        return p

    def world(self, *extra: str, robots: int = 3, own_key: bool = False) -> subprocess.Popen[str]:
        """The world server; without ``--team-key`` in ``extra`` it runs ``--insecure``,
        or with ``own_key`` makes its own key (read it with ``world_key``)."""
        if "--team-key" not in extra and not own_key:
            extra = (*extra, "--insecure")
        return self._start(
            [
                str(BIN / "coopnav-sim"),
                "world",
                "--robots",
                str(robots),
                "--team",
                self.name,
                "--zenoh-config",
                str(self.world_conf),
                "--out",
                str(self.dir / "out"),
                "--json",
                *extra,
            ],
            "world.err",
        )

    def world_key(self, timeout_s: float = 30.0) -> Path:
        """The key file the world named in its first line of output."""
        from sim_harness.serve.process_team import named_key_file

        world = next(p for p in self.procs if "world" in p.args)
        return named_key_file(self.dir / "world.err", world, timeout_s)

    def agent(self, robot: int, *extra: str, hal: str = "sim") -> subprocess.Popen[str]:
        conf = [] if "--zenoh-config" in extra else ["--zenoh-config", str(self.peer_conf)]
        return self._start(
            [
                str(BIN / "coopnav-agent"),
                "--hal",
                hal,
                "--team",
                self.name,
                "--robot",
                str(robot),
                *conf,
                *extra,
            ],
            f"agent{robot}-{len(self.procs)}.err",
        )

    def _wait_for(
        self, key_expr: str, on_sample: Any, done: threading.Event, timeout_s: float
    ) -> bool:
        """Subscribe to ``key_expr`` from a session of our own until ``on_sample`` sets
        ``done`` or ``timeout_s`` passes; whether it was set."""
        session = open_session(str(self.peer_conf))
        try:
            sub = session.declare_subscriber(key_expr, on_sample)
            ok = done.wait(timeout_s)
            sub.undeclare()
        finally:
            session.close()
        return ok

    def wait_sim_time(self, t_s: float, timeout_s: float) -> float:
        """Block until the world server has simulated ``t_s`` seconds (as the sensor
        frames it serves robot 0 tell); the simulated time seen. Tests time their
        faults on the simulated clock, which does not depend on how fast the machine is."""
        seen = threading.Event()
        now = [0.0]

        def on_sense(sample: Any) -> None:
            now[0] = decode_world(sample.payload.to_bytes(), SenseMessage).t_s
            if now[0] >= t_s:
                seen.set()

        if not self._wait_for(keys.sense_key(self.name, 0), on_sense, seen, timeout_s):
            raise AssertionError(
                f"the world reached only t={now[0]:.2f} s of {t_s} s in {timeout_s} s"
            )
        return now[0]

    def wait_publishing(self, robots: int, timeout_s: float, messages: int = 1) -> None:
        """Block until robots 0..robots-1 have each published ``messages`` negotiation
        messages (counted from when this starts listening)."""
        counts: dict[int, int] = {}
        every = threading.Event()

        def on_state(sample: Any) -> None:
            rid = keys.robot_id_of(str(sample.key_expr))
            if rid is not None:
                counts[rid] = counts.get(rid, 0) + 1
            if all(counts.get(k, 0) >= messages for k in range(robots)):
                every.set()

        if not self._wait_for(keys.state_wildcard(self.name), on_state, every, timeout_s):
            raise AssertionError(
                f"messages per robot in {timeout_s} s: {dict(sorted(counts.items()))}, "
                f"needed {messages} from each of robots 0..{robots - 1}"
            )

    def stop_all(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGKILL)
            p.wait(timeout=10)
            if p.stdout is not None:
                p.stdout.close()


def last_json(p: subprocess.Popen[str], timeout_s: float) -> tuple[int, dict[str, Any]]:
    """Wait for the process; its exit status and its last stdout line as JSON."""
    out, _ = p.communicate(timeout=timeout_s)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert lines, "the process printed nothing on stdout"
    return p.returncode, json.loads(lines[-1])
