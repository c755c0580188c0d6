"""The shipped TLS and access-control example (configs/zenoh/tls-acl-peer.json5) on
loopback, with certificates made here by a test CA: team members negotiate over mutual
TLS; a peer with a certificate of the same CA that is not a member cannot publish on the
team's keys; a peer without such a certificate cannot connect at all."""

from __future__ import annotations

import json
import logging
import threading
import time
from pathlib import Path

import pytest
import trustme

from coopnav.core import NeighbourState
from coopnav.transport import keys
from coopnav.transport.auth import TeamKey
from coopnav.transport.messages import Envelope
from coopnav.transport.zenoh_bus import ZenohBus
from coopnav.transport.zenoh_session import close_session, open_session
from sim_harness.serve.processes import free_tcp_port
from tests.transport.test_zenoh_bus import meet, wait_until

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "zenoh" / "tls-acl-peer.json5"
TEAM = "alpha"
KEY = TeamKey(b"k" * 32)
LOG = logging.getLogger(__name__)


def member_config(tmp: Path, ca_pem: Path, cert, name: str, listen: list, connect: list) -> Path:
    """The example file for one peer: its certificate, the CA, its endpoints."""
    (tmp / f"{name}.pem").write_bytes(b"".join(c.bytes() for c in cert.cert_chain_pems))
    cert.private_key_pem.write_to_path(str(tmp / f"{name}.key"))
    text = EXAMPLE.read_text()
    text = text.replace("/etc/coopnav/tls/ca.pem", str(ca_pem))
    text = text.replace("/etc/coopnav/tls/member.pem", str(tmp / f"{name}.pem"))
    text = text.replace("/etc/coopnav/tls/member.key", str(tmp / f"{name}.key"))
    text = text.replace(
        'listen: { endpoints: ["tls/0.0.0.0:7447"] }',
        f"listen: {{ endpoints: {json.dumps(listen)} }}",
    )
    text = text.replace(
        "connect: { endpoints: [] }", f"connect: {{ endpoints: {json.dumps(connect)} }}"
    )
    assert str(ca_pem) in text and json.dumps(listen) in text and json.dumps(connect) in text
    path = tmp / f"{name}.json5"
    path.write_text(text)
    return path


def without_acl(path: Path) -> Path:
    """The same peer with the access-control block removed (what an intruder runs)."""
    text = path.read_text()
    start = text.index("  access_control:")
    out = path.with_name(path.stem + "-noacl.json5")
    out.write_text(text[:start] + "}\n")
    return out


@pytest.fixture
def ca(tmp_path: Path) -> tuple[trustme.CA, Path]:
    authority = trustme.CA()
    pem = tmp_path / "ca.pem"
    authority.cert_pem.write_to_path(str(pem))
    return authority, pem


def issue(authority: trustme.CA, common_name: str):
    return authority.issue_cert("localhost", "127.0.0.1", common_name=common_name)


def test_only_team_members_publish_on_the_teams_keys(tmp_path: Path, ca) -> None:
    authority, ca_pem = ca
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    world = member_config(tmp_path, ca_pem, issue(authority, "world.alpha"), "world", [ep], [])
    robot = member_config(tmp_path, ca_pem, issue(authority, "robot-0.alpha"), "r0", [], [ep])
    rogue = member_config(tmp_path, ca_pem, issue(authority, "intruder.alpha"), "rogue", [], [ep])
    sw, sr, si = open_session(world), open_session(robot), open_session(without_acl(rogue))
    got: list[bytes] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append(sample.payload.to_bytes())

    sub = sw.declare_subscriber(f"{keys.PREFIX}/{TEAM}/**", on_sample)
    # Two members negotiate over TLS: robot 1 on the world's session, robot 0 on its own.
    b1 = ZenohBus(sw, TEAM, 1, 11, key=KEY)
    b0 = ZenohBus(sr, TEAM, 0, 22, key=KEY)
    try:
        meet(b0, b1)
        key = keys.state_key(TEAM, 0)
        seq = iter(range(1, 10**6))
        assert wait_until(
            lambda: b1.teammates_heard() == 1,
            every=lambda: (
                b0.publish(Envelope(TEAM, 22, next(seq), time.monotonic(), NeighbourState(0, 0.2))),
                b1.poll(0.0),
            ),
        )
        # The rogue peer holds a certificate of the team's CA, so it connects; it is not a
        # member, so nothing it publishes on the team's keys is delivered.
        for _ in range(40):
            si.put(key, b"from the rogue peer")
            si.put(keys.act_key(TEAM, 1), b"from the rogue peer")
            sr.put(f"{keys.PREFIX}/{TEAM}/probe", b"from robot 0")
            time.sleep(0.02)
        assert wait_until(lambda: b"from robot 0" in got, 5.0)
        time.sleep(0.3)
        with lock:
            assert b"from the rogue peer" not in got
            assert got.count(b"from robot 0") == 40
        assert "malformed" not in b1.stats.dropped, b1.stats.as_dict()
    finally:
        for bus in (b0, b1):
            bus.close()
        sub.undeclare()
        for s in (si, sr, sw):
            close_session(s, LOG)


def test_the_rogue_peer_is_refused_by_access_control_not_by_chance(tmp_path: Path, ca) -> None:
    """The control: the same rogue peer, against a world without the access-control
    block, is delivered."""
    authority, ca_pem = ca
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    world = member_config(tmp_path, ca_pem, issue(authority, "world.alpha"), "world", [ep], [])
    rogue = member_config(tmp_path, ca_pem, issue(authority, "intruder.alpha"), "rogue", [], [ep])
    sw, si = open_session(without_acl(world)), open_session(without_acl(rogue))
    got: list[bytes] = []
    sub = sw.declare_subscriber(f"{keys.PREFIX}/{TEAM}/**", lambda s: got.append(b"x"))
    try:
        assert wait_until(
            lambda: bool(got), 10.0, every=lambda: si.put(keys.state_key(TEAM, 0), b"rogue")
        )
    finally:
        sub.undeclare()
        close_session(si, LOG)
        close_session(sw, LOG)


def test_a_peer_without_a_certificate_of_the_team_cannot_connect(tmp_path: Path, ca) -> None:
    authority, ca_pem = ca
    port = free_tcp_port()
    ep = f"tls/127.0.0.1:{port}"
    world = member_config(tmp_path, ca_pem, issue(authority, "world.alpha"), "world", [ep], [])
    other = trustme.CA()  # another CA: its certificates prove nothing to the team
    other_pem = tmp_path / "other-ca.pem"
    other.cert_pem.write_to_path(str(other_pem))
    stranger = member_config(tmp_path, other_pem, issue(other, "robot-0.alpha"), "x", [], [ep])
    sw = open_session(world)
    got: list[bytes] = []
    sub = sw.declare_subscriber(f"{keys.PREFIX}/{TEAM}/**", lambda s: got.append(b"x"))
    try:
        try:
            si = open_session(stranger)
        except Exception:  # Zenoh may refuse to open a session whose only link failed
            si = None
        if si is not None:
            for _ in range(50):
                si.put(keys.state_key(TEAM, 0), b"stranger")
                time.sleep(0.02)
            close_session(si, LOG)
        assert not got
    finally:
        sub.undeclare()
        close_session(sw, LOG)
