"""The Zenoh key space (docs/zenoh.md).

The protocol version and the team come first, so different teams and
versions never match. Presence uses liveliness tokens under ``@coopnav``,
which ordinary wildcards do not reach.
"""

from __future__ import annotations

from coopnav.transport.messages import PROTOCOL_VERSION

PREFIX = f"coopnav/v{PROTOCOL_VERSION}"
PRESENCE_PREFIX = f"@coopnav/v{PROTOCOL_VERSION}"


def state_key(team: str, robot_id: int) -> str:
    """A robot's negotiation messages."""
    return f"{PREFIX}/{team}/robot/{robot_id}/state"


def state_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/state"


def beacon_key(team: str, robot_id: int) -> str:
    """A robot's negotiation messages again, at a low rate, for every robot to hear."""
    return f"{PREFIX}/{team}/robot/{robot_id}/beacon"


def beacon_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/beacon"


def hello_key(team: str, robot_id: int) -> str:
    """A robot's announcement of its incarnation and the challenges it heard
    (``coopnav.transport.handshake``)."""
    return f"{PREFIX}/{team}/robot/{robot_id}/hello"


def hello_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/hello"


def join_key(team: str, robot_id: int) -> str:
    """Agent → world server: asks for the robot's frames, naming the agent's incarnation."""
    return f"{PREFIX}/{team}/robot/{robot_id}/join"


def join_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/join"


def sense_key(team: str, robot_id: int) -> str:
    """World server → agent: the robot's sensor frame for one tick."""
    return f"{PREFIX}/{team}/robot/{robot_id}/sense"


def act_key(team: str, robot_id: int) -> str:
    """Agent → world server: the robot's actuator command for one tick (the tick's report
    goes on its own key, ``report_key``)."""
    return f"{PREFIX}/{team}/robot/{robot_id}/act"


def act_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/act"


def report_key(team: str, robot_id: int) -> str:
    """Agent → world server: what the agent's tick did (recorded by the world server)."""
    return f"{PREFIX}/{team}/robot/{robot_id}/report"


def report_wildcard(team: str) -> str:
    return f"{PREFIX}/{team}/robot/*/report"


def world_end_key(team: str) -> str:
    return f"{PREFIX}/{team}/world/end"


def agent_presence_key(team: str, robot_id: int, incarnation: int) -> str:
    return f"{PRESENCE_PREFIX}/{team}/agent/{robot_id}/{incarnation}"


def agent_presence_wildcard(team: str) -> str:
    return f"{PRESENCE_PREFIX}/{team}/agent/**"


def world_presence_key(team: str) -> str:
    return f"{PRESENCE_PREFIX}/{team}/world"


def robot_id_of(key_expr: str) -> int | None:
    """The robot number in ``coopnav/v2/<team>/robot/<id>/...`` (``None`` if not one)."""
    parts = key_expr.split("/")
    if len(parts) < 6 or parts[3] != "robot":
        return None
    try:
        return int(parts[4])
    except ValueError:
        return None


def presence_of(key_expr: str) -> tuple[int, int] | None:
    """(robot id, incarnation) of an agent presence token's key."""
    parts = key_expr.split("/")
    if len(parts) != 6 or parts[3] != "agent":
        return None
    try:
        return int(parts[4]), int(parts[5])
    except ValueError:
        return None
