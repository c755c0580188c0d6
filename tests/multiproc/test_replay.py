"""A hostile peer with a recording of the team: captured messages sent again have no effect.

An earlier run's messages of every kind (sense, act, report, end, state, beacon,
hello, join), this run's own messages again half a second later, and presence
tokens declared and undeclared on every robot's and the world's key: the run
goes as it would have gone, with and without a team key (docs/zenoh.md,
freshness; docs/reliability.md).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from tests.multiproc import replayer
from tests.multiproc.team import Team, last_json, short_arena

RUN_TIMEOUT_S = 120
KINDS = {"sense", "act", "report", "end", "state", "beacon", "hello", "join"}


@pytest.fixture
def team(tmp_path: Path, request: pytest.FixtureRequest):
    t = Team(tmp_path, request.node.name.replace("_", "-").replace("[", "-")[:40].strip("-]"))
    yield t
    t.stop_all()


def _replayer(team: Team, *args: str):
    return team._start(
        [
            sys.executable,
            str(Path(replayer.__file__)),
            str(team.peer_conf),
            team.name,
            "300",
            *args,
        ],
        f"replayer-{len(team.procs)}.err",
    )


def _run(team: Team, key: list[str], *peer_args: str) -> tuple[dict, list[dict], dict]:
    """One run of a 3-robot team with a hostile peer; the world's result, the agents'
    statuses and what the peer did."""
    world = team.world("--arena", str(team.dir / "arena.json"), "--lockstep", *key)
    ready = team.dir / f"peer-ready-{len(team.procs)}"
    peer = _replayer(team, *peer_args, "--ready", str(ready))
    # The agents start once the peer hears the team, so it sees every message from
    # their first (an agent asks for frames only until the first one comes).
    end = time.monotonic() + 30
    while not ready.exists() and time.monotonic() < end and peer.poll() is None:
        time.sleep(0.05)
    assert ready.exists(), "the hostile peer did not come up"
    agents = [team.agent(k, *key) for k in range(3)]
    code, result = last_json(world, RUN_TIMEOUT_S)
    assert code == 0, result
    statuses = []
    for a in agents:
        code, status = last_json(a, 30)
        assert code == 0, status
        statuses.append(status)
    peer.send_signal(signal.SIGTERM)
    code, did = last_json(peer, 30)
    assert code == 0, did
    return result, statuses, did


@pytest.mark.parametrize("keyed", [True, False], ids=["team-key", "no-key"])
def test_captured_messages_sent_again_have_no_effect(team: Team, keyed: bool) -> None:
    short_arena(team.dir / "arena.json")
    key = ["--team-key", str(team.key)] if keyed else []
    capture = team.dir / "run1.jsonl"
    first, _, did = _run(team, key, "--capture", str(capture))
    assert first["reached"] and first["collisions"]["major"] == 0, first
    assert set(did["captured"]) >= KINDS, did  # every kind of message was captured

    result, statuses, did = _run(team, key, "--replay", str(capture), "--echo", "0.5", "--presence")
    assert set(did["sent"]) >= KINDS and did["sent"].get("presence", 0) > 0, did
    # The run went as the first one did: no robot failed or was steered, nobody stopped
    # early, none was blinded.
    assert result["reached"] and result["collisions"]["major"] == 0, result
    assert result["failed"] == 0 and not [e for e in result["events"] if "failed" in e], result
    assert (
        abs(result["completion_time_s"] - first["completion_time_s"])
        <= 0.1 * first["completion_time_s"]
    ), (first["completion_time_s"], result["completion_time_s"])
    # What the world server dropped: the first run's commands and reports (another run),
    # and this run's again (a tick answered already, or no longer current).
    dropped = result["server_dropped"]
    assert dropped.get("wrong_run", 0) > 100, dropped
    assert dropped.get("replayed", 0) + dropped.get("late", 0) > 100, dropped
    for s in statuses:
        assert "ended the run (reached)" in s["stopped"], s
        assert s["heard_from"] == sorted({0, 1, 2} - {s["robot"]}), s
        link = s["link_dropped"]
        # The first run's frames were for other agents of another run: dropped as not
        # addressed to this one until it has its run, as another run's after (the run is
        # checked first, coopnav.hal.sim.remote); which comes first is a matter of timing.
        # Its end was another run's.
        old_frames = link.get("not_addressed", 0) + link.get("wrong_run", 0)
        assert old_frames > 100 and link.get("wrong_run", 0) > 0, link
        assert link.get("out_of_order", 0) > 100, link  # this run's frames again
        bus = s["bus"]["dropped"]
        # The first run's negotiation messages come from starts never announced live;
        # this run's again are older than what was taken.
        assert bus.get("unverified", 0) > 100 and bus.get("out_of_order", 0) > 100, bus
