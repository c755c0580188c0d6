"""A process on the team's keys that publishes what a team must ignore.

    python intruder.py CONFIG TEAM SECONDS [--forge] [--flood]

Garbage bytes, another team's message, a wrong protocol version, a
non-finite angle, an oversized message and a message whose robot is not
its key's, all on robot 1's state key, in the canonical encoding (a
receiver's cheap checks drop anything else as ``malformed``). The
non-finite, absurd and mismatched messages carry robot 1's live incarnation,
read from the team's traffic as any peer on a keyless network can: they pass
the cheap checks and are dropped by the decoder. With ``--forge`` (the team has a
key, the intruder does not) also well-formed messages that would steer the
team (robot 1 heading backwards with a huge sequence number) and a full
reverse command on robot 0's actuator key, signed with a wrong key. With
``--flood``, as fast as it can, on every robot's state key (a rogue peer
flooding the team).
"""

from __future__ import annotations

import contextlib
import json
import sys
import time

from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.messages import MESSAGE_VERSION
from coopnav.transport.zenoh_session import open_session

FORGED_THETA = 3.0
FORGED_SEQ = 2**40


def message(team: str, robot: int, v: int = MESSAGE_VERSION, **over: object) -> bytes:
    """A well-formed negotiation message (docs/zenoh.md), with fields of the envelope
    replaced by ``over``."""
    m = {
        "team": team,
        "incarnation": 2**62,
        "seq": FORGED_SEQ,
        "t_s": 0.0,
        "state": {"robot_id": robot, "theta_social_rad": FORGED_THETA, "state": "forward"},
        "position_m": [4.0, 4.0],
    }
    m.update(over)
    return json.dumps({"v": v, "msg": m}, separators=(",", ":")).encode()


def sniff_incarnation(s, team: str, robot: int, timeout_s: float = 20.0) -> int:
    """Robot ``robot``'s live incarnation, from its messages on the team's network."""
    got: list[int] = []

    def on(sample) -> None:
        data = sample.payload.to_bytes()
        with contextlib.suppress(ValueError, KeyError, TypeError):
            got.append(json.loads(data[: data.rindex(b"}") + 1])["msg"]["incarnation"])

    sub = s.declare_subscriber(keys.beacon_key(team, robot), on)
    end = time.monotonic() + timeout_s
    while not got and time.monotonic() < end:
        time.sleep(0.05)
    sub.undeclare()
    return got[0] if got else 2**62


def main() -> None:
    conf, team, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    forge = "--forge" in sys.argv
    flood = "--flood" in sys.argv
    s = open_session(conf)
    k1 = keys.state_key(team, 1)
    live = 2**62 if forge else sniff_incarnation(s, team, 1)
    bad = [
        (k1, b"\x00\xffnot json"),
        (k1, message("other-team", 1)),
        (k1, message(team, 1, v=99)),
        (k1, message(team, 1, incarnation=live).replace(b'"t_s":0.0', b'"t_s":1e999')),
        (k1, message(team, 1, pad="x" * 2000)),
        (k1, message(team, 2, incarnation=live)),
        # Well formed, unsigned: a start of robot 1 never announced (a bigger number is
        # not a restart), and one finite but absurd position.
        (k1, message(team, 1, incarnation=2**63 - 1)),
        (k1, message(team, 1, incarnation=live, position_m=[1e308, 0.0])),
    ]
    wrong = TeamKey(b"not the team key, not at all")
    if forge:
        act = json.dumps(
            {
                "v": 2,
                "team": team,
                "robot_id": 0,
                "run": "0123456789abcdef",
                "incarnation": 2**62,
                "tick": 10**9,
                "steering_rad": 0.6,
                "drive_force_n": -20.0,
            },
            separators=(",", ":"),
        ).encode()
        bad += [(k1, message(team, 1)), (keys.act_key(team, 0), act)]
    if flood:  # what no receiver may take, on every robot's key
        invalid = [data for _, data in bad[:4]]  # garbage, other team, version, non-finite
        bad = [(keys.state_key(team, k), data) for k in range(8) for data in invalid]
        bad.append((k1, message(team, 2)))  # robot 2's message on robot 1's key
    sent = 0
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end:
            for key, data in bad:
                if forge:
                    s.put(key, seal(wrong, key, data))
                else:
                    s.put(key, data)
                sent += 1
            if not flood:
                time.sleep(0.02)
    finally:
        s.close()
    print(json.dumps({"sent": sent}), flush=True)


if __name__ == "__main__":
    main()
