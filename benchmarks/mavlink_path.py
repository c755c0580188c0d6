"""The robot link's sensor-to-command path against bare pymavlink, in one run.

- pymavlink: a bare ping-pong between two processes on loopback UDP, no
  coopnav code (the floor): one process sends the frames the bridge sends, at
  the same rate and in the same mix (every frame an ATTITUDE; every other one
  the range sweep and the light before it, every fourth the position, once a
  second the heartbeat and the status messages), as one datagram each; the
  other decodes them with pymavlink and answers each ATTITUDE with a
  MANUAL_CONTROL; the first decodes that. Its frames of a lone ATTITUDE are
  the plainest ping-pong (``pymavlink_attitude_*``);
- path: coopnav's sensor-to-command path at the default control rate: a
  ``firmware-bridge --hal fake`` process sends a sensor frame (range sweep,
  light, position, then the ATTITUDE that closes it), a ``coopnav-agent --hal
  mavlink`` process decodes it, ticks its controller (with its Zenoh bus) and
  commands, and the bridge applies the command to its HAL. Measured from the
  bridge's own tlog: the ATTITUDE's send stamp to the answering command's
  APPLIED stamp, both on the bridge's clock.
- ardupilot: the same through the agent's ArduPilot path, against
  ``firmware-bridge --profile ardupilot`` (stock Rover with the coopnav
  script: eight-sector proximity at 5 Hz, the light as NAMED_VALUE_FLOAT, the
  command applied as RC overrides), measured from that bridge's tlog alike.
- the agent process's CPU share of one core and its resident memory, from
  /proc, over the same window (the contract path's agent, and the ArduPilot
  path's).

The three are measured in alternating blocks so that a machine whose speed
drifts weighs on all alike.

Last line: JSON with pymavlink_p50_us, pymavlink_p99_us, path_p50_us,
path_p99_us, path_overhead_p50 (path / pymavlink, over the same frames),
the same three for the frames of a lone ATTITUDE (``*_attitude_*``),
agent_cpu_pct, agent_rss_mb, ardupilot_p50_us, ardupilot_p99_us,
ardupilot_overhead_p50, ardupilot_agent_cpu_pct, and the targets' verdicts.

    python benchmarks/mavlink_path.py [--seconds S] [--blocks N]
"""

from __future__ import annotations

import argparse
import json
import select
import shutil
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
from sim_harness.serve.processes import cpu_s, free_udp_port, rss_mb

M = c.M
BIN = Path(sys.executable).parent


def echo(port: int) -> None:
    """The ping-pong's other end: decode everything, answer each ATTITUDE."""
    conn = c.open_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=191)
    conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 4)
    while True:
        got = c.read_packets(conn)
        if not got:
            select.select([conn.fd], [], [], 1.0)
            continue
        for msg in got:
            if msg.get_type() == "ATTITUDE":
                conn.mav.manual_control_send(1, 0, 0, 500, 0, 0)
            elif msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 2:
                return  # the end of the benchmark


def frame_messages(k: int) -> list:
    """Frame ``k`` of the bridge's default streams at 20 Hz (docs/mavlink.md)."""
    from coopnav.core.types import LightReading, RangeScan

    angles = np.radians(np.linspace(-135.0, 135.0, 24))
    ranges = np.full(24, np.inf)
    ranges[5:8] = 0.9
    out = []
    if k % 20 == 0:
        out += [
            M.MAVLink_heartbeat_message(M.MAV_TYPE_GROUND_ROVER, 0, 209, 0, 4, 3),
            M.MAVLink_named_value_float_message(k, c.LINK_NAME.encode(), 0.5),
            M.MAVLink_debug_vect_message(c.APPLIED_NAME.encode(), k, 0.1, 5.0, 0.0),
        ]
    if k % 2 == 0:
        layout = c.ScanLayout.of(angles)
        out.append(c.obstacle_distance(layout, RangeScan(angles, ranges), 1.5, k))
        out.append(c.light_vector(LightReading(0.3, 1.0), k))
    if k % 4 == 0:
        out.append(M.MAVLink_local_position_ned_message(k, 1.0, 2.0, 0, 0, 0, 0))
    out.append(M.MAVLink_attitude_message(k, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))
    return out


