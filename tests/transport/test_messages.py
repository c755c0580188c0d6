import dataclasses
import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coopnav.core import MotionState, NeighbourState
from coopnav.transport.messages import (
    MAX_MESSAGE_BYTES,
    MAX_POSITION_M,
    Envelope,
    MessageError,
    decode,
)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
coordinate = st.floats(min_value=-MAX_POSITION_M, max_value=MAX_POSITION_M)


@given(
    theta=st.floats(min_value=-3.14, max_value=3.14),
    d=st.none() | st.floats(0.0, 100.0),
    state=st.sampled_from(list(MotionState)),
    seq=st.integers(0, 2**40),
    t=finite,
    hops=st.none() | st.integers(0, 64),
    pos=st.none() | st.tuples(coordinate, coordinate),
    escape=st.none()
    | st.tuples(st.integers(0, 2**40), st.integers(0, 1023), st.sampled_from([-1, 1]), finite),
)
def test_roundtrip(theta, d, state, seq, t, hops, pos, escape):
    backing = state is MotionState.BACKTRACK
    ns = NeighbourState(
        3,
        theta,
        d,
        state,
        backtrack_remaining_s=0.75 if backing else 0.0,
        backtrack_dir=1,
        episode_gen=seq % 1000,
        episode_origin=5 if backing else None,
        informed=True,
        avoid_hops=hops,
    )
    if escape is not None:  # an escape episode (coopnav.core.escape): all four fields
        gen, origin, side, remaining = escape
        ns = dataclasses.replace(
            ns,
            escape_gen=gen,
            escape_origin=origin,
            escape_side=side,
            escape_remaining_s=min(abs(remaining), 3600.0),
        )
    e = Envelope("team-a", 77, seq, t, ns, pos)
    assert decode(e.encode()) == e
    # The wire message: the version, then the envelope; unset options left out.
    wire = json.loads(e.encode())
    assert set(wire) == {"v", "msg"} and wire["v"] == 3
    state_fields = dataclasses.asdict(ns) | {"state": state.value}
    unset = {"backtrack_remaining_s": 0.0}
    expect = {
        k: v for k, v in state_fields.items() if v is not None and unset.get(k, object()) != v
    }
    if escape is None:  # no episode yet: none of its fields on the wire
        for k in ("escape_gen", "escape_side", "escape_remaining_s"):
            del expect[k]
    assert wire["msg"]["state"] == expect
    assert wire["msg"].get("position_m") == (list(pos) if pos is not None else None)


def _wire(**state: object) -> bytes:
    st = {"robot_id": 0, "theta_social_rad": 0.0} | state
    msg = {"team": "t", "incarnation": 1, "seq": 1, "t_s": 0.0, "state": st}
    return json.dumps({"v": 3, "msg": msg}).encode()


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"not json", "malformed"),
        (_wire().replace(b'"v": 3', b'"v": 1'), "wrong_version"),  # absolute end times
        (_wire().replace(b'"v": 3', b'"v": 2'), "wrong_version"),  # unbounded positions
        (_wire().replace(b'{"v": 3, ', b"{"), "wrong_version"),  # no version at all
        (_wire(theta_social_rad=float("nan")), "non_finite"),
        (_wire(backtrack_remaining_s=float("inf")), "non_finite"),
        (_wire(backtrack_remaining_s=-0.5), "malformed"),
        (_wire(backtrack_remaining_s=61.0), "malformed"),
        (_wire(backtrack_until_s=12.5), "malformed"),  # version 1's field
        (_wire(episode_gen=-1), "malformed"),
        (_wire(d_obs_m=-1), "malformed"),
        (_wire(state="dance"), "malformed"),
        (_wire(backtrack_dir=0), "malformed"),
        (_wire(robot_id=1024), "malformed"),
        (_wire(extra=1), "malformed"),  # unknown fields are rejected
        (_wire().replace(b'"team": "t"', b'"team": "a b"'), "malformed"),
        (_wire().replace(b'"seq": 1', b'"seq": -1'), "malformed"),
        (b'{"v": 3, "msg": [1, 2]}', "malformed"),
        # A finite but absurd position: the sender would be out of everyone's range.
        (_wire().replace(b'"t_s": 0.0', b'"t_s": 0.0, "position_m": [1e308, 0.0]'), "malformed"),
        (_wire().replace(b'"t_s": 0.0', b'"t_s": 0.0, "position_m": [0.0, -10001.0]'), "malformed"),
        (b"x" * (MAX_MESSAGE_BYTES + 1), "oversized"),
    ],
)
def test_bad_messages_have_a_reason(payload, reason):
    with pytest.raises(MessageError) as exc:
        decode(payload)
    assert exc.value.reason == reason


