"""The world server and one agent's link in this process, over real Zenoh sessions: who
the server serves, and what it does with answers that come late or come again."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from pathlib import Path

from coopnav.core import MotionState
from coopnav.hal.base import ActuatorCommand
from coopnav.hal.sim.remote import RunEnded, WorldLink
from coopnav.transport.world_messages import TickReport
from coopnav.transport.zenoh_session import loopback_config_text, open_session
from sim_harness.episode.spec import RunSpec
from sim_harness.serve.processes import free_tcp_port
from sim_harness.serve.world_server import CANDIDATE_TTL_S, WorldServer
from sim_harness.world.arena import random_arena

REPORT = TickReport(theta_social_rad=0.0, state=MotionState.FORWARD)


@contextmanager
def served_world(tmp_path: Path, team: str, incarnation: int, max_time_s: float):
    """A world server for robot 0 of 3 (1 and 2 failed) in a thread, and robot 0's link
    from another session on loopback; yields the link and the result (filled at the end)."""
    port = free_tcp_port()
    (tmp_path / "w.json5").write_text(loopback_config_text(port, []))
    (tmp_path / "a.json5").write_text(loopback_config_text(0, [port]))
    ws, sa = open_session(tmp_path / "w.json5"), open_session(tmp_path / "a.json5")
    spec = RunSpec(arena=random_arena(1), robots=3, fail=[1, 2], max_time_s=max_time_s, plot=False)
    server = WorldServer(spec, team, ws, join_timeout_s=30.0)
    result: dict = {}
    world = threading.Thread(target=lambda: result.update(server.run()), daemon=True)
    world.start()
    link = WorldLink(sa, team, 0, incarnation=incarnation, frame_timeout_s=5.0)
    try:
        yield link, result
        world.join(30.0)
    finally:
        link.close()
        sa.close()
        ws.close()


def test_an_agent_slower_to_answer_than_the_frames_last_is_still_served(tmp_path: Path) -> None:
    """An agent that asked for frames, got its first one and answers it only after the
    server stopped sending to it (a robot whose controller takes long to come up) is
    served from that answer; its answer to a tick already answered is dropped."""
    with served_world(tmp_path, "fresh", 424242, max_time_s=1.0) as (link, result):
        first = link.wait_ready(10.0)
        assert first.tick == 0 and first.to == 424242
        link.sense(0)
        time.sleep(CANDIDATE_TTL_S + 0.5)  # the server has stopped sending to it
        ticks = []
        try:
            while True:
                link.actuate(0, ActuatorCommand(0.0, 5.0))
                if len(ticks) == 5:
                    # The same tick's command again, before the report that lets the world
                    # step (after it, the command would be late rather than a repeat).
                    link.actuate(0, ActuatorCommand(0.0, 5.0))
                    time.sleep(0.05)  # both commands are in before the report (another key)
                link.report(REPORT)
                link.sense(0)
                ticks.append(link.tick)
        except RunEnded:
            pass
    assert result["reached"] is False and result["ticks"] > 30, result
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) >= 30, ticks
    assert result["failed_ids"] == [1, 2], result  # robot 0 never failed
    assert result["server_dropped"].get("replayed", 0) == 1, result["server_dropped"]


def test_an_agent_whose_report_arrives_before_its_command_is_not_failed_at_the_start(
    tmp_path: Path,
) -> None:
    """The command and the report of tick 0 come on two keys, here the report first: the
    world waits for both before its first step, so the robot is never a failed one."""
    with served_world(tmp_path, "order", 7, max_time_s=0.5) as (link, result):
        assert link.wait_ready(10.0).tick == 0
        link.sense(0)
        link.report(REPORT)
        time.sleep(0.3)  # the server has the report, not yet the command
        try:
            while True:
                link.actuate(0, ActuatorCommand(0.0, 5.0))
                link.report(REPORT)
                link.sense(0)
        except RunEnded:
            pass
    assert result["ticks"] > 10, result
    assert result["failed_ids"] == [1, 2], result  # robot 0 never failed