def pymavlink_block(conn, seconds: float, period_s: float) -> list[tuple[int, float]]:
    """(packets in the frame, µs from its write to the answer decoded), at the control
    rate, so that both ends sleep between frames as the bridge and the agent do."""
    out = []
    k = 0
    next_t = time.monotonic()
    end = next_t + seconds
    while time.monotonic() < end:
        next_t += period_s
        time.sleep(max(0.0, next_t - time.monotonic()))
        msgs = frame_messages(k)
        data = c.pack_batch(conn, msgs)
        t0 = time.perf_counter()
        conn.write(data)
        answered = False
        while not answered:
            got = c.read_packets(conn)
            if not got:
                select.select([conn.fd], [], [], 1.0)
                continue
            answered = any(m.get_type() == "MANUAL_CONTROL" for m in got)
        out.append((len(msgs), (time.perf_counter() - t0) * 1e6))
        k += 1
    return out


# -- coopnav's path ---------------------------------------------------------------
def path_latencies(tlog: Path, since_wall_s: float) -> list[tuple[int, float]]:
    """From the bridge's record: (packets in the frame, µs from the frame's write to the
    command it applied next)."""
    from collections import Counter

    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    sizes: Counter[float] = Counter()
    sent_att, applied = [], []
    while True:
        msg = log.recv_msg()
        if msg is None:
            break
        t = msg._timestamp
        if t < since_wall_s or msg.get_type() == "BAD_DATA":
            continue
        is_applied = msg.get_type() == "DEBUG_VECT" and c.debug_name(msg) == c.APPLIED_NAME
        if is_applied and msg.get_srcSystem() == 1 and int(msg.z) == c.APPLIED_COMMAND:
            applied.append(t)
        elif msg.get_srcSystem() == 1 and not is_applied:
            sizes[t] += 1  # a frame's packets share its write's stamp
            if msg.get_type() == "ATTITUDE":
                sent_att.append(t)
    log.close()
    out = []
    j = 0
    for i, t in enumerate(sent_att):
        nxt = sent_att[i + 1] if i + 1 < len(sent_att) else float("inf")
        while j < len(applied) and applied[j] <= t:
            j += 1
        if j < len(applied) and applied[j] < nxt:
            out.append((sizes[t], (applied[j] - t) * 1e6))
    return out


PATHS = (("contract", []), ("ardupilot", ["--profile", "ardupilot"]))


