"""Hardware-in-the-loop on one machine: the world, a firmware bridge and an agent per robot.

``coopnav-sim hil`` starts, as separate processes:

- ``coopnav-sim world --realtime``: the pybullet world, on the wall clock;
- per robot, ``firmware-bridge --hal sim``: the robot's firmware, attached to
  its robot of the world over Zenoh, serving it over MAVLink;
- per robot, ``coopnav-agent --hal mavlink``: the robot's controller, over
  that MAVLink link, negotiating with its teammates over Zenoh;

the MAVLink links are UDP on loopback, or with ``serial=True`` pseudo-terminal
pairs through a relay at the baud rate (``SerialLine``). When the world's run
ends (or on Ctrl-C) the agents are stopped, then the bridges; the result is
the world's, with every process's exit status and the links' counters.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coopnav.transport.auth import TeamKey
from coopnav.transport.zenoh_session import loopback_config_text
from sim_harness.serve.processes import free_tcp_port, free_udp_port, tool

STOP_TIMEOUT_S = 10.0


@dataclass
class HilSpec:
    """What ``coopnav-sim hil`` runs: the world's options are passed to it unchanged."""

    team: str
    robots: int
    world_args: list[str]  # the team run's options (--arena, --goal, --seed, ...)
    agent_args: list[str] = field(default_factory=list)  # --config ... for every agent
    serial: bool = False
    baud: int = 57600
    signing_key: Path | None = None
    out: Path | None = None
    join_timeout_s: float = 60.0
    agent_gap_s: float = 0.0  # start each agent this long after the one before
    profile: str = "contract"  # the bridges' firmware: "contract" | "ardupilot"
    insecure: bool = False  # no team key (default: one made for the run, given to all)


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen[str]
    err_path: Path

    def last_json(self) -> dict[str, Any] | None:
        out = self.popen.stdout.read() if self.popen.stdout else ""
        lines = [ln for ln in (out or "").splitlines() if ln.strip()]
        try:
            return json.loads(lines[-1]) if lines else None
        except json.JSONDecodeError:
            return None

    def stderr_tail(self, n: int = 5) -> str:
        try:
            return "\n".join(self.err_path.read_text().splitlines()[-n:])
        except OSError:
            return ""


