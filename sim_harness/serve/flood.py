"""A flooding peer: what a stranger on a team's Zenoh network can send, at a set rate.

    coopnav-sim flood --team T --rate HZ --kind malformed|well-formed --seconds S
                      [--robots N] [--zenoh-config FILE]

It publishes on every key a team uses (each robot's ``state``, ``beacon``,
``hello``, ``join``, ``act``, ``report`` and ``sense``, and the world's
``end``), round robin, ``rate`` payloads a second, without the team's key:

- ``malformed``: garbage bytes, another team's message, a wrong version, an
  oversized payload, a non-finite number, a well-formed message on another
  robot's key;
- ``well-formed``: messages that decode, in the canonical encoding, with what
  a peer reading the network learns (each robot's live incarnation, the run
  id, each agent's incarnation; ``Learned``) where it has learnt it, random
  values where not: negotiation messages numbered below the sender's
  announced sequence number, commands for a tick not served yet, frames for a
  tick far ahead, announcements and joins of unknown starts, another run's end.
  (The live run's end would be taken by a team without a key: one such message
  ends the run, a forgery a key prevents, not a cost a flood imposes.)

The flood's own count and rate go to stdout as JSON when it stops (after
``seconds``, or SIGTERM/Ctrl-C).
"""

from __future__ import annotations

import json
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from coopnav.transport import keys
from coopnav.transport.messages import MESSAGE_VERSION, PROTOCOL_VERSION

Kind = Literal["malformed", "well-formed"]
KINDS: tuple[Kind, ...] = ("malformed", "well-formed")
BATCH_S = 0.005  # the flood is paced in batches this long


@dataclass
class Learned:
    """What a peer without the key reads from a keyless team's traffic."""

    incarnations: dict[int, int] = field(default_factory=dict)  # robot -> its agent's
    run: str | None = None

    def on_sample(self, sample: Any) -> None:
        data = sample.payload.to_bytes()
        try:
            msg = json.loads(data[: data.rindex(b"}") + 1])
        except ValueError:
            return  # a signed team's tag, or not JSON
        if not isinstance(msg, dict):
            return
        inner = msg.get("msg", msg)
        rid = keys.robot_id_of(str(sample.key_expr))
        if rid is not None and isinstance(inner, dict) and "incarnation" in inner:
            self.incarnations[rid] = inner["incarnation"]
        if isinstance(msg.get("run"), str):
            self.run = msg["run"]


