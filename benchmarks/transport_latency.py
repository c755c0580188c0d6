"""One-way latency between two processes on loopback, and one negotiation round of 15 agents.

In one run, with the same payload (an encoded negotiation message):

- udp: a plain UDP socket ping-pong (the floor);
- zenoh: a bare zenoh-python publisher/subscriber ping-pong, no coopnav code;
- bus: coopnav's ``ZenohBus`` end to end (encode, sign with a team key,
  publish, receive, verify, validate, decode) — the pong is published by the
  other process's bus from its receive callback;
- round_15: 15 agent processes (``ZenohBus`` each, a row with ring
  neighbours k-1 and k+1): from a coordinator's "go" until every agent has
  published its message and heard both its neighbours' messages of that
  round and said so — the time for one full negotiation round.

One-way latency is half the round trip. Zenoh processes use explicit
loopback endpoints with multicast scouting off.

Last line: JSON with udp_p50_us, udp_p99_us, zenoh_p50_us, zenoh_p99_us,
bus_p50_us, bus_p99_us, bus_overhead_p50 (bus / zenoh), round_15_ms
(median over rounds) and round_15_p99_ms.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from coopnav.core import NeighbourState
from coopnav.transport.auth import TeamKey
from coopnav.transport.bus import BusConfig
from coopnav.transport.messages import Envelope
from coopnav.transport.zenoh_session import loopback_config_text, open_session

KEY = TeamKey(b"benchmark team key, 32 bytes ok!")
TEAM = "bench"


def envelope(rid: int, seq: int, x_m: float = 0.0) -> Envelope:
    return Envelope(TEAM, 1, seq, 0.05 * seq, NeighbourState(rid, 0.4, 1.2), (x_m, 0.0))


PAYLOAD = envelope(0, 1).to_wire().encode()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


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


def udp_ping(n: int, warm: int) -> list[int]:
    port = free_port()
    p = spawn("--role", "udp", "--port", str(port))
    ready(p)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    out = []
    for i in range(n + warm):
        t0 = time.perf_counter_ns()
        s.sendto(PAYLOAD, ("127.0.0.1", port))
        s.recvfrom(4096)
        if i >= warm:
            out.append(time.perf_counter_ns() - t0)
    s.sendto(b"quit", ("127.0.0.1", port))
    p.wait(timeout=10)
    return out


# -- bare zenoh ------------------------------------------------------------------
def zenoh_echo(conf: str) -> None:
    s = open_session(conf)
    pub = s.declare_publisher("bench/pong", express=True)
    done = threading.Event()

    def on_ping(sample) -> None:  # type: ignore[no-untyped-def]
        data = sample.payload.to_bytes()
        if data == b"quit":
            done.set()
        else:
            pub.put(data)

    sub = s.declare_subscriber("bench/ping", on_ping)
    print("ready", flush=True)
    done.wait()
    sub.undeclare()
    s.close()


def zenoh_ping(confs: tuple[str, str], n: int, warm: int) -> list[int]:
    s = open_session(confs[0])
    p = spawn("--role", "zenoh", "--conf", confs[1])
    ready(p)
    got = threading.Event()
    sub = s.declare_subscriber("bench/pong", lambda _s: got.set())
    pub = s.declare_publisher("bench/ping", express=True)
    time.sleep(0.5)  # routes settle
    out = []
    for i in range(n + warm):
        got.clear()
        t0 = time.perf_counter_ns()
        pub.put(PAYLOAD)
        if not got.wait(2.0):
            raise RuntimeError("zenoh pong lost")
        if i >= warm:
            out.append(time.perf_counter_ns() - t0)
    pub.put(b"quit")
    p.wait(timeout=10)
    sub.undeclare()
    s.close()
    return out


# -- coopnav bus -------------------------------------------------------------------
def bus_echo(conf: str) -> None:
    from coopnav.transport.zenoh_bus import ZenohBus

    s = open_session(conf)
    done = threading.Event()
    bus: ZenohBus

    def on_msg(env: Envelope) -> None:
        if env.seq == 0:
            done.set()
            return
        bus.publish(envelope(1, env.seq))

    bus = ZenohBus(s, TEAM, 1, 1, BusConfig(), KEY, listener=on_msg)
    print("ready", flush=True)
    while not done.wait(0.5):
        bus.poll()
    bus.close()
    s.close()


def bus_ping(confs: tuple[str, str], n: int, warm: int) -> list[int]:
    from coopnav.transport.zenoh_bus import ZenohBus

    s = open_session(confs[0])
    p = spawn("--role", "bus", "--conf", confs[1])
    ready(p)
    got = threading.Event()
    bus = ZenohBus(s, TEAM, 0, 1, BusConfig(), KEY, listener=lambda _e: got.set())
    time.sleep(0.5)
    out = []
    for i in range(n + warm):
        got.clear()
        t0 = time.perf_counter_ns()
        bus.publish(envelope(0, i + 1))
        if not got.wait(2.0):
            raise RuntimeError("bus pong lost")
        if i >= warm:
            out.append(time.perf_counter_ns() - t0)
        if i % 100 == 0:
            bus.poll()
    # seq 0 is never a real message here: it tells the echo to stop.
    bus.publish(Envelope(TEAM, 2, 0, 0.0, NeighbourState(0, 0.0, None), (0.0, 0.0)))
    p.wait(timeout=10)
    bus.close()
    s.close()
    return out


# -- one negotiation round of 15 agents ---------------------------------------------
def round_agent(conf: str, k: int, n_agents: int) -> None:
    from coopnav.transport.zenoh_bus import ZenohBus

    s = open_session(conf)
    want = {j for j in (k - 1, k + 1) if 0 <= j < n_agents}
    heard: dict[int, int] = {}
    lock = threading.Lock()
    current = [0]
    done_pub = s.declare_publisher(f"bench/done/{k}", express=True)
    stop = threading.Event()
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

    def on_go(sample) -> None:  # type: ignore[no-untyped-def]
        r = int(sample.payload.to_bytes())
        if r == 0:
            stop.set()
            return
        with lock:
            current[0] = r
        bus.publish(envelope(k, r, x_m=float(k)))
        with lock:
            check()

    bus = ZenohBus(s, TEAM, k, 1, BusConfig(), KEY, listener=on_msg)
    go = s.declare_subscriber("bench/go", on_go)
    print("ready", flush=True)
    while not stop.wait(0.5):
        bus.poll()
    go.undeclare()
    bus.close()
    s.close()


def round_coordinator(confs: tuple[str, str], n_agents: int, rounds: int) -> list[float]:
    s = open_session(confs[0])
    procs = [
        spawn("--role", "round", "--conf", confs[1], "--k", str(k), "--n", str(n_agents))
        for k in range(n_agents)
    ]
    for p in procs:
        ready(p)
    lock = threading.Lock()
    done: set[int] = set()
    all_done = threading.Event()
    r_now = [0]

    def on_done(sample) -> None:  # type: ignore[no-untyped-def]
        k = int(str(sample.key_expr).rsplit("/", 1)[1])
        if int(sample.payload.to_bytes()) != r_now[0]:
            return
        with lock:
            done.add(k)
            if len(done) == n_agents:
                all_done.set()

    sub = s.declare_subscriber("bench/done/*", on_done)
    go = s.declare_publisher("bench/go", express=True)
    time.sleep(2.0)  # 15 processes discover each other
    out = []
    for r in range(1, rounds + 1):
        with lock:
            done.clear()
            all_done.clear()
            r_now[0] = r
        t0 = time.perf_counter_ns()
        go.put(str(r).encode())
        if not all_done.wait(5.0):
            raise RuntimeError(f"round {r}: only {len(done)} of {n_agents} agents finished")
        if r > 5:
            out.append((time.perf_counter_ns() - t0) / 1e6)
        time.sleep(0.01)
    go.put(b"0")
    for p in procs:
        p.wait(timeout=20)
    sub.undeclare()
    s.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="ping-pongs per transport")
    ap.add_argument("--rounds", type=int, default=105, help="negotiation rounds (15 agents)")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--conf", help=argparse.SUPPRESS)
    ap.add_argument("--k", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "udp":
        return udp_echo(args.port)
    if args.role == "zenoh":
        return zenoh_echo(args.conf)
    if args.role == "bus":
        return bus_echo(args.conf)
    if args.role == "round":
        return round_agent(args.conf, args.k, args.n)

    tmp = Path(tempfile.mkdtemp(prefix="coopnav-latency-"))

    def confs() -> tuple[str, str]:
        port = free_port()
        a, b = tmp / f"a{port}.json5", tmp / f"b{port}.json5"
        a.write_text(loopback_config_text(port, []))
        b.write_text(loopback_config_text(0, [port]))
        return str(a), str(b)

    warm = max(50, args.n // 10)
    udp = stats_us(udp_ping(args.n, warm))
    zen = stats_us(zenoh_ping(confs(), args.n, warm))
    bus = stats_us(bus_ping(confs(), args.n, warm))
    rounds = round_coordinator(confs(), 15, args.rounds)
    print(f"payload: {len(PAYLOAD)} bytes (+16-byte tag on the bus); one-way latency, µs")
    print(f"{'':10}{'p50':>10}{'p99':>10}{'p50 / zenoh':>14}")
    for name, (p50, p99) in (("udp", udp), ("zenoh", zen), ("bus", bus)):
        print(f"{name:10}{p50:10.1f}{p99:10.1f}{p50 / zen[0]:14.2f}")
    r50, r99 = float(np.median(rounds)), float(np.percentile(rounds, 99))
    print(
        f"negotiation round, 15 agent processes: median {r50:.2f} ms, p99 {r99:.2f} ms "
        f"({len(rounds)} rounds)"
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
                "round_15_ms": round(r50, 3),
                "round_15_p99_ms": round(r99, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