class Hil:
    def __init__(self, spec: HilSpec, work: Path) -> None:
        self.spec = spec
        self.work = work
        self.procs: dict[str, Proc] = {}
        self.lines: list[Any] = []
        self.zport = free_tcp_port()
        (work / "world.json5").write_text(loopback_config_text(self.zport, []))
        (work / "peer.json5").write_text(loopback_config_text(0, [self.zport]))
        # The agent waits for its bridge, which waits for the world's first frame.
        (work / "mavlink.toml").write_text(f"connect_timeout_s = {spec.join_timeout_s}\n")
        # One team key for the run, handed to every process on the team's Zenoh keys.
        if spec.insecure:
            self.team_key = ["--insecure"]
        else:
            TeamKey.make_file(work / "team.key")
            self.team_key = ["--team-key", str(work / "team.key")]

    def _start(self, name: str, argv: list[str]) -> Proc:
        err = self.work / f"{name}.err"
        p = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=open(err, "w"),  # noqa: SIM115 - the child holds it
            stdin=subprocess.DEVNULL,
            text=True,
            start_new_session=True,  # Ctrl-C reaches hil, which stops them in order
        )
        proc = Proc(name, p, err)
        self.procs[name] = proc
        return proc

    def _links(self) -> list[tuple[str, str]]:
        """Each robot's (bridge device, agent device)."""
        s = self.spec
        if s.serial:
            from coopnav.hal.mavlink.serial_line import SerialLine

            self.lines = [SerialLine(s.baud) for _ in range(s.robots)]
            return [(ln.a_path, ln.b_path) for ln in self.lines]
        ports = [free_udp_port() for _ in range(s.robots)]
        return [(f"udpin:127.0.0.1:{p}", f"udpout:127.0.0.1:{p}") for p in ports]

    def start(self) -> None:
        s, w = self.spec, self.work
        out = ["--out", str(s.out)] if s.out is not None else []
        key = ["--signing-key", str(s.signing_key)] if s.signing_key is not None else []
        self._start(
            "world",
            [
                tool("coopnav-sim"),
                "world",
                "--realtime",
                "--team",
                s.team,
                "--robots",
                str(s.robots),
                "--zenoh-config",
                str(w / "world.json5"),
                "--join-timeout-s",
                str(s.join_timeout_s),
                "--json",
                *s.world_args,
                *out,
                *self.team_key,
            ],
        )
        for k, (bridge_dev, agent_dev) in enumerate(self._links()):
            tlog = ["--tlog", str((s.out or w) / f"bridge{k}.tlog")]
            agent_tlog = ["--tlog", str((s.out or w) / f"agent{k}.tlog")]
            self._start(
                f"bridge{k}",
                [
                    tool("firmware-bridge"),
                    "--hal",
                    "sim",
                    "--team",
                    s.team,
                    "--robot",
                    str(k),
                    "--device",
                    bridge_dev,
                    "--baud",
                    str(s.baud),
                    "--zenoh-config",
                    str(w / "peer.json5"),
                    "--profile",
                    s.profile,
                    *key,
                    *([] if s.insecure else self.team_key),
                    *tlog,
                ],
            )
            if k and s.agent_gap_s > 0:
                time.sleep(s.agent_gap_s)
            self._start(
                f"agent{k}",
                [
                    tool("coopnav-agent"),
                    "--hal",
                    "mavlink",
                    "--team",
                    s.team,
                    "--robot",
                    str(k),
                    "--device",
                    agent_dev,
                    "--baud",
                    str(s.baud),
                    "--hal-config",
                    str(w / "mavlink.toml"),
                    "--zenoh-config",
                    str(w / "peer.json5"),
                    *key,
                    *self.team_key,
                    *agent_tlog,
                    *s.agent_args,
                ],
            )

    def running(self) -> dict[str, bool]:
        return {n: p.popen.poll() is None for n, p in self.procs.items()}

    def wait_world(self, tick: Callable[[], None] | None = None) -> None:
        world = self.procs["world"].popen
        while world.poll() is None:
            if tick is not None:
                tick()
            with contextlib.suppress(subprocess.TimeoutExpired):
                world.wait(timeout=0.5)

    def _stop(self, names: list[str], sig: int) -> None:
        for n in names:
            p = self.procs[n].popen
            if p.poll() is None:
                p.send_signal(sig)
        end = time.monotonic() + STOP_TIMEOUT_S
        for n in names:
            p = self.procs[n].popen
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)

    def stop(self) -> None:
        """Agents first (each stops and disarms its robot), then bridges, then the world."""
        n = self.spec.robots
        self._stop([f"agent{k}" for k in range(n)], signal.SIGTERM)
        self._stop([f"bridge{k}" for k in range(n)], signal.SIGTERM)
        self._stop(["world"], signal.SIGINT)
        for line in self.lines:
            line.close()

    def report(self) -> dict[str, Any]:
        """The world's result, with every process's exit status and the links' counters."""
        statuses = {n: p.last_json() for n, p in self.procs.items()}
        result = statuses.pop("world") or {}
        links: dict[str, Any] = {}
        for k in range(self.spec.robots):
            b, a = statuses.get(f"bridge{k}") or {}, statuses.get(f"agent{k}") or {}
            links[str(k)] = {
                "bridge": {
                    "stopped": b.get("stopped"),
                    "events": b.get("events"),
                    "profile": b.get("profile", "contract"),
                    **b.get("link", {}),
                },
                "agent": {"stopped": a.get("stopped"), **a.get("mavlink", {})},
            }
            if self.lines:
                links[str(k)]["serial"] = self.lines[k].counters()
        result["hil"] = {
            "exit_status": {n: p.popen.returncode for n, p in self.procs.items()},
            "links": links,
            "transport": "serial" if self.spec.serial else "udp",
        }
        failed = {
            n: p.stderr_tail() for n, p in self.procs.items() if p.popen.returncode not in (0, None)
        }
        if failed:
            result["hil"]["errors"] = failed
        return result


def run_hil(spec: HilSpec, tick: Callable[[Hil], None] | None = None) -> dict[str, Any]:
    """Run the stack to the end of the world's run (or Ctrl-C); the report."""
    with tempfile.TemporaryDirectory(prefix="coopnav-hil-") as tmp:
        work = Path(tmp)
        if spec.out is not None:
            spec.out.mkdir(parents=True, exist_ok=True)
        hil = Hil(spec, work)
        interrupted = False
        try:
            hil.start()
            hil.wait_world(None if tick is None else lambda: tick(hil))
        except KeyboardInterrupt:
            interrupted = True
        finally:
            hil.stop()
        result = hil.report()
        if interrupted:
            result["hil"]["interrupted"] = True
        if spec.out is not None:
            for name in hil.procs:
                src = work / f"{name}.err"
                if src.exists():
                    shutil.copy(src, spec.out / f"{name}.log")
        return result
