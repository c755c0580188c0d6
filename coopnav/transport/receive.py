"""The receive path of every Zenoh message coopnav takes in: an agent's neighbour
messages and announcements (coopnav.transport.zenoh_bus), the world server's answers
from agents (sim_harness.serve.world_server) and an agent's frames from the world
(coopnav.hal.sim.remote).

In order, each step cheaper than the next: the cheap checks on Zenoh's thread
(``coopnav.transport.gate``: size, version and team, the team key's MAC, the
receiver's own fields read in place, a rate limit per key), the decode and
validation of the message (``messages.decode``, ``world_messages.decode_world``),
and last that the message comes from where its key expression says
(``check_origin``: the team, the robot id). A payload that fails a step is
dropped under that step's reason (:class:`MessageError`'s ``reason``, the counter
name); nothing a sender puts in a payload raises anything else.
"""

from __future__ import annotations

from coopnav.transport.messages import MessageError


def check_origin(team: str, robot_id: int, expected_team: str, expected_robot: int | None) -> None:
    """A message of ``team`` and robot ``robot_id`` received where ``expected_team`` and
    ``expected_robot`` (from the key expression, or the receiver's own robot) were due.
    Raises MessageError: ``foreign_team`` or ``key_mismatch``."""
    if team != expected_team:
        raise MessageError("foreign_team", f"team {team!r}, not {expected_team!r}")
    if robot_id != expected_robot:
        raise MessageError("key_mismatch", f"robot {robot_id} on robot {expected_robot}'s key")
