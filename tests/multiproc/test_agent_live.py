"""``coopnav-agent --live``: one robot's own view over a real Foxglove WebSocket server, in
its own process, watched by a real client."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

from sim_harness.view.watch import watch
from tests.sim.test_live import free_tcp_port

AGENT = Path(sys.executable).parent / "coopnav-agent"
FAKE = [str(AGENT), "--hal", "fake", "--team", "t", "--robot", "0", "--insecure"]


def test_an_agent_serves_its_scan_state_neighbours_and_command(tmp_path):
    port = free_tcp_port()
    p = subprocess.Popen(
        [*FAKE, "--live", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        seen = watch(f"ws://127.0.0.1:{port}", 3.0, connect_timeout_s=30.0)
    finally:
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    assert p.returncode == 0, err[-2000:]
    assert seen.schemas["/robot/scan"] == "foxglove.LaserScan"
    assert seen.schemas["/robot/tick"] == "coopnav.RobotTick"
    for topic in ("/robot/scan", "/robot/tick", "/robot/heard", "/robot/command"):
        assert seen.counts[topic] > 20, (topic, seen.counts)  # 60 Hz for 3 s
    scan = seen.last["/robot/scan"]
    assert scan.frame_id == "robot" and len(scan.ranges) > 1
    tick = seen.last["/robot/tick"]
    assert tick["state"] in {"forward", "backtrack"}
    assert {"theta_social_rad", "d_obs_m", "escape_side", "heading_error_rad"} <= set(tick)
    assert set(seen.last["/robot/command"]) == {"t_s", "steering_rad", "drive_force_n"}
    status = json.loads(out.strip().splitlines()[-1])
    assert status["live"] == f"ws://127.0.0.1:{port}"
    assert status["loop"]["ticks"] > 60


def test_a_bad_live_address_is_refused_before_the_robot_starts():
    p = subprocess.run(
        [*FAKE, "--live", "127.0.0.1:port"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2
    assert "--live '127.0.0.1:port': the port 'port' is not a number" in p.stderr
