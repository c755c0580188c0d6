"""A team as separate processes: world server + one coopnav-agent per robot, over Zenoh."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import pytest

from sim_harness.episode.record import load_record
from sim_harness.episode.replay import replay
from sim_harness.serve.processes import free_tcp_port as free_port
from sim_harness.serve.processes import rss_mb
from sim_harness.view.watch import watch
from tests.multiproc import intruder
from tests.multiproc.team import (
    ROOT,
    Team,
    backtracking_ticks,
    facing_obstacle_arena,
    last_json,
    short_arena,
)

RUN_TIMEOUT_S = 120


@pytest.fixture
def team(tmp_path: Path, request: pytest.FixtureRequest):
    t = Team(tmp_path, request.node.name.replace("_", "-")[:40])
    yield t
    t.stop_all()


def _check_agents_ended(agents) -> list[dict]:
    statuses = []
    for a in agents:
        code, status = last_json(a, 30)
        assert code == 0, status
        assert "ended the run" in status["stopped"]
        statuses.append(status)
    return statuses


# Messages sent before a teammate's announcement reached a robot are not taken:
# at most the first half second of a 60 Hz stream.
UNVERIFIED_AT_START = 30


def unexpected_drops(status: dict) -> dict[str, int]:
    """An agent's drops other than those of a normal run: the others leaving at the end
    (``departed``) and their first messages, before the handshake (``unverified``)."""
    dropped = dict(status["bus"]["dropped"])
    dropped.pop("departed", None)
    if dropped.get("unverified", 0) <= UNVERIFIED_AT_START:
        dropped.pop("unverified", None)
    return dropped


def test_lockstep_team_of_processes_reaches_the_goal(team: Team) -> None:
    """The default setup: the world makes a team key for its run and names its file
    first; agents started by hand take it from there."""
    arena = short_arena(team.dir / "arena.json")
    world = team.world("--arena", str(arena), "--lockstep", own_key=True)
    key = team.world_key()
    assert key == team.dir / "out" / "team.key" and key.stat().st_mode & 0o077 == 0
    # An agent without it gets no frame it can read, and says so.
    keyless = team.agent(0, "--connect-timeout-s", "3")
    code, status = last_json(keyless, 30)
    assert code == 1 and "has none (--team-key FILE" in status["stopped"], status
    agents = [team.agent(k, "--team-key", str(key)) for k in range(3)]
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"], result
    assert result["mode"] == "lockstep"
    assert result["server_dropped"].get("unauthenticated", 0) > 0  # the keyless agent's
    assert result["collisions"]["major"] == 0
    assert result["faults"] == [] and result["failed"] == 0 and result["late_ticks"] == {}
    statuses = _check_agents_ended(agents)
    # Every robot negotiated with both others over Zenoh, and nothing was dropped.
    for s in statuses:
        assert s["heard_from"] == sorted({0, 1, 2} - {s["robot"]})
        assert s["bus"]["received"] > 100 and unexpected_drops(s) == {}, s
    assert set(result["transport"]) == {"0", "1", "2"}
    # The world server's wall time: most of it waiting on the agents' answers.
    parts = result["wall_breakdown_s"]
    assert parts["agents"] > parts["record"] > 0.0 and parts["physics"] > 0.0, parts
    # Recorded like a batch run: the same channels, one step per tick.
    rec = load_record(team.dir / "out" / "record.mcap")
    assert len(rec["/payload"]) == result["ticks"]
    assert {r["sender"] for r in rec["/neighbours"][-1]["heard"]} == {0, 1, 2}
    # It holds every command the world applied: replayed open loop, the physics
    # follows the recorded path exactly.
    assert replay(rec).max_deviation_m == 0.0
    assert (team.dir / "out" / "trajectory.png").stat().st_size > 10_000


def test_agents_negotiate_several_rounds_a_period_over_zenoh(team: Team) -> None:
    """negotiation.rounds = 3: each agent publishes three messages a period (its first
    round's, then two relays), each relay waiting for its neighbours' next message."""
    conf = team.dir / "rounds.toml"
    conf.write_text("[negotiation]\nrounds = 3\n")
    arena = short_arena(team.dir / "arena.json")
    world = team.world("--arena", str(arena), "--lockstep", own_key=True)
    key = str(team.world_key())
    agents = [
        team.agent(k, "--team-key", key, "--config", str(conf), "--round-wait-ms", "50")
        for k in range(3)
    ]
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"], result
    assert result["collisions"]["major"] == 0 and result["failed"] == 0
    for s in _check_agents_ended(agents):
        ticks, relayed = s["loop"]["ticks"], s["relay_rounds"]["relayed"]
        firsts = s["bus"]["sent"] - relayed  # one first-round message a period
        assert ticks - 1 <= firsts <= ticks, s  # (the last tick may end at its read)
        assert relayed == 2 * firsts, s  # and two relays
        # Their waits ended on the neighbours' messages, almost never on the deadline.
        assert s["relay_rounds"].get("timed_out", 0) <= 0.05 * ticks, s
        assert s["bus"]["received"] > 2 * 2 * ticks * 0.9 and unexpected_drops(s) == {}, s


def test_agents_whose_clocks_differ_backtrack_together(team: Team) -> None:
    """Each agent's HAL clock is its own: offset by 0, +1000 and -37 s and drifting by 0,
    +100 and -100 ppm. Nothing a robot sends is compared with another's clock, so the
    team negotiates, backtracks from the obstacle as one, and arrives."""
    arena = facing_obstacle_arena(team.dir / "arena.json")
    world = team.world("--arena", str(arena), "--lockstep")
    clocks = [("0", "0"), ("1000", "100"), ("-37", "-100")]
    agents = [
        team.agent(k, "--clock-offset-s", off, "--clock-drift-ppm", ppm)
        for k, (off, ppm) in enumerate(clocks)
    ]
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"], result
    assert result["collisions"]["major"] == 0
    for s in _check_agents_ended(agents):
        assert s["heard_from"] == sorted({0, 1, 2} - {s["robot"]})
        assert s["bus"]["received"] > 100 and unexpected_drops(s) == {}, s  # none stale
    rec = load_record(team.dir / "out" / "record.mcap")
    backing, disagreeing = backtracking_ticks(rec)
    # One episode (or more), the whole team in it: the robots disagree only while the
    # news crosses the team, a tick or two per hop.
    assert backing >= 55, backing
    assert disagreeing <= 12, (backing, disagreeing)


def test_realtime_team_of_processes_reaches_the_goal(team: Team) -> None:
    """Watched live as it runs: the world server, which owns the physics, serves the scene."""
    arena = short_arena(team.dir / "arena.json")
    live = free_port()
    world = team.world(
        "--arena", str(arena), "--realtime", "--rate", "3", "--live", f"127.0.0.1:{live}"
    )
    # The failure-tolerant options need the payload's width and the team's size: the
    # world server sends both.
    options = ("--config", str(ROOT / "configs" / "failure_tolerant_when_silent.toml"))
    agents = [team.agent(k, *options) for k in range(3)]
    seen = watch(f"ws://127.0.0.1:{live}", None, connect_timeout_s=60.0)
    assert seen.closed_by_server and seen.counts["/scene/arena"] >= 1
    assert seen.counts["/tf"] > 20 and seen.counts["/robots/0/scan"] > 20, seen.counts
    assert len(seen.last["/tf"].transforms) == 1 + 3 * 3
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"], result
    assert result["mode"] == "realtime"
    assert result["collisions"]["major"] == 0
    # Paced by the wall clock: never faster than the requested rate.
    assert result["wall_time_s"] >= result["sim_time_s"] / 3.0
    _check_agents_ended(agents)


def test_killed_agent_is_dropped_and_a_restarted_one_rejoins(team: Team) -> None:
    arena = short_arena(team.dir / "arena.json", goal_x_m=12.0)
    world = team.world("--arena", str(arena), "--lockstep")
    agents = [team.agent(k) for k in range(3)]
    team.wait_sim_time(4.0, RUN_TIMEOUT_S)  # the team is under way
    assert world.poll() is None
    agents[1].send_signal(signal.SIGKILL)
    agents[1].wait(timeout=10)
    t_killed = team.wait_sim_time(0.0, 30)
    team.wait_sim_time(t_killed + 1.5, 60)  # the world and the others have dropped it
    again = team.agent(1)
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"], result
    left = [e for e in result["events"] if "robot 1 failed" in e]
    back = [e for e in result["events"] if "robot 1 answering" in e]
    assert len(left) == 1 and len(back) == 2, result["events"]
    t_left = float(left[0].split("s ")[0][2:])
    t_back = float(back[1].split("s ")[0][2:])
    assert t_back > t_left
    # A robot whose agent died was a failed robot for a while; it came back, so the
    # run counts it recovered, not failed.
    assert result["failed"] == 0 and result["recovered_ids"] == [1], result["events"]
    assert result["failed_at_start_ids"] == []
    rec = load_record(team.dir / "out" / "record.mcap")
    # The robot failed and revived in the record as in the world: the replay follows.
    assert replay(rec).max_deviation_m == 0.0, (result["events"], result["late_ticks"])
    stale_s = 0.5
    used = [
        (n["t_s"], h)
        for n in rec["/neighbours"]
        for h in n["heard"]
        if h["sender"] == 1 and h["receiver"] != 1
    ]
    # The killed agent's messages in its last second; the restarted agent numbers its
    # messages from 1 again, so within a second of joining its numbers are far lower.
    assert t_left > 3.0
    old_min_seq = min(h["seq"] for t, h in used if t_left - 1.0 <= t <= t_left)
    assert old_min_seq > 120
    # Nobody used the killed agent's messages once they were stale: its last message
    # (its presence token's going is not acted on; anyone can undeclare a token) is
    # used for at most the staleness timeout after it was first used (give or take the
    # control period: it is stamped when the receiver next polls its bus).
    old = [(t, h) for t, h in used if t_left - 1.0 <= t < t_back + 1 and h["seq"] >= old_min_seq]
    last_seq = max(h["seq"] for _, h in old)
    arrived = min(t for t, h in old if h["seq"] == last_seq)
    assert max(t for t, _ in old) <= arrived + stale_s + 1.0 / 60.0 + 1e-9, (arrived, old[-3:])
    # After rejoining, the others hear the new agent: its sequence numbers start again.
    before = [h["seq"] for t, h in used if t <= t_left]
    after = [h["seq"] for t, h in used if t > t_back + 1.0]
    assert before and after and min(after) < max(before)
    for a in (agents[0], agents[2], again):
        code, status = last_json(a, 30)
        assert code == 0, status


@pytest.mark.parametrize("late", ["wait", "last"])
def test_a_late_agent_under_load_is_not_a_failed_robot(team: Team, late: str) -> None:
    """Two processes keep both cores busy for the whole run and robot 1's agent is
    paused for 1.2 s (more than twice the 0.5 s deadline, less than the 2 s gone grace):
    the world counts its late ticks, waits for it (or steps with its last command), and
    counts no failed robot."""
    arena = short_arena(team.dir / "arena.json")
    world = team.world("--arena", str(arena), "--lockstep", "--late", late)
    agents = [team.agent(k) for k in range(3)]
    burn = [
        team._start([sys.executable, "-c", "while True: pass"], f"burn{k}.err") for k in range(2)
    ]
    try:
        team.wait_sim_time(3.0, RUN_TIMEOUT_S)
        agents[1].send_signal(signal.SIGSTOP)
        time.sleep(1.2)
        agents[1].send_signal(signal.SIGCONT)
        code, result = last_json(world, RUN_TIMEOUT_S)
    finally:
        for b in burn:
            b.kill()
    assert code == 0 and result["reached"], result
    assert result["failed"] == 0 and result["failed_ids"] == [], result["events"]
    assert result["recovered_ids"] == [] and result["faults"] == [], result["events"]
    assert result["late_ticks"].get("1", 0) >= 1, result["late_ticks"]
    assert result["collisions"]["major"] == 0
    _check_agents_ended(agents)


def _intruder(team: Team, seconds: float, forge: bool):
    return team._start(
        [
            sys.executable,
            str(Path(intruder.__file__)),
            str(team.peer_conf),
            team.name,
            str(seconds),
            *(["--forge"] if forge else []),
        ],
        "intruder.err",
    )


def _used_forged(rec) -> list[dict]:
    return [
        h
        for n in rec["/neighbours"]
        for h in n["heard"]
        if h["seq"] >= intruder.FORGED_SEQ
        or h["sender"] not in (0, 1, 2)
        or h["theta_social_rad"] == intruder.FORGED_THETA
    ]


def test_garbage_and_foreign_messages_are_dropped_and_counted(team: Team) -> None:
    arena = short_arena(team.dir / "arena.json")
    world = team.world("--arena", str(arena), "--lockstep")
    agents = [team.agent(k) for k in range(3)]
    bad = _intruder(team, 60.0, forge=False)
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"] and result["collisions"]["major"] == 0, result
    statuses = _check_agents_ended(agents)
    bad.send_signal(signal.SIGKILL)
    assert not _used_forged(load_record(team.dir / "out" / "record.mcap"))
    for s in statuses:
        if s["robot"] == 1:
            continue  # its own key: not subscribed as a neighbour's
        dropped = s["bus"]["dropped"]
        for reason in (
            "malformed",
            "foreign_team",
            "wrong_version",
            "non_finite",
            "oversized",
            "key_mismatch",
            "unverified",  # a bigger incarnation, never announced
        ):
            assert dropped.get(reason, 0) > 0, (reason, dropped)


def test_unauthenticated_messages_cannot_steer_the_team(team: Team) -> None:
    arena = short_arena(team.dir / "arena.json")
    key = ["--team-key", str(team.key)]
    world = team.world("--arena", str(arena), "--lockstep", *key)
    agents = [team.agent(k, *key) for k in range(3)]
    bad = _intruder(team, 60.0, forge=True)
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0 and result["reached"] and result["collisions"]["major"] == 0, result
    statuses = _check_agents_ended(agents)
    bad.send_signal(signal.SIGKILL)
    assert not _used_forged(load_record(team.dir / "out" / "record.mcap"))
    # The forged command never reached robot 0's wheels: the server dropped it.
    assert result["server_dropped"].get("unauthenticated", 0) > 0
    for s in statuses:
        if s["robot"] != 1:
            assert s["bus"]["dropped"].get("unauthenticated", 0) > 0, s


def test_each_robot_hears_only_its_neighbours_within_range(team: Team) -> None:
    # Five fake robots in a row, 2 m apart, all driving the same way; range 3 m. They
    # are not on one payload: the controller takes teammates where they are.
    loose = team.dir / "loose.toml"
    loose.write_text("[negotiation]\nreject_implausible = false\n")
    agents = []
    for k in range(5):
        cfg = team.dir / f"fake{k}.json"
        cfg.write_text(json.dumps({"start_x_m": 2.0 * k, "start_yaw_deg": 90.0}))
        # Robot 0 listens on the team's endpoint (there is no world server); gossip
        # connects the rest peer to peer.
        conf = team.world_conf if k == 0 else team.peer_conf
        args = ["--fake-config", str(cfg), "--comm-range-m", "3", "--zenoh-config", str(conf)]
        args += ["--config", str(loose)]
        agents.append(team.agent(k, *args, hal="fake"))
    team.wait_publishing(5, 60)
    # Every robot hears its neighbours for a while: 2 s of messages (at 60 Hz) from each.
    team.wait_publishing(5, 60, messages=120)
    for a in agents:
        assert a.poll() is None, "an agent exited early"
        a.send_signal(signal.SIGTERM)
    statuses = []
    for a in agents:
        code, status = last_json(a, 30)
        assert code == 0 and status["stopped"] == "signal SIGTERM", status
        statuses.append(status)
    for k, status in enumerate(statuses):
        near = [j for j in (k - 1, k + 1) if 0 <= j < 5]
        assert status["heard_from"] == near, status
        # Full-rate messages come from the neighbours only (the next robots are 4 m away);
        # the farther robots were heard too, by their beacons, and not used.
        assert status["subscribed"] == near, status
        assert status["teammates_heard"] == 4, status


def test_agent_without_a_world_stops_with_a_clear_message(team: Team) -> None:
    a = team.agent(0, "--connect-timeout-s", "1")
    code, status = last_json(a, 30)
    assert code == 1
    assert "no sensor frame for robot 0" in status["stopped"]
    # No world of this team was ever found: the message says so, not "it stopped".
    assert "no world server of team" in status["stopped"], status


def test_agents_stop_when_the_world_server_is_lost(team: Team) -> None:
    arena = short_arena(team.dir / "arena.json", goal_x_m=12.0)
    world = team.world("--arena", str(arena), "--lockstep")
    agents = [team.agent(k) for k in range(3)]
    team.wait_sim_time(2.0, RUN_TIMEOUT_S)  # the team is under way
    assert world.poll() is None
    world.send_signal(signal.SIGKILL)
    for a in agents:
        code, status = last_json(a, 30)
        assert code == 1, status
        assert "world server" in status["stopped"] and "stopped safely" in status["stopped"]


def test_a_terminated_world_server_finishes_its_record(team: Team) -> None:
    arena = short_arena(team.dir / "arena.json", goal_x_m=12.0)
    world = team.world("--arena", str(arena), "--lockstep")
    agents = [team.agent(k) for k in range(3)]
    team.wait_sim_time(2.0, RUN_TIMEOUT_S)  # the team is under way
    world.send_signal(signal.SIGTERM)
    world.wait(timeout=30)
    assert world.returncode == 130
    rec = load_record(team.dir / "out" / "record.mcap")  # a complete, readable file
    assert len(rec["/payload"]) > 60
    for a in agents:  # told the run ended: a normal stop
        code, status = last_json(a, 30)
        assert code == 0 and "stopped" in status["stopped"], status


def test_agents_stop_when_the_world_server_freezes(team: Team) -> None:
    """A world server stopped (not killed) answers nothing but keeps its sockets: each
    agent stops its robot within its frame timeout, says why, exits 1 and prints its final
    JSON line."""
    arena = short_arena(team.dir / "arena.json", goal_x_m=12.0)
    world = team.world("--arena", str(arena), "--lockstep")
    agents = [team.agent(k, "--frame-timeout-s", "2") for k in range(3)]
    team.wait_sim_time(2.0, RUN_TIMEOUT_S)
    world.send_signal(signal.SIGSTOP)
    t0 = time.monotonic()
    try:
        for k, a in enumerate(agents):
            code, status = last_json(a, 30)
            assert code == 1, status
            assert "stopped safely" in status["stopped"], status
            err = (team.dir / f"agent{k}-{k + 1}.err").read_text()
            assert "Traceback" not in err, err[-3000:]
        # The frame timeout, then the stop and the undeclarations: a stated bound.
        assert time.monotonic() - t0 < 2.0 + 4.0
    finally:
        world.send_signal(signal.SIGCONT)


def test_a_flooding_peer_does_not_take_the_agents_control_rate(team: Team) -> None:
    """A rogue peer publishes garbage on every robot's state key as fast as it can: the
    agents drop and count it, keep ticking at their control rate, and their memory
    stays bounded."""
    from coopnav.transport.zenoh_session import open_session

    hub = open_session(str(team.world_conf))  # the endpoint every process connects to
    try:
        agents = []
        for k in range(3):
            cfg = team.dir / f"fake{k}.toml"
            cfg.write_text(f"start_x_m = {float(k)}\nmounting = [{k - 1.0}, 0.0, 1.5]\n")
            agents.append(team.agent(k, "--hal-config", str(cfg), hal="fake"))
        team.wait_publishing(3, 30, messages=30)
        rss0 = [rss_mb(a.pid) for a in agents]
        flood = team._start(
            [sys.executable, str(Path(intruder.__file__)), str(team.peer_conf), team.name,
             "8", "--flood"],
            "intruder.err",
        )  # fmt: skip
        code, sent = last_json(flood, 60)
        assert code == 0 and sent["sent"] > 5_000, sent
        rss1 = [rss_mb(a.pid) for a in agents]
        for a in agents:
            a.send_signal(signal.SIGTERM)
        for k, a in enumerate(agents):
            code, status = last_json(a, 30)
            assert code == 0, status
            loop, bus = status["loop"], status["bus"]
            # Dropped and counted, each for its reason.
            assert sum(bus["dropped"].values()) > 1_000, bus
            # Nothing of the flood was taken for a teammate's message.
            assert not {"replayed", "out_of_order"} & set(bus["dropped"]), bus
            # The control rate held (60 Hz): the median tick on time, and never a stall
            # the teammates could take for silence (half their staleness timeout, 0.5 s).
            # How late the late ticks are is the soak benchmark's to measure.
            assert loop["period_p50_ms"] <= 17.5, loop
            assert loop["period_max_ms"] < 250.0, loop
            assert rss1[k] - rss0[k] < 20.0, (rss0, rss1)
    finally:
        hub.close()


@pytest.mark.parametrize("keyed", [True, False], ids=["team-key", "no-key"])
def test_a_flooding_peer_costs_the_team_of_processes_nothing(tmp_path: Path, keyed: bool) -> None:
    """``coopnav-sim flood`` sends 15,000 well-formed payloads a second on every key of
    the team (with what it reads from the keyless team's traffic) for the whole run,
    against the lock-step world and three agent processes: the team arrives, no robot
    fails, and every payload is dropped before it could count (unauthenticated with a
    key; without one by the cheap checks, the decoder and the freshness rules)."""
    from sim_harness.serve.flood import FloodSpec
    from sim_harness.serve.process_team import ProcessTeam, run_process_team, summary

    arena = short_arena(tmp_path / "arena.json")
    flood = FloodSpec("flooded", 15000.0, "well-formed", 3600.0)
    result = run_process_team(
        ProcessTeam(tmp_path / "team", ["--arena", str(arena)], keyed=keyed, flood=flood)
    )
    s = summary(result)
    assert s["reached"] and s["collisions_major"] == 0 and s["failed"] == 0, s
    assert all("ended the run (reached)" in a for a in s["agents_stopped"]), s
    assert s["flood"]["sent"] > 50_000, s["flood"]
    dropped = s["dropped"]
    if keyed:
        assert dropped.get("unauthenticated", 0) > 50_000, dropped
    else:
        # It read the team's incarnations and run: its messages pass the first checks
        # and are refused by what they claim.
        assert s["flood"]["learned_incarnations"] == 3 and s["flood"]["learned_run"], s
        for reason in ("unverified", "replayed", "implausible", "wrong_run", "not_addressed"):
            assert dropped.get(reason, 0) > 0, (reason, dropped)
    # Nothing of the flood was taken for a teammate's message (a forged one taken would
    # put the real sender's next ones out of order).
    assert dropped.get("out_of_order", 0) <= 10, dropped
