"""The one receive path of every Zenoh message coopnav takes in: an agent's neighbour
messages and announcements (coopnav.transport.zenoh_bus), the world server's answers
from agents (sim_harness.serve.world_server) and an agent's frames from the world
(coopnav.hal.sim.remote).

In order, each step cheaper than the next: the payload's size (before any MAC is
computed, so a flood of large payloads costs a length check each), the team key's
MAC over the key expression and the payload (coopnav.transport.auth.unseal), the
decode and validation of the message, and that the message comes from where its
key expression says (the team, the robot id). A payload that fails a step is
dropped under that step's reason (:class:`MessageError`'s ``reason``, the counter
name); nothing a sender puts in a payload raises anything else.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

from coopnav.transport.auth import TAG_BYTES, TeamKey, unseal
from coopnav.transport.messages import MessageError

T = TypeVar("T")


def receive(
    key: TeamKey | None,
    key_expr: str,
    payload: bytes,
    max_bytes: int,
    decode: Callable[[bytes], T],
) -> T:
    """The message in ``payload``, received on ``key_expr``: at most ``max_bytes`` once
    unsealed, authenticated by ``key`` (None: the team has no key), decoded by
    ``decode``. Raises MessageError with the drop reason."""
    if len(payload) > max_bytes + (TAG_BYTES if key is not None else 0):
        raise MessageError("oversized", f"{len(payload)} bytes > {max_bytes}")
    data = unseal(key, key_expr, payload)
    if data is None:
        raise MessageError("unauthenticated", "no valid tag for this team's key")
    return decode(data)


def check_origin(team: str, robot_id: int, expected_team: str, expected_robot: int | None) -> None:
    """A message of ``team`` and robot ``robot_id`` received where ``expected_team`` and
    ``expected_robot`` (from the key expression, or the receiver's own robot) were due.
    Raises MessageError: ``foreign_team`` or ``key_mismatch``."""
    if team != expected_team:
        raise MessageError("foreign_team", f"team {team!r}, not {expected_team!r}")
    if robot_id != expected_robot:
        raise MessageError("key_mismatch", f"robot {robot_id} on robot {expected_robot}'s key")