class Stack:
    """A bridge and its agent, measured block by block from the bridge's tlog."""

    def __init__(self, name: str, tmp: Path, zconf: Path, profile: list[str]) -> None:
        self.name, self.tmp = name, tmp
        port = free_udp_port()
        self.tlog = tmp / f"bridge-{name}.tlog"
        self.bridge = subprocess.Popen(
            [
                str(BIN / "firmware-bridge"),
                "--hal",
                "fake",
                "--team",
                f"b{name}",
                "--robot",
                "0",
                "--device",
                f"udpin:127.0.0.1:{port}",
                "--tlog",
                str(self.tlog),
                *profile,
            ],
            stdout=subprocess.DEVNULL,
            stderr=open(tmp / f"bridge-{name}.err", "w"),  # noqa: SIM115
        )
        time.sleep(1.0)
        self.agent = subprocess.Popen(
            [
                str(BIN / "coopnav-agent"),
                "--hal",
                "mavlink",
                "--device",
                f"udpout:127.0.0.1:{port}",
                "--team",
                f"b{name}",
                "--robot",
                "0",
                "--zenoh-config",
                str(zconf),
            ],
            stdout=subprocess.DEVNULL,
            stderr=open(tmp / f"agent-{name}.err", "w"),  # noqa: SIM115
        )
        self.path: list[tuple[int, float]] = []
        self.cpu = self.window = 0.0
        self.rss: list[float] = []

    def check(self) -> None:
        if self.agent.poll() is not None:
            err = (self.tmp / f"agent-{self.name}.err").read_text()[-2000:]
            raise SystemExit(f"the {self.name} agent exited: {err}")

    def block(self, seconds: float) -> None:
        wall0, c0, t0 = time.time(), cpu_s(self.agent.pid), time.monotonic()
        time.sleep(seconds)
        self.cpu += cpu_s(self.agent.pid) - c0
        self.window += time.monotonic() - t0
        self.rss.append(rss_mb(self.agent.pid))
        time.sleep(0.6)  # the bridge's tlog is flushed every 0.5 s
        self.path += path_latencies(self.tlog, wall0)

    def cpu_pct(self) -> float:
        return 100.0 * self.cpu / self.window

    def stop(self) -> None:
        for p in (self.agent, self.bridge):
            p.terminate()
        for p in (self.agent, self.bridge):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=8.0, help="path measurement per block")
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--echo", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo is not None:
        echo(args.echo)
        return

    tmp = Path(tempfile.mkdtemp(prefix="coopnav-mavlink-bench-"))
    zconf = tmp / "zenoh.json5"
    zconf.write_text(loopback_config_text(0, []))
    port_e = free_udp_port()
    floor_conn = c.open_connection(f"udpin:127.0.0.1:{port_e}", source_system=1, source_component=1)
    echo_p = subprocess.Popen([sys.executable, __file__, "--echo", str(port_e)])
    while not c.read_packets(floor_conn):
        select.select([floor_conn.fd], [], [], 5.0)
    # One stack at a time (two would take each other's CPU), each in blocks alternating
    # with the floor's, which is measured anew beside each.
    stacks: dict[str, Stack] = {}
    floors: dict[str, list[tuple[int, float]]] = {}
    try:
        for name, profile in PATHS:
            stack = stacks[name] = Stack(name, tmp, zconf, profile)
            floors[name] = []
            try:
                time.sleep(5.0)  # the agent connects, arms and settles
                stack.check()
                for _ in range(args.blocks):
                    floors[name] += pymavlink_block(floor_conn, args.seconds, 1.0 / 20.0)
                    stack.block(args.seconds)
            finally:
                stack.stop()
    finally:
        floor_conn.mav.srcSystem = 2  # "the end", to the echo
        floor_conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        try:
            echo_p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo_p.kill()
        floor_conn.close()
    floor = floors["contract"]
    path = stacks["contract"].path
    ap_path = stacks["ardupilot"].path
    if not path or not ap_path:
        raise SystemExit(f"no command answered a frame; see {tmp}")
    shutil.rmtree(tmp, ignore_errors=True)

    def pct(rows: list[tuple[int, float]], lone: bool) -> tuple[float, float, int]:
        v = [us for n, us in rows if not lone or n == 1]
        p50, p99 = np.percentile(v, [50, 99])
        return float(p50), float(p99), len(v)

    f50, f99, fn = pct(floor, False)
    p50, p99, pn = pct(path, False)
    a50, a99, an = pct(floor, True)
    q50, q99, qn = pct(path, True)
    r50, r99, rn = pct(ap_path, False)
    g50, _g99, _gn = pct(floors["ardupilot"], False)
    cpu_pct = stacks["contract"].cpu_pct()
    ap_cpu = stacks["ardupilot"].cpu_pct()
    rss = stacks["contract"].rss
    print(f"{'':34s} {'p50 µs':>8s} {'p99 µs':>8s} {'frames':>7s}")
    print(f"{'pymavlink ping-pong, same frames':34s} {f50:8.0f} {f99:8.0f} {fn:7d}")
    print(f"{'coopnav path':34s} {p50:8.0f} {p99:8.0f} {pn:7d}")
    print(f"{'pymavlink, a lone ATTITUDE':34s} {a50:8.0f} {a99:8.0f} {an:7d}")
    print(f"{'coopnav path, a lone ATTITUDE':34s} {q50:8.0f} {q99:8.0f} {qn:7d}")
    print(f"{'coopnav ArduPilot path':34s} {r50:8.0f} {r99:8.0f} {rn:7d}")
    print(f"path / pymavlink (p50): {p50 / f50:.2f} (lone ATTITUDE: {q50 / a50:.2f})")
    print(f"ArduPilot path / pymavlink beside it (p50 {g50:.0f} µs): {r50 / g50:.2f}")
    print(f"agent at the default control rate: {cpu_pct:.1f}% of one core, {max(rss):.0f} MB")
    print(
        f"agent on the ArduPilot path: {ap_cpu:.1f}% of one core, "
        f"{max(stacks['ardupilot'].rss):.0f} MB"
    )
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
                "pymavlink_attitude_p50_us": round(a50, 1),
                "pymavlink_attitude_p99_us": round(a99, 1),
                "path_attitude_p50_us": round(q50, 1),
                "path_attitude_p99_us": round(q99, 1),
                "path_overhead_attitude_p50": round(q50 / a50, 3),
                "agent_cpu_pct": round(cpu_pct, 2),
                "agent_rss_mb": round(max(rss), 1),
                "ardupilot_p50_us": round(r50, 1),
                "ardupilot_p99_us": round(r99, 1),
                "ardupilot_pymavlink_p50_us": round(g50, 1),
                "ardupilot_overhead_p50": round(r50 / g50, 3),
                "ardupilot_agent_cpu_pct": round(ap_cpu, 2),
                "frames": {"pymavlink": fn, "path": pn, "ardupilot": rn},
                "verdicts": verdicts,
            }
        )
    )


if __name__ == "__main__":
    main()
