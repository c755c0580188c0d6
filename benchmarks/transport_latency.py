"""One-way latency between two processes on loopback, and one negotiation round of 15 agents.

In one run, with the same payload (an encoded negotiation message):

- udp: a plain UDP socket ping-pong (the floor);
- zenoh: a bare zenoh-python publisher/subscriber ping-pong, no coopnav code;
- zenoh_keys: the same, declared as the bus declares (each robot's state key,
  a subscription to the team's state wildcard, no delivery to itself, a
  presence token and a presence subscriber): what Zenoh itself costs for the
  bus's key space, so that bus / zenoh_keys is coopnav's own share;
- bus: coopnav's ``ZenohBus`` end to end (encode, sign with a team key,
  publish, receive, verify, validate, decode) — the pong is published by the
  other process's bus from its receive callback;
- round_15: 15 agent processes (``ZenohBus`` each with the default
  configuration, a row 1 m apart, the neighbours k-1 and k+1): from a
  coordinator's "go" until every agent has published its message and heard
  both its neighbours' messages of that round and said so — the time for one
  full negotiation round. Each agent ticks on its own thread at 60 Hz of the
  sender's clock: its bus receives everyone's beacons (10 Hz) and the
  full-rate messages of its neighbours and one spare;
- round_15_all: the same agents with beacons off (``beacon_period_s = 0``):
  every message reaches every agent at full rate;
- round_15_zenoh: the same rounds through bare zenoh-python, no coopnav code,
  every agent's payload reaching every other agent (the traffic of
  round_15_all): the baseline;
- round_15_zenoh_scoped: bare zenoh-python carrying the traffic of round_15
  (each agent publishes a beacon at most every 0.1 s, hears every beacon and
  subscribes to the full-rate messages of its three nearest): the baseline
  of the bus as configured.

The ping-pong buses have beacons off (two robots, each the other's
neighbour). Each measurement is taken in blocks, the transports or groups in
turn, so that a machine whose speed drifts weighs on all alike.

One-way latency is half the round trip; round trips start at most 800 a second
(the bus takes a sender's numbers only as fast as a robot could count them).
Zenoh processes use explicit loopback endpoints with multicast scouting off.

Last line: JSON with udp_p50_us, udp_p99_us, zenoh_p50_us, zenoh_p99_us,
bus_p50_us, bus_p99_us, bus_overhead_p50 (bus / zenoh), zenoh_keys_p50_us,
zenoh_keys_p99_us, bus_overhead_keys_p50 (bus / zenoh_keys), round_15_ms
(median over rounds), round_15_p99_ms, round_15_all_ms, round_15_zenoh_ms
round_15_overhead (round_15 / round_15_zenoh), round_15_zenoh_scoped_ms and
round_15_scoped_overhead (round_15 / round_15_zenoh_scoped), round_15_cpu_ms (each
group's agents' CPU time a round, ms: a round of 15 processes on two cores lasts
about half of it), stages_hot_us and
stages_idle_us (µs of each step of one message's Python in the bus, sender and
receiver, run back to back and right after an idle gap: ``stage_costs``), and
targets (each target's verdict: met, not_met, or out_of_reach_here when bare
Zenoh in the same run is itself beyond it; see targets.py).
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from targets import Target, report

from coopnav.core import NeighbourState
from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.bus import BusConfig
from coopnav.transport.messages import Envelope
from coopnav.transport.zenoh_session import loopback_config_text, open_session
from sim_harness.serve.processes import cpu_s
from sim_harness.serve.processes import free_tcp_port as free_port

KEY = TeamKey(b"benchmark team key, 32 bytes ok!")
TEAM = "bench"


def envelope(rid: int, seq: int) -> Envelope:
    return Envelope(TEAM, 1, seq, 0.05 * seq, NeighbourState(rid, 0.4, 1.2), (0.0, 0.0))


PAYLOAD = envelope(0, 1).encode()
# Two robots, each the other's neighbour: every message at full rate, no beacon copies
# (which would wake the pinger twice per pong).
PING_BUS = BusConfig(beacon_period_s=0.0)
# 800 round trips a second at most: below the fastest a sender's numbers may grow
# (MAX_SEQ_RATE_HZ, 1000) and the bus's rate limit per key (1000 a second).
PING_GAP_NS = 1_250_000
TICK_S = 0.05  # an agent's control period (20 Hz): each tick polls its bus


def spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, __file__, *args], stdout=subprocess.PIPE, text=True)


def ready(p: subprocess.Popen[str]) -> None:
    assert p.stdout is not None
    line = p.stdout.readline()
    if line.strip() != "ready":
        raise RuntimeError(f"helper process failed to start: {line!r}")


def stats_us(rtt_ns: list[int]) -> tuple[float, float]:
    one_way = np.asarray(rtt_ns) / 2e3
    return float(np.percentile(one_way, 50)), float(np.percentile(one_way, 99))


def round_trips(
    n: int,
    ping: Callable[[], None],
    pong: threading.Event,
    what: str,
    wait: Callable[[float], bool] | None = None,
) -> list[int]:
    """n round trips in ns: ``ping`` sends, the echo's answer sets ``pong`` (``wait``:
    how this side waits for it, when not on ``pong`` itself)."""
    wait = wait or pong.wait
    out = []
    t0 = 0
    for _ in range(n):
        # At most one round trip per PING_GAP_NS, every transport alike: the bus takes a
        # sender's numbers only as fast as a robot could count them (handshake.py).
        gap = t0 + PING_GAP_NS - time.perf_counter_ns()
        if gap > 0:
            time.sleep(gap / 1e9)
        pong.clear()
        t0 = time.perf_counter_ns()
        ping()
        if not wait(2.0):
            raise RuntimeError(f"{what} pong lost")
        out.append(time.perf_counter_ns() - t0)
    return out


# -- udp -----------------------------------------------------------------------
def udp_echo(port: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    print("ready", flush=True)
    while True:
        data, addr = s.recvfrom(4096)
        if data == b"quit":
            return
        s.sendto(data, addr)


class UdpPing:
    def __init__(self) -> None:
        self.port = free_port()
        self.proc = spawn("--role", "udp", "--port", str(self.port))
        ready(self.proc)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.settimeout(2.0)

    def block(self, n: int) -> list[int]:
        out = []
        for _ in range(n):
            t0 = time.perf_counter_ns()
            self.sock.sendto(PAYLOAD, ("127.0.0.1", self.port))
            self.sock.recvfrom(4096)
            out.append(time.perf_counter_ns() - t0)
        return out

    def close(self) -> None:
        self.sock.sendto(b"quit", ("127.0.0.1", self.port))
        self.proc.wait(timeout=10)
        self.sock.close()


# -- bare zenoh ------------------------------------------------------------------
def declare_ping_side(
    s: zenoh.Session, me: int, bus_keys: bool, on_sample: Callable[[Any], None]
) -> tuple[Any, list[Any]]:
    """Robot ``me``'s bare-Zenoh side of a ping-pong: its publisher, and what else it
    declared. ``bus_keys``: declared as the bus declares them (its state key, the
    team's state wildcard, no delivery to itself, a presence token and a presence
    subscriber); otherwise one plain key each way."""
    if not bus_keys:
        pub = s.declare_publisher("bench/ping" if me == 0 else "bench/pong", express=True)
        return pub, [s.declare_subscriber("bench/pong" if me == 0 else "bench/ping", on_sample)]
    remote = zenoh.Locality.REMOTE
    pub = s.declare_publisher(keys.state_key(TEAM, me), express=True, allowed_destination=remote)
    return pub, [
        s.declare_subscriber(keys.state_wildcard(TEAM), on_sample, allowed_origin=remote),
        s.liveliness().declare_token(keys.agent_presence_key(TEAM, me, 1)),
        s.liveliness().declare_subscriber(keys.agent_presence_wildcard(TEAM), lambda _s: None),
    ]


def zenoh_echo(conf: str, bus_keys: bool) -> None:
    s = open_session(conf)
    done = threading.Event()
    box: dict[str, Any] = {}

    def on_ping(sample) -> None:  # type: ignore[no-untyped-def]
        data = sample.payload.to_bytes()
        if data == b"quit":
            done.set()
        else:
            box["pub"].put(data)

    box["pub"], entities = declare_ping_side(s, 1, bus_keys, on_ping)
    print("ready", flush=True)
    done.wait()
    for e in entities:
        e.undeclare()
    s.close()


class ZenohPing:
    def __init__(self, confs: tuple[str, str], bus_keys: bool = False) -> None:
        self.session = open_session(confs[0])
        role = "zenoh_keys" if bus_keys else "zenoh"
        self.proc = spawn("--role", role, "--conf", confs[1])
        ready(self.proc)
        self.got = threading.Event()
        self.pub, self.entities = declare_ping_side(
            self.session, 0, bus_keys, lambda _s: self.got.set()
        )
        time.sleep(0.5)  # routes settle

    def block(self, n: int) -> list[int]:
        return round_trips(n, lambda: self.pub.put(PAYLOAD), self.got, "zenoh")

    def close(self) -> None:
        self.pub.put(b"quit")
        self.proc.wait(timeout=10)
        for e in self.entities:
            e.undeclare()
        self.session.close()


# -- coopnav bus -------------------------------------------------------------------
def bus_echo(conf: str) -> None:
    from coopnav.transport.zenoh_bus import ZenohBus

    s = open_session(conf)
    done = threading.Event()
    bus: ZenohBus

    def on_msg(env: Envelope) -> None:
        bus.publish(envelope(1, env.seq))

    signal.signal(signal.SIGTERM, lambda *_: done.set())

    bus = ZenohBus(s, TEAM, 1, 1, PING_BUS, KEY, listener=on_msg)
    print("ready", flush=True)
    while not done.is_set():
        # The agent's thread ticks at 1 / TICK_S (woken sooner by what goes beyond the
        # budget): the handshake's announcements, and a poll that renews the budget of
        # what the bus decodes on arrival and hands to on_msg from Zenoh's thread.
        bus.announce()
        bus.wait(TICK_S)
        bus.poll()
    bus.close()
    s.close()


class BusPing:
    def __init__(self, confs: tuple[str, str]) -> None:
        from coopnav.transport.zenoh_bus import ZenohBus

        self.session = open_session(confs[0])
        self.proc = spawn("--role", "bus", "--conf", confs[1])
        ready(self.proc)
        self.got = threading.Event()
        self.bus = ZenohBus(
            self.session, TEAM, 0, 1, PING_BUS, KEY, listener=lambda _e: self.got.set()
        )
        self.seq = 0
        self._polled = 0.0
        self._settle()

    def _settle(self, timeout_s: float = 20.0) -> None:
        """Until the two buses have verified each other's start (the handshake) and a
        ping comes back."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.got.clear()
            self._ping()
            if self._wait(0.2):
                return
        raise RuntimeError("the bus echo never answered (handshake not completed)")

    def _ping(self) -> None:
        self.seq += 1
        now = time.monotonic()
        if now - self._polled >= TICK_S:  # the agent's tick: renews the decode budget
            self._polled = now
            self.bus.poll()
        self.bus.publish(envelope(0, self.seq))

    def _wait(self, timeout_s: float) -> bool:
        """As the bare ping waits: on what its receive callback (the bus's listener) sets;
        a tick's poll meanwhile takes what went beyond the budget."""
        end = time.monotonic() + timeout_s
        while not self.got.wait(max(0.0, min(TICK_S, end - time.monotonic()))):
            if time.monotonic() >= end:
                return False
            self.bus.poll()
        return True

    def block(self, n: int) -> list[int]:
        return round_trips(n, self._ping, self.got, "bus", self._wait)

    def close(self) -> None:
        # The echo stops on SIGTERM (a message numbered 0 would be dropped as replayed).
        self.proc.terminate()
        self.proc.wait(timeout=10)
        self.bus.close()
        self.session.close()