def _json(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


def _negotiation(team: str, robot: int, inc: int, seq: int, **state: Any) -> bytes:
    st = {"robot_id": robot, "theta_social_rad": 3.0, "state": "forward", **state}
    msg = {"team": team, "incarnation": inc, "seq": seq, "t_s": 0.0, "state": st}
    return _json({"v": MESSAGE_VERSION, "msg": msg})


def _world(team: str, robot: int, **fields: Any) -> bytes:
    return _json({"v": PROTOCOL_VERSION, "team": team, "robot_id": robot, **fields})


def malformed(team: str, robots: int) -> list[tuple[str, bytes]]:
    """What no receiver may take, on every key of the team."""
    out: list[tuple[str, bytes]] = []
    for k in range(robots):
        for key in (keys.state_key(team, k), keys.beacon_key(team, k)):
            out += [
                (key, b"\x00\xffnot json"),
                (key, _negotiation("other-team", k, 1, 1)),
                (key, _negotiation(team, k, 1, 1).replace(b'"v":3', b'"v":99')),
                (key, _negotiation(team, k, 1, 1).replace(b'"t_s":0.0', b'"t_s":1e999')),
                (key, _negotiation(team, (k + 1) % robots, 1, 1)),
                (key, b"x" * 5000),
            ]
        for kind in ("hello", "join", "act", "report", "sense"):
            key = f"{keys.PREFIX}/{team}/robot/{k}/{kind}"
            out += [(key, b"{not json"), (key, _world("other-team", k)), (key, b"x" * 20000)]
    out.append((keys.world_end_key(team), b"\x00garbage"))
    return out


def well_formed(team: str, robots: int, learned: Learned) -> list[tuple[str, bytes]]:
    """Messages that decode and that no receiver may take, with what ``learned`` knows."""
    run = learned.run or secrets.token_hex(8)
    out: list[tuple[str, bytes]] = []
    for k in range(robots):
        inc = learned.incarnations.get(k, secrets.randbits(62))
        neg = _negotiation(team, k, inc, 0)  # below any announced number (or unverified)
        stranger = secrets.randbits(62)
        act = {"run": run, "incarnation": inc, "tick": 10**9}
        out += [
            (keys.state_key(team, k), neg),
            (keys.beacon_key(team, k), neg),
            (keys.state_key(team, k), _negotiation(team, k, stranger, 2**40)),
            (
                keys.hello_key(team, k),
                _world(team, k, incarnation=stranger, challenge=0, seq=0),
            ),
            (keys.join_key(team, k), _world(team, k, incarnation=stranger)),
            (keys.act_key(team, k), _world(team, k, **act, steering_rad=0.5, drive_force_n=-20.0)),
            (
                keys.sense_key(team, k),
                _world(
                    team, k, run=run, to=inc, tick=10**9, t_s=0.0, yaw_rad=0.0,
                    angles_rad=[0.0], ranges_m=[0.1],
                    mounting={"x_m": 0.0, "y_m": 0.0, "half_length_m": 1.0},
                    steering_limit_rad=0.5, max_drive_force_n=20.0,
                ),
            ),
        ]  # fmt: skip
    # Another run's end: the live run's would be taken by a keyless team (that is a
    # forgery, not a flood: docs/reliability.md).
    end = {"v": PROTOCOL_VERSION, "team": team, "run": secrets.token_hex(8), "reason": "stopped"}
    out.append((keys.world_end_key(team), _json(end)))
    return out


@dataclass
class FloodSpec:
    team: str
    rate_hz: float
    kind: Kind
    seconds: float
    robots: int = 3

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 1e6:
            raise ValueError(f"--rate must be between 1 and 1000000 a second, got {self.rate_hz}")
        if self.kind not in KINDS:
            raise ValueError(f"--kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if not self.seconds > 0.0:
            raise ValueError(f"--seconds must be positive, got {self.seconds}")
        if not 1 <= self.robots <= 1024:
            raise ValueError(f"--robots must be between 1 and 1024, got {self.robots}")


def flood(session: Any, spec: FloodSpec, stop: threading.Event) -> dict[str, Any]:
    """Publish the flood until ``spec.seconds`` pass or ``stop`` is set; what was sent.

    For ``well-formed``, what the peer learns from the team's traffic (subscribed for
    the whole flood) is put in every second."""
    learned = Learned()
    subs = []
    if spec.kind == "well-formed":
        import zenoh

        subs = [
            session.declare_subscriber(
                f"{keys.PREFIX}/{spec.team}/**",
                learned.on_sample,
                allowed_origin=zenoh.Locality.REMOTE,
            )
        ]

    def plan() -> list[tuple[str, bytes]]:
        if spec.kind == "malformed":
            return malformed(spec.team, spec.robots)
        return well_formed(spec.team, spec.robots, learned)

    sent = 0
    t0 = time.monotonic()
    end = t0 + spec.seconds
    payloads, replanned = plan(), t0
    i = 0
    per_batch = max(1, round(spec.rate_hz * BATCH_S))
    put: Callable[[str, bytes], None] = session.put
    try:
        while not stop.is_set():
            now = time.monotonic()
            if now >= end:
                break
            if spec.kind == "well-formed" and now - replanned >= 1.0:
                payloads, replanned = plan(), now
            due = int((now - t0) * spec.rate_hz) - sent
            for _ in range(min(due, 4 * per_batch)):
                key, data = payloads[i % len(payloads)]
                put(key, data)
                i += 1
            sent += max(0, min(due, 4 * per_batch))
            if due < 4 * per_batch:
                time.sleep(BATCH_S)
    finally:
        for s in subs:
            s.undeclare()
    took = time.monotonic() - t0
    return {
        "sent": sent,
        "seconds": round(took, 3),
        "rate_hz": round(sent / took, 1) if took > 0 else 0.0,
        "kind": spec.kind,
        "learned_incarnations": len(learned.incarnations),
        "learned_run": learned.run is not None,
    }
