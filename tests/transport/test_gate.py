"""The cheap checks every receiver runs before decoding (coopnav.transport.gate)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from coopnav.core.types import NeighbourState
from coopnav.transport.auth import TeamKey, seal
from coopnav.transport.gate import Gate, int_after, negotiation_prefix, world_prefix
from coopnav.transport.messages import Envelope

KEY = TeamKey(b"k" * 32)
K0 = "coopnav/v2/t/robot/0/state"


def good(team: str = "t", inc: int = 7, seq: int = 3) -> bytes:
    return Envelope(team, inc, seq, 0.0, NeighbourState(0, 0.1, None), (0.0, 0.0)).encode()


def test_each_check_in_order_with_its_reason() -> None:
    now = [0.0]
    g = Gate(None, 1024, negotiation_prefix(3, "t"), rate_hz=10.0, burst=2, clock=lambda: now[0])
    assert g.admit(K0, good()) == good()
    assert g.admit(K0, b"x" * 2000) is None  # oversized, before anything else
    assert g.admit(K0, b"{not json") is None
    assert g.admit(K0, good().replace(b'"v":3', b'"v":2')) is None
    assert g.admit(K0, good(team="u")) is None
    spaced = good().replace(b'{"v":3,', b'{"v": 3, ')  # not the canonical encoding
    assert g.admit(K0, spaced) is None
    assert g.take() == {"oversized": 1, "malformed": 2, "wrong_version": 1, "foreign_team": 1}
    assert g.take() == {}  # taken once


def test_a_key_is_checked_before_the_fields_and_the_rate() -> None:
    seen = []
    g = Gate(KEY, 1024, negotiation_prefix(3, "t"),
             refuse=lambda k, d: seen.append(d) or None)  # fmt: skip
    assert g.admit(K0, good()) is None  # no tag
    assert g.admit(K0, seal(TeamKey(b"w" * 32), K0, good())) is None  # another key's tag
    assert g.admit(K0, seal(KEY, K0, good())) == good()
    assert g.counts() == {"unauthenticated": 2} and seen == [good()]  # refuse saw one


def test_refused_payloads_spend_no_rate_and_the_rate_holds_per_key() -> None:
    now = [0.0]
    g = Gate(None, 1024, negotiation_prefix(3, "t"), rate_hz=10.0, burst=2,
             refuse=lambda k, d: "unverified" if b'"incarnation":9' in d else None,
             clock=lambda: now[0])  # fmt: skip
    for _ in range(100):  # a flood the receiver's own check refuses
        assert g.admit(K0, good(inc=9)) is None
    assert g.admit(K0, good()) is not None and g.admit(K0, good()) is not None  # the burst
    assert g.admit(K0, good()) is None  # rate_limited
    assert g.admit("coopnav/v2/t/robot/1/state", good()) is not None  # another key's own
    now[0] += 0.1  # one token back at 10 a second
    assert g.admit(K0, good()) is not None and g.admit(K0, good()) is None
    assert g.take() == {"unverified": 100, "rate_limited": 2}


def test_fields_are_read_in_place() -> None:
    data = good(inc=123456789, seq=42)
    at = len(negotiation_prefix(3, "t"))
    assert int_after(data, b'"incarnation":', at) == 123456789
    assert int_after(data, b',"seq":', at) == 42
    assert int_after(data, b',"nope":', at) is None
    assert int_after(b'"x":-1', b'"x":') is None  # not a non-negative integer
    assert world_prefix(2, "t") == b'{"v":2,"team":"t",'


@given(st.binary(max_size=3000), st.text(max_size=60))
def test_nothing_a_sender_puts_in_a_payload_raises(payload: bytes, key_expr: str) -> None:
    for key in (None, KEY):
        g = Gate(key, 1024, negotiation_prefix(3, "t"))
        out = g.admit(key_expr, payload)
        assert out is None or isinstance(out, bytes)
