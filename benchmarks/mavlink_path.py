"""The robot link's sensor-to-command path against bare pymavlink, in one run.

- pymavlink: a bare ping-pong between two processes on loopback UDP, no
  coopnav code: one process sends an ATTITUDE, the other decodes it and
  answers with a MANUAL_CONTROL, the first decodes that (the floor);
- path: coopnav's sensor-to-command path at the default control rate: a
  ``firmware-bridge --hal fake`` process sends a sensor frame (range sweep,
  light, position, then the ATTITUDE that closes it), a ``coopnav-agent --hal
  mavlink`` process decodes it, ticks its controller (with its Zenoh bus) and
  commands, and the bridge applies the command to its HAL. Measured from the
  bridge's own tlog: the ATTITUDE's send stamp to the answering command's
  APPLIED stamp, both on the bridge's clock.
- the agent process's CPU share of one core and its resident memory, from
  /proc, over the same window.

The two are measured in alternating blocks so that a machine whose speed
drifts weighs on both alike.

Last line: JSON with pymavlink_p50_us, pymavlink_p99_us, path_p50_us,
path_p99_us, path_overhead_p50 (path / pymavlink), agent_cpu_pct,
agent_rss_mb, and the targets' verdicts.

    python benchmarks/mavlink_path.py [--seconds S] [--blocks N]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from targets import Target, report

from coopnav.hal.mavlink import contract as c
from coopnav.transport.zenoh_session import loopback_config_text

M = c.M
BIN = Path(sys.executable).parent
TICK_S = os.sysconf("SC_CLK_TCK")


def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- the floor: bare pymavlink ---------------------------------------------------
def echo(port: int) -> None:
    """The ping-pong's other end: answer every ATTITUDE with a MANUAL_CONTROL."""
    conn = c.open_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=191)
    conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    while True:
        msg = conn.recv_msg()
        if msg is None:
            select.select([conn.fd], [], [], 1.0)
            continue
        if msg.get_type() == "ATTITUDE":
            conn.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        elif msg.get_type() == "HEARTBEAT":
            return  # the end of the benchmark


def pymavlink_block(conn, n: int) -> list[float]:
    out = []
    for k in range(n):
        t0 = time.perf_counter()
        conn.mav.attitude_send(k, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        while True:
            msg = conn.recv_msg()
            if msg is None:
                select.select([conn.fd], [], [], 1.0)
                continue
            if msg.get_type() == "MANUAL_CONTROL":
                break
        out.append((time.perf_counter() - t0) * 1e6)
        time.sleep(0.002)
    return out


# -- coopnav's path ---------------------------------------------------------------
def path_latencies(tlog: Path, since_wall_s: float) -> list[float]:
    """From the bridge's record: each ATTITUDE sent to the next command it applied."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    sent_att, applied = [], []
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        t = msg._timestamp
        if t < since_wall_s or msg.get_type() == "BAD_DATA":
            continue
        if msg.get_type() == "ATTITUDE" and msg.get_srcSystem() == 1:
            sent_att.append(t)
        elif (
            msg.get_type() == "DEBUG_VECT"
            and c.debug_name(msg) == c.APPLIED_NAME
            and int(msg.z) == c.APPLIED_COMMAND
        ):
            applied.append(t)
    log.close()
    out = []
    j = 0
    for i, t in enumerate(sent_att):
        nxt = sent_att[i + 1] if i + 1 < len(sent_att) else float("inf")
        while j < len(applied) and applied[j] <= t:
            j += 1
        if j < len(applied) and applied[j] < nxt:
            out.append((applied[j] - t) * 1e6)
    return out


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK_S


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0, help="path measurement per block")
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--pings", type=int, default=400, help="pymavlink pings per block")
    ap.add_argument("--echo", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo is not None:
        echo(args.echo)
        return

    tmp = Path(tempfile.mkdtemp(prefix="coopnav-mavlink-bench-"))
    zconf = tmp / "zenoh.json5"
    zconf.write_text(loopback_config_text(0, []))
    port_b = free_udp_port()
    tlog = tmp / "bridge.tlog"
    bridge = subprocess.Popen(
        [
            str(BIN / "firmware-bridge"),
            "--hal",
            "fake",
            "--team",
            "b",
            "--robot",
            "0",
            "--device",
            f"udpin:127.0.0.1:{port_b}",
            "--tlog",
            str(tlog),
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp / "bridge.err", "w"),  # noqa: SIM115
    )
    time.sleep(1.0)
    agent = subprocess.Popen(
        [
            str(BIN / "coopnav-agent"),
            "--hal",
            "mavlink",
            "--device",
            f"udpout:127.0.0.1:{port_b}",
            "--team",
            "b",
            "--robot",
            "0",
            "--zenoh-config",
            str(zconf),
        ],
        stdout=subprocess.DEVNULL,
        stderr=open(tmp / "agent.err", "w"),  # noqa: SIM115
    )
    port_e = free_udp_port()
    floor_conn = c.open_connection(f"udpin:127.0.0.1:{port_e}", source_system=1, source_component=1)
    echo_p = subprocess.Popen([sys.executable, __file__, "--echo", str(port_e)])
    while floor_conn.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is None:
        pass
    floor: list[float] = []
    path: list[float] = []
    cpu = 0.0
    window = 0.0
    rss = []
    try:
        time.sleep(3.0)  # the agent connects, arms and settles
        if agent.poll() is not None:
            raise SystemExit(f"the agent exited: {(tmp / 'agent.err').read_text()[-2000:]}")
        for _ in range(args.blocks):
            floor += pymavlink_block(floor_conn, args.pings)
            wall0, c0, t0 = time.time(), cpu_s(agent.pid), time.monotonic()
            time.sleep(args.seconds)
            cpu += cpu_s(agent.pid) - c0
            window += time.monotonic() - t0
            rss.append(rss_mb(agent.pid))
            time.sleep(0.6)  # the bridge's tlog is flushed every 0.5 s
            path += path_latencies(tlog, wall0)
    finally:
        floor_conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        for p in (agent, bridge):
            p.terminate()
        for p in (agent, bridge, echo_p):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        floor_conn.close()
    if not path:
        raise SystemExit(f"no command answered a frame; see {tmp}")
    f50, f99 = np.percentile(floor, [50, 99])
    p50, p99 = np.percentile(path, [50, 99])
    cpu_pct = 100.0 * cpu / window
    print(f"{'':24s} {'p50 µs':>10s} {'p99 µs':>10s} {'samples':>8s}")
    print(f"{'pymavlink ping-pong':24s} {f50:10.0f} {f99:10.0f} {len(floor):8d}")
    print(f"{'coopnav path':24s} {p50:10.0f} {p99:10.0f} {len(path):8d}")
    print(f"path / pymavlink (p50): {p50 / f50:.2f}")
    print(f"agent at the default control rate: {cpu_pct:.1f}% of one core, {max(rss):.0f} MB")
    verdicts = report(
        "targets:",
        [
            Target("path_overhead_p50", "<=", 2.0, p50 / f50),
            Target("agent_cpu_pct", "<=", 10.0, cpu_pct),
        ],
    )
    print(
        json.dumps(
            {
                "pymavlink_p50_us": round(f50, 1),
                "pymavlink_p99_us": round(f99, 1),
                "path_p50_us": round(p50, 1),
                "path_p99_us": round(p99, 1),
                "path_overhead_p50": round(p50 / f50, 3),
                "agent_cpu_pct": round(cpu_pct, 2),
                "agent_rss_mb": round(max(rss), 1),
                "path_samples": len(path),
                "verdicts": verdicts,
            }
        )
    )


if __name__ == "__main__":
    main()