def interleaved(pingers: dict[str, Any], n: int, warm: int, blocks: int) -> dict[str, list[int]]:
    """n round trips per transport, in blocks taken in turn, so that a machine whose
    speed drifts during the run weighs on every transport alike."""
    for p in pingers.values():
        p.block(warm)
    out: dict[str, list[int]] = {name: [] for name in pingers}
    for _ in range(blocks):
        for name, p in pingers.items():
            out[name] += p.block(max(1, n // blocks))
    return out


# -- what a hop's Python costs, back to back and after an idle gap -----------------
STAGES = ("build", "encode", "seal", "checks", "decode")


def stage_costs(repeat: int = 1500, idle_s: float = PING_GAP_NS / 2e9) -> dict[str, dict]:
    """µs (median) of each step of the Python one message costs the bus, sender and
    receiver (build the envelope, encode, seal; the cheap checks, decode), in one
    thread: ``hot``, run again and again; ``idle``, the steps of one message in turn
    right after a sleep of ``idle_s`` (half the ping's gap, as a receiver waits for the
    next message), as a hop runs in a thread that has just woken."""
    from coopnav.transport.gate import Gate, negotiation_prefix
    from coopnav.transport.messages import MAX_MESSAGE_BYTES, MESSAGE_VERSION, decode

    key_expr = keys.state_key(TEAM, 0)
    # No rate limit: the hot loop sends far faster than any robot.
    gate = Gate(KEY, MAX_MESSAGE_BYTES, negotiation_prefix(MESSAGE_VERSION, TEAM), rate_hz=1e9)
    box: dict[str, Any] = {"seq": 1}

    def build() -> None:
        box["seq"] += 1
        box["env"] = envelope(0, box["seq"])

    steps: dict[str, Callable[[], Any]] = {
        "build": build,
        "encode": lambda: box.__setitem__("data", box["env"].encode()),
        "seal": lambda: box.__setitem__("sealed", seal(KEY, key_expr, box["data"])),
        "checks": lambda: box.__setitem__("admitted", gate.admit(key_expr, box["sealed"])),
        "decode": lambda: decode(box["admitted"]),
    }
    hot: dict[str, list[int]] = {k: [] for k in STAGES}
    idle: dict[str, list[int]] = {k: [] for k in STAGES}
    for mode, out in (("hot", hot), ("idle", idle)):
        for _ in range(repeat):
            if mode == "idle":
                time.sleep(idle_s)
            for name in STAGES:
                t0 = time.perf_counter_ns()
                steps[name]()
                out[name].append(time.perf_counter_ns() - t0)
    if box["admitted"] is None:
        raise RuntimeError("the stage costs' gate dropped its own message")
    med = {
        mode: {k: float(np.median(v)) / 1e3 for k, v in out.items()}
        for mode, out in (("hot", hot), ("idle", idle))
    }
    return {mode: {**m, "total": sum(m.values())} for mode, m in med.items()}


# -- one negotiation round of 15 agents ---------------------------------------------
ROUND_GROUPS = ("zenoh", "bus_all", "zenoh_scoped", "bus")


def round_agent(conf: str, k: int, n_agents: int, group: str) -> None:
    from coopnav.transport.zenoh_bus import ZenohBus

    bare = group.startswith("zenoh")
    team = f"{TEAM}-{group}"
    s = open_session(conf)
    want = {j for j in (k - 1, k + 1) if 0 <= j < n_agents}
    heard: dict[int, int] = {}
    lock = threading.Lock()
    current = [0]
    done_pub = s.declare_publisher(f"bench/{group}/done/{k}", express=True)
    bus: ZenohBus

    def check() -> None:
        r = current[0]
        if r and all(heard.get(j, 0) >= r for j in want):
            current[0] = 0
            done_pub.put(str(r).encode())

    def on_msg(env: Envelope) -> None:
        with lock:
            heard[env.robot_id] = max(heard.get(env.robot_id, 0), env.seq)
            check()

    ticks: queue.SimpleQueue[int] = queue.SimpleQueue()
    # The agent's thread sleeps until a "go" comes, or a neighbour's message beyond what
    # the bus decodes on arrival (it sets this when it queues one), as an agent that
    # reacts to its neighbours does; the listener sees the rest on Zenoh's thread.
    wake = threading.Event()

    def on_go(sample) -> None:  # type: ignore[no-untyped-def]
        ticks.put(int(sample.payload.to_bytes()))
        wake.set()

    def tick(r: int) -> None:
        # As an agent's tick on its own thread (at 60 Hz of the sender's clock): publish
        # this round's message, then take the neighbours (which keeps the bus's
        # subscriptions on the robots it may use).
        with lock:
            current[0] = r
        t_s = r / 60.0
        pos = (float(k), 0.0)
        bus.publish(Envelope(team, 1, r, t_s, NeighbourState(k, 0.4, 1.2), pos))
        bus.heard(pos, t_s)
        with lock:
            check()

    if bare:
        # The same traffic with no coopnav code: raw payloads on the bus's keys, the
        # sender read from the key, the round number from the payload's first bytes.
        # zenoh_scoped carries what the bus with beacons carries: beacons from all,
        # full-rate messages from the three nearest (the two neighbours and a spare).
        scoped = group == "zenoh_scoped"
        beacon_s = BusConfig().beacon_period_s
        pub = s.declare_publisher(
            keys.state_key(team, k), express=True, allowed_destination=zenoh.Locality.REMOTE
        )
        beacon_pub = (
            s.declare_publisher(
                keys.beacon_key(team, k), express=True, allowed_destination=zenoh.Locality.REMOTE
            )
            if scoped
            else None
        )

        def on_raw(sample) -> None:  # type: ignore[no-untyped-def]
            rid = int(str(sample.key_expr).split("/")[4])
            r = int.from_bytes(sample.payload.to_bytes()[:4], "little")
            with lock:
                heard[rid] = max(heard.get(rid, 0), r)
                check()

        remote = zenoh.Locality.REMOTE
        if scoped:
            nearest = sorted((j for j in range(n_agents) if j != k), key=lambda j: abs(j - k))
            raws = [
                s.declare_subscriber(keys.state_key(team, j), on_raw, allowed_origin=remote)
                for j in nearest[:3]
            ]
            raws.append(
                s.declare_subscriber(keys.beacon_wildcard(team), on_raw, allowed_origin=remote)
            )
        else:
            raws = [s.declare_subscriber(keys.state_wildcard(team), on_raw, allowed_origin=remote)]

        class _Raw:
            beacon_t_s = -math.inf

            def publish(self, env: Envelope) -> None:
                data = env.seq.to_bytes(4, "little") + PAYLOAD
                pub.put(data)
                if beacon_pub is not None and not (0.0 <= env.t_s - self.beacon_t_s < beacon_s):
                    beacon_pub.put(data)
                    self.beacon_t_s = env.t_s

            def poll(self) -> None:
                pass

            def heard(self, _pos: tuple[float, float], _t_s: float) -> list[Envelope]:
                return []

            def close(self) -> None:
                for sub in raws:
                    sub.undeclare()
                pub.undeclare()
                if beacon_pub is not None:
                    beacon_pub.undeclare()

        bus = _Raw()  # type: ignore[assignment]
    else:
        cfg = BusConfig(beacon_period_s=0.0) if group == "bus_all" else BusConfig()
        bus = ZenohBus(s, team, k, 1, cfg, KEY, listener=on_msg, wake=wake)
    go = s.declare_subscriber(f"bench/{group}/go", on_go)
    print("ready", flush=True)
    last = 0
    running = True
    while running:
        # Whatever clears ``wake`` (poll) runs before the "go"s are taken: one that comes
        # later sets it again for the next wait.
        if not wake.wait(0.05):
            bus.heard((float(k), 0.0), last / 60.0)  # between rounds, as an idle tick
        elif bare:
            wake.clear()
        else:
            bus.poll()  # decode what came; the listener sees the neighbours' messages
        while running:
            try:
                r = ticks.get_nowait()
            except queue.Empty:
                break
            if r == 0:
                running = False
            else:
                last = r
                tick(r)
    go.undeclare()
    bus.close()
    s.close()


class RoundGroup:
    """15 agent processes and the coordinator's end of their rounds."""

    def __init__(self, session: Any, conf: str, n_agents: int, group: str) -> None:
        self.n_agents = n_agents
        self.procs = [
            spawn(
                "--role",
                "round",
                "--group",
                group,
                "--conf",
                conf,
                "--k",
                str(k),
                "--n",
                str(n_agents),
            )
            for k in range(n_agents)
        ]
        for p in self.procs:
            ready(p)
        self.lock = threading.Lock()
        self.done: set[int] = set()
        self.all_done = threading.Event()
        self.r_now = 0
        self.sub = session.declare_subscriber(f"bench/{group}/done/*", self._on_done)
        self.go = session.declare_publisher(f"bench/{group}/go", express=True)

    def _on_done(self, sample) -> None:  # type: ignore[no-untyped-def]
        k = int(str(sample.key_expr).rsplit("/", 1)[1])
        if int(sample.payload.to_bytes()) != self.r_now:
            return
        with self.lock:
            self.done.add(k)
            if len(self.done) == self.n_agents:
                self.all_done.set()

    def round(self, timeout_s: float = 5.0) -> float | None:
        """One round: ms from "go" until every agent has heard both its neighbours
        (None: not all of them within ``timeout_s``)."""
        with self.lock:
            self.done.clear()
            self.all_done.clear()
            self.r_now += 1
        t0 = time.perf_counter_ns()
        self.go.put(str(self.r_now).encode())
        if not self.all_done.wait(timeout_s):
            if timeout_s < 5.0:
                return None
            raise RuntimeError(
                f"round {self.r_now}: only {len(self.done)} of {self.n_agents} agents finished"
            )
        return (time.perf_counter_ns() - t0) / 1e6

    def close(self) -> None:
        self.go.put(b"0")
        for p in self.procs:
            p.wait(timeout=20)
        self.sub.undeclare()


def cpu_ms(pids: list[int]) -> float | None:
    """The CPU time the processes have used so far, user and system, in ms; None where
    it cannot be read (no ``/proc``, a process gone)."""
    try:
        return 1e3 * sum(cpu_s(pid) for pid in pids)
    except (OSError, ValueError, IndexError):
        return None


def rounds_interleaved(
    confs: Callable[[], tuple[str, str]], n_agents: int, rounds: int
) -> tuple[dict[str, list[float]], dict[str, float | None]]:
    """Rounds of each group of agents, taken in turn; each group on a Zenoh network
    of its own (its agents and one coordinator session). The rounds' ms, and the CPU
    time each group's agents spent a round (ms, mean over the rounds: the round's work,
    which 15 processes on two cores can do no faster than two cores' worth at a time)."""
    sessions = []
    groups = {}
    for name in ROUND_GROUPS:
        listen, peer = confs()
        sessions.append(open_session(listen))
        groups[name] = RoundGroup(sessions[-1], peer, n_agents, name)
    time.sleep(3.0)  # the processes discover each other
    out: dict[str, list[float]] = {name: [] for name in groups}
    cpu: dict[str, list[float]] = {name: [] for name in groups}  # each round's CPU ms
    warm = 20  # beacons announce every agent, the buses subscribe to their neighbours
    for r in range(rounds + warm):
        for name, g in groups.items():
            if r < warm:
                g.round(timeout_s=0.2)  # a round may miss a message while buses subscribe
            else:
                pids = [p.pid for p in g.procs]
                c0 = cpu_ms(pids)
                t = g.round()
                assert t is not None
                out[name].append(t)
                c1 = cpu_ms(pids)
                if c0 is not None and c1 is not None:
                    cpu[name].append(c1 - c0)
            time.sleep(0.01)
    for g in groups.values():
        g.close()
    for s in sessions:
        s.close()
    # A group's mean only when every one of its rounds was measured.
    return out, {g: sum(c) / rounds if len(c) == rounds else None for g, c in cpu.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="ping-pongs per transport")
    ap.add_argument("--rounds", type=int, default=100, help="negotiation rounds (15 agents)")
    ap.add_argument(
        "--blocks", type=int, default=20, help="ping-pong blocks per transport, taken in turn"
    )
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--conf", help=argparse.SUPPRESS)
    ap.add_argument("--k", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--group", choices=ROUND_GROUPS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "udp":
        return udp_echo(args.port)
    if args.role in ("zenoh", "zenoh_keys"):
        return zenoh_echo(args.conf, bus_keys=args.role == "zenoh_keys")
    if args.role == "bus":
        return bus_echo(args.conf)
    if args.role == "round":
        return round_agent(args.conf, args.k, args.n, args.group)

    tmp = Path(tempfile.mkdtemp(prefix="coopnav-latency-"))

    def confs() -> tuple[str, str]:
        port = free_port()
        a, b = tmp / f"a{port}.json5", tmp / f"b{port}.json5"
        a.write_text(loopback_config_text(port, []))
        b.write_text(loopback_config_text(0, [port]))
        return str(a), str(b)

    warm = max(50, args.n // 10)
    pingers = {
        "udp": UdpPing(),
        "zenoh": ZenohPing(confs()),
        "zenoh_keys": ZenohPing(confs(), bus_keys=True),
        "bus": BusPing(confs()),
    }
    try:
        rtt = interleaved(pingers, args.n, warm, args.blocks)
    finally:
        for p in pingers.values():
            p.close()
    udp, zen, zkeys, bus = (stats_us(rtt[name]) for name in pingers)
    by_group, cpu = rounds_interleaved(confs, 15, args.rounds)
    stages = stage_costs()
    med = {g: float(np.median(v)) for g, v in by_group.items()}
    p99 = {g: float(np.percentile(v, 99)) for g, v in by_group.items()}
    print(f"payload: {len(PAYLOAD)} bytes (+16-byte tag on the bus); one-way latency, µs")
    print(f"{'':10}{'p50':>10}{'p99':>10}{'p50 / zenoh':>14}")
    for name, (p50, p99_us) in (("udp", udp), ("zenoh", zen), ("zenoh_keys", zkeys), ("bus", bus)):
        print(f"{name:10}{p50:10.1f}{p99_us:10.1f}{p50 / zen[0]:14.2f}")
    print(f"bus / zenoh_keys (bare Zenoh declared as the bus declares): {bus[0] / zkeys[0]:.2f}")
    print(
        f"the bus adds {bus[0] - zen[0]:.1f} µs one way; the Python of one message (µs, median),"
        " back to back and right after an idle gap:"
    )
    print(f"{'':10}" + "".join(f"{k:>9}" for k in (*STAGES, "total")))
    for mode in ("hot", "idle"):
        print(f"{mode:10}" + "".join(f"{stages[mode][k]:9.1f}" for k in (*STAGES, "total")))
    print(f"negotiation round, 15 agent processes ({len(by_group['bus'])} rounds each), ms")
    # Each bus group against bare Zenoh carrying the same traffic.
    base = {
        "zenoh": "zenoh",
        "bus_all": "zenoh",
        "zenoh_scoped": "zenoh_scoped",
        "bus": "zenoh_scoped",
    }
    print(
        f"{'':14}{'median':>10}{'p99':>10}{'/ same traffic in zenoh':>26}"
        f"{'agents CPU a round':>20}{'/ zenoh':>9}"
    )
    for g in ROUND_GROUPS:
        c, cb = cpu[g], cpu[base[g]]
        print(
            f"{g:14}{med[g]:10.2f}{p99[g]:10.2f}{med[g] / med[base[g]]:26.2f}"
            + ("" if c is None or not cb else f"{c:20.1f}{c / cb:9.2f}")
        )
    # The bus cannot beat bare Zenoh carrying its traffic: that bounds p99 and the round.
    verdicts = report(
        "targets:",
        [
            Target("bus_overhead_p50", "<=", 1.3, bus[0] / zen[0]),
            Target("bus_p99_us", "<", 1000.0, bus[1], zen[1], "zenoh_p99_us"),
            Target(
                "round_15_ms", "<", 5.0, med["bus"], med["zenoh_scoped"], "round_15_zenoh_scoped_ms"
            ),
            # The bus's round against bare Zenoh carrying the bus's own traffic.
            Target("round_15_scoped_overhead", "<=", 1.1, med["bus"] / med["zenoh_scoped"]),
        ],
    )
    print(
        json.dumps(
            {
                "udp_p50_us": round(udp[0], 1),
                "udp_p99_us": round(udp[1], 1),
                "zenoh_p50_us": round(zen[0], 1),
                "zenoh_p99_us": round(zen[1], 1),
                "bus_p50_us": round(bus[0], 1),
                "bus_p99_us": round(bus[1], 1),
                "bus_overhead_p50": round(bus[0] / zen[0], 3),
                "zenoh_keys_p50_us": round(zkeys[0], 1),
                "zenoh_keys_p99_us": round(zkeys[1], 1),
                "bus_overhead_keys_p50": round(bus[0] / zkeys[0], 3),
                "round_15_ms": round(med["bus"], 3),
                "round_15_p99_ms": round(p99["bus"], 3),
                "round_15_all_ms": round(med["bus_all"], 3),
                "round_15_zenoh_ms": round(med["zenoh"], 3),
                "round_15_overhead": round(med["bus"] / med["zenoh"], 3),
                "round_15_zenoh_scoped_ms": round(med["zenoh_scoped"], 3),
                "round_15_scoped_overhead": round(med["bus"] / med["zenoh_scoped"], 3),
                "round_15_cpu_ms": {g: None if c is None else round(c, 2) for g, c in cpu.items()},
                "stages_hot_us": {k: round(v, 2) for k, v in stages["hot"].items()},
                "stages_idle_us": {k: round(v, 2) for k, v in stages["idle"].items()},
                "targets": verdicts,
            }
        )
    )


if __name__ == "__main__":
    main()
