import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopnav.core import MotionState, NeighbourState
from coopnav.transport.messages import (
    MAX_MESSAGE_BYTES,
    Envelope,
    MessageError,
    NegotiationMessage,
    decode,
)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(
    theta=st.floats(min_value=-3.14, max_value=3.14),
    d=st.none() | st.floats(0.0, 100.0),
    state=st.sampled_from(list(MotionState)),
    seq=st.integers(0, 2**40),
    t=finite,
    hops=st.none() | st.integers(0, 64),
    pos=st.none() | st.tuples(finite, finite),
)
def test_roundtrip(theta, d, state, seq, t, hops, pos):
    ns = NeighbourState(
        3, theta, d, state, 12.5 if state is MotionState.BACKTRACK else -math.inf, 1, True, hops
    )
    e = Envelope("team-a", 77, seq, t, ns, pos)
    back = Envelope.from_wire(decode(e.to_wire().encode()))
    assert back == e
    # The direct encoding is the same message (numbers may be spelled differently).
    assert json.loads(e.encode()) == json.loads(e.to_wire().encode())
    assert Envelope.from_wire(decode(e.encode())) == e


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"not json", "malformed"),
        (
            b'{"v": 2, "team": "t", "robot_id": 0, "incarnation": 1, "seq": 1, "t_s": 0,'
            b' "theta_social_rad": 0}',
            "wrong_version",
        ),
        (
            b'{"v": 1, "team": "t", "robot_id": 0, "incarnation": 1, "seq": 1, "t_s": 0,'
            b' "theta_social_rad": NaN}',
            "non_finite",
        ),
        (
            b'{"v": 1, "team": "t", "robot_id": 0, "incarnation": 1, "seq": 1, "t_s": 0,'
            b' "theta_social_rad": 0, "d_obs_m": -1}',
            "malformed",
        ),
        (
            b'{"v": 1, "team": "t", "robot_id": 0, "incarnation": 1, "seq": 1, "t_s": 0,'
            b' "theta_social_rad": 0, "state": "dance"}',
            "malformed",
        ),
        (b"x" * (MAX_MESSAGE_BYTES + 1), "oversized"),
    ],
)
def test_bad_messages_have_a_reason(payload, reason):
    with pytest.raises(MessageError) as exc:
        decode(payload)
    assert exc.value.reason == reason


def test_encoding_is_compact_json():
    m = NegotiationMessage(
        team="t", robot_id=1, incarnation=2, seq=3, t_s=0.5, theta_social_rad=0.25
    )
    data = m.encode()
    assert json.loads(data)["theta_social_rad"] == 0.25
    assert b" " not in data
