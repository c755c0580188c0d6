"""The live view: a real Foxglove WebSocket server in the run's process, a real client
(``coopnav-sim watch``'s) subscribed while the team runs."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from coopnav.live import LiveError, parse_address, require_sdk
from sim_harness.serve.processes import free_tcp_port
from sim_harness.view.watch import watch
from tests.sim.sim_cli import sim_cli

TEAM = ["--arena-seed", "1", "--goal", "1", "--robots", "3", "--max-time-s", "40"]
WALL = {"wall_time_s", "wall_breakdown_s", "rtf"}


def test_a_client_receives_the_scene_while_the_team_runs_and_the_result_is_unchanged(tmp_path):
    port = free_tcp_port()
    live_run = ["run", *TEAM, "--json", "--out", str(tmp_path / "live"), "--live-wait", "60"]
    p = subprocess.Popen(
        [sys.executable, "-m", "sim_harness.cli", *live_run, "--live", f"127.0.0.1:{port}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        seen = watch(f"ws://127.0.0.1:{port}", None, connect_timeout_s=30.0)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, err[-2000:]  # 1: not at the goal by --max-time-s
    assert f"live view: ws://127.0.0.1:{port}" in err
    assert "no client within" not in err  # it waited for this client, then ran
    assert seen.closed_by_server  # the run's end stops the server
    assert seen.schemas["/scene/arena"] == "foxglove.SceneUpdate"
    assert seen.schemas["/tf"] == "foxglove.FrameTransforms"
    assert seen.schemas["/robots/2/scan"] == "foxglove.LaserScan"
    # A client that joined after the start still got the arena and the team.
    assert seen.counts["/scene/arena"] >= 1 and seen.counts["/scene/team"] >= 1
    for topic in ("/tf", "/scene/headings", "/robots/0/scan", "/team"):
        assert seen.counts[topic] > 50, (topic, seen.counts)
    # Subscribed from the first step, it got the whole run's data, each step once (the
    # server keeps a slow client's newest 1024 messages: here it kept up or lost some).
    assert 0 < seen.counts["/robots"] <= 40 * 60 + 1
    tf = seen.last["/tf"]
    assert len(tf.transforms) == 1 + 3 * 3  # the payload, each robot and its two wheels
    arena = seen.last["/scene/arena"]
    assert {e.id for e in arena.entities} == {"obstacles", "bounds", "goal", "light"}
    live = json.loads(out.strip().splitlines()[-1])

    q = sim_cli("run", *TEAM, "--json", "--out", str(tmp_path / "plain"))
    assert q.returncode == 1, q.stderr[-2000:]
    plain = json.loads(q.stdout.strip().splitlines()[-1])
    assert {k: v for k, v in live.items() if k not in WALL} == {
        k: v for k, v in plain.items() if k not in WALL
    }


def test_live_addresses_are_checked_and_default_to_loopback():
    assert str(parse_address("")) == "127.0.0.1:8765"
    assert str(parse_address(":9000")) == "127.0.0.1:9000"
    assert str(parse_address("9000")) == "127.0.0.1:9000"
    assert str(parse_address("0.0.0.0:9001")) == "0.0.0.0:9001"
    assert str(parse_address("robot.local")) == "robot.local:8765"
    with pytest.raises(LiveError, match="not a number"):
        parse_address("host:port")
    with pytest.raises(LiveError, match="between 0 and 65535"):
        parse_address("127.0.0.1:70000")


def test_without_the_sdk_live_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # import foxglove now fails
    with pytest.raises(LiveError, match=r"coopnav\[live\]"):
        require_sdk()


def test_live_wait_without_live_is_refused(tmp_path):
    p = sim_cli("run", *TEAM, "--out", str(tmp_path), "--live-wait", "5")
    assert p.returncode == 2 and "give --live too" in p.stderr


def test_a_taken_port_is_a_clear_error(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = sim_cli("run", *TEAM, "--out", str(tmp_path), "--live", f"127.0.0.1:{port}")
    assert p.returncode == 2, p.stderr[-2000:]
    assert f"--live 127.0.0.1:{port}: cannot serve there" in p.stderr