def test_encoding_is_compact_json():
    data = Envelope("t", 2, 3, 0.5, NeighbourState(1, 0.25), (1.0, 2.0)).encode()
    assert json.loads(data)["msg"]["state"]["theta_social_rad"] == 0.25
    assert b" " not in data


def test_an_oversized_envelope_is_not_encoded():
    long = Envelope("t" * 2000, 2, 3, 0.5, NeighbourState(1, 0.25))
    with pytest.raises(MessageError) as exc:
        long.encode()
    assert exc.value.reason == "oversized"


def test_the_intruders_forged_message_is_well_formed():
    # The multi-process tests' intruder must send messages a robot would take but
    # for the team key; a malformed one would prove nothing.
    from tests.multiproc import intruder

    env = decode(intruder.message("t", 1))
    assert env.robot_id == 1 and env.seq == intruder.FORGED_SEQ
    assert env.state.theta_social_rad == intruder.FORGED_THETA


def test_tick_facts_are_the_reports_fields_and_values():
    """A batch run records a tick's ``TickFacts``; the world server records the
    ``TickReport`` an agent sent: the same fields, in the same order, with the same
    values for the same tick (a non-finite heading error is recorded as none)."""
    from coopnav.core.types import ControlOutput, DriveCommand, LightReading, ObstacleEstimate
    from coopnav.transport.world_messages import HeardWire, TickFacts, TickReport

    assert TickFacts._fields == tuple(TickReport.model_fields)
    heard = [
        Envelope("t", 1, 7, 0.5, NeighbourState(4, 0.25, 1.5, MotionState.BACKTRACK), (1.0, 2.0)),
        Envelope("t", 1, 9, 0.5, NeighbourState(5, -0.5, None, MotionState.FORWARD), None),
    ]
    state = NeighbourState(2, 0.1, 0.8, MotionState.FORWARD, backtrack_dir=1)
    out = ControlOutput(
        theta_social_rad=0.1,
        state=MotionState.FORWARD,
        command=DriveCommand(0.2, 3.0),
        message=state,
        heading_error_rad=float("nan"),
        goal_bearing_rad=None,
        obstacle=ObstacleEstimate(0.3, 0.8, 0.5, False),
        escape_side=-1,
        escape_for_s=2.5,
    )
    facts = TickFacts.of(out, LightReading(0.7), heard)
    report = TickReport.of(out, LightReading(0.7), heard)
    assert facts.heading_error_rad is None and facts.backtrack_dir == 1
    assert facts.d_obs_m == 0.8 and facts.theta_obs_rad == 0.3 and facts.light_bearing_rad == 0.7
    assert [(h.sender, h.seq, h.state) for h in facts.heard] == [
        (4, 7, MotionState.BACKTRACK),
        (5, 9, MotionState.FORWARD),
    ]
    values = facts._asdict()
    assert [HeardWire(**h._asdict()) for h in values.pop("heard")] == report.heard
    assert values == report.model_dump(exclude={"heard"})
    # The values are valid on the wire: the report validates as sent.
    assert TickReport.model_validate(report.model_dump()) == report
