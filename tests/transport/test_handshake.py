"""Which start of a teammate is live: the announcement handshake, without a network."""

from __future__ import annotations

from coopnav.transport.handshake import (
    ECHOED_LIVES,
    MAX_SEQ_RATE_HZ,
    SEQ_SLACK,
    Handshake,
    HelloMessage,
)
from coopnav.transport.world_messages import decode_world, encode_world


def exchange(a: Handshake, b: Handshake, seq_a: int = 0, seq_b: int = 0) -> list[object]:
    """One announcement each way, through the wire encoding; the events they caused."""
    ha = decode_world(encode_world(a.hello(seq_a)), HelloMessage)
    ev_b = b.on_hello(ha)
    hb = decode_world(encode_world(b.hello(seq_b)), HelloMessage)
    ev_a = a.on_hello(hb)
    ha = decode_world(encode_world(a.hello(seq_a)), HelloMessage)
    ev_b2 = b.on_hello(ha)
    return [ev_b, ev_a, ev_b2]


def test_two_robots_verify_each_other_in_three_announcements() -> None:
    a, b = Handshake("t", 0, 111), Handshake("t", 1, 222)
    assert b.admit(0, 111, 1) == "unverified"
    # b cannot verify a from a's first announcement: it does not echo b yet.
    assert exchange(a, b, seq_a=40) == [None, "verified", "verified"]
    assert b.verified == {0: (111, 40)} and a.verified == {1: (222, 0)}
    assert b.admit(0, 111, 41) is None
    assert b.admit(0, 111, 39) == "replayed"  # below what a announced
    assert b.admit(0, 999, 41) == "unverified"  # another start, never announced


def test_a_captured_announcement_of_an_earlier_start_proves_nothing() -> None:
    b = Handshake("t", 1, 222)
    old = Handshake("t", 0, 111)
    exchange(old, b)
    captured = old.hello(0)  # echoes b's challenge 0
    # Robot 0 restarts: its new start is verified, and b raises its challenge.
    new = Handshake("t", 0, 333)
    assert exchange(new, b) == [None, "verified", "restart"]
    assert b.verified[0][0] == 333 and b.challenge == 1
    # The earlier start's announcement, sent again, echoes challenge 0: ignored.
    assert b.on_hello(captured) is None
    assert b.verified[0][0] == 333
    assert b.admit(0, 111, 10**6) == "unverified"
    # Its bye, sent again, is not the live start's: ignored too.
    assert b.on_hello(old.hello(0, bye=True)) is None
    assert 0 in b.verified
    # The live start's bye is a departure.
    assert b.on_hello(new.hello(0, bye=True)) == "bye"
    assert 0 not in b.verified


def test_a_forged_bigger_number_is_not_a_restart() -> None:
    a, b = Handshake("t", 0, 5), Handshake("t", 1, 6)
    exchange(a, b)
    # A message of a larger incarnation than the live one, with no announcement.
    assert b.admit(0, 2**62, 1) == "unverified"
    # An announcement of it that does not echo b's current challenge.
    forged = HelloMessage(team="t", robot_id=0, incarnation=2**62, challenge=0, seq=0)
    assert b.on_hello(forged) is None
    assert b.verified[0][0] == 5


def test_echoes_stay_bounded_and_keep_the_verified_start() -> None:
    b = Handshake("t", 1, 6)
    live = Handshake("t", 0, 5)
    exchange(live, b)
    for inc in range(100, 120):  # announcements of many other starts of robot 0
        b.on_hello(HelloMessage(team="t", robot_id=0, incarnation=inc, challenge=0, seq=0))
    lives = [(e.robot_id, e.incarnation) for e in b.hello(0).echo]
    assert len(lives) == ECHOED_LIVES
    assert (0, 5) in lives  # the live start is still echoed, so it stays verifiable
    assert b.on_hello(live.hello(0)) is None and b.verified[0][0] == 5


def test_other_teams_and_own_announcements_are_ignored() -> None:
    b = Handshake("t", 1, 6)
    assert b.on_hello(HelloMessage(team="u", robot_id=0, incarnation=1, challenge=0, seq=0)) is None
    assert b.on_hello(b.hello(0)) is None
    assert b.hello(0).echo == []


def test_a_number_further_ahead_than_the_sender_could_count_is_implausible() -> None:
    now = [100.0]
    a = Handshake("t", 0, 5)
    b = Handshake("t", 1, 6, clock=lambda: now[0])
    exchange(a, b, seq_a=50)
    # Numbers the sender may have reached since it announced 50: taken.
    assert b.admit(0, 5, 51) is None and b.admit(0, 5, 50 + SEQ_SLACK) is None
    # A forger's huge number (it would shut the live sender's messages out as older).
    assert b.admit(0, 5, 2**40) == "implausible"
    assert b.admit(0, 5, 51 + SEQ_SLACK) == "implausible"
    # Time on the receiver's own clock widens the bound; a new announcement moves it.
    now[0] += 2.0
    assert b.admit(0, 5, 50 + SEQ_SLACK + int(MAX_SEQ_RATE_HZ)) is None
    assert b.admit(0, 5, 10**6) == "implausible"
    exchange(a, b, seq_a=10**6)
    assert b.admit(0, 5, 10**6 + 1) is None
