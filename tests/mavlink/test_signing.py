"""MAVLink 2 signing: forged, unsigned and replayed packets are refused and counted, and a
forged packet with a far-future timestamp does not lock the real sender out (it does with
pymavlink's own check). Real packets over UDP on loopback."""

from __future__ import annotations

import os
import time

import pytest

from coopnav.hal.mavlink import contract as c
from tests.mavlink.link import free_udp_port

M = c.M
KEY = os.urandom(32)


class Pair:
    """A receiver (udpin) and a sender (udpout) on one loopback port."""

    def __init__(self, harden: bool) -> None:
        port = free_udp_port()
        self.rx = c.open_connection(f"udpin:127.0.0.1:{port}", source_system=1, source_component=1)
        self.tx = c.open_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=191
        )
        self.counters = c.SigningCounters()
        if harden:
            c.harden_signing(self.rx, KEY, self.counters)
        else:  # pymavlink as it comes
            self.rx.setup_signing(KEY, sign_outgoing=True)
        self.tx.setup_signing(KEY, sign_outgoing=True)

    def send(self, z: int, encoder: object | None = None) -> bytes:
        """A MANUAL_CONTROL packed by the real sender (signed, its timestamp advancing) or
        by ``encoder``; the bytes sent."""
        buf = M.MAVLink_manual_control_message(1, 0, 0, z, 0, 0).pack(encoder or self.tx.mav)
        self.tx.write(buf)
        return buf

    def received(self, wait_s: float = 0.3) -> list[int]:
        """The z of every MANUAL_CONTROL the receiver accepted."""
        out, end = [], time.monotonic() + wait_s
        while time.monotonic() < end:
            msg = self.rx.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() == "MANUAL_CONTROL":
                out.append(msg.z)
        return out

    def close(self) -> None:
        self.rx.close()
        self.tx.close()


def encoder(key: bytes | None, timestamp: int = 0, link_id: int = 0) -> object:
    """Another sender with the real one's system id (and, as an attacker copies it from a
    captured packet, its link id): unsigned, or signed with ``key``."""
    mav = M.MAVLink(None, 255, 191)
    mav.signing.link_id = link_id
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = timestamp or c.signing_now()
    return mav


@pytest.fixture
def pair():
    p = Pair(harden=True)
    yield p
    p.close()


def test_signed_packets_pass_and_forged_unsigned_replayed_are_refused_and_counted(pair):
    pair.send(100)
    assert pair.received() == [100]
    pair.send(200, encoder(os.urandom(32)))
    pair.send(300, encoder(None))
    captured = pair.send(400)
    assert pair.received() == [400]
    pair.tx.write(captured)  # the same bytes again
    pair.tx.write(captured)
    assert pair.received() == []
    n = pair.counters
    assert (n.forged, n.unsigned, n.replayed) == (1, 1, 2)
    assert n.good == 2


def test_a_forged_far_future_timestamp_does_not_lock_the_sender_out(pair):
    pair.send(100)
    assert pair.received() == [100]
    far = c.signing_now() + 50 * 365 * 86400 * 100_000
    pair.send(666, encoder(os.urandom(32), far, pair.tx.mav.signing.link_id))
    pair.send(101)
    pair.send(102)
    assert pair.received() == [101, 102]
    assert pair.counters.forged == 1


def test_pymavlinks_own_check_is_locked_out_by_the_same_packet():
    """The flaw the hardened check closes, shown on pymavlink as it comes."""
    p = Pair(harden=False)
    try:
        p.send(100)
        assert p.received() == [100]
        far = c.signing_now() + 50 * 365 * 86400 * 100_000
        p.send(666, encoder(os.urandom(32), far, p.tx.mav.signing.link_id))
        p.send(101)
        p.send(102)
        assert p.received() == []  # the real sender's packets are now "old"
    finally:
        p.close()
