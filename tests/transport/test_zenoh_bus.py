"""The Zenoh bus with real sessions in this process, on loopback, multicast off."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from coopnav.core import NeighbourState
from coopnav.transport import keys
from coopnav.transport.auth import TeamKey, TeamKeyError, seal, unseal
from coopnav.transport.bus import BusConfig, BusStats, NeighbourSelector
from coopnav.transport.messages import Envelope
from coopnav.transport.zenoh_bus import ZenohBus
from coopnav.transport.zenoh_session import ZenohConfigError, loopback_config_text, open_session
from tests.multiproc.team import free_port

KEY = TeamKey(b"k" * 32)


def env(rid: int, seq: int, t: float = 0.0, inc: int = 1, team: str = "t") -> Envelope:
    return Envelope(team, inc, seq, t, NeighbourState(rid, 0.25, 1.0), (float(rid), 0.0))


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[tuple[object, object]]:
    port = free_port()
    (tmp_path / "a.json5").write_text(loopback_config_text(port, []))
    (tmp_path / "b.json5").write_text(loopback_config_text(0, [port]))
    a = open_session(tmp_path / "a.json5")
    b = open_session(tmp_path / "b.json5")
    yield a, b
    a.close()
    b.close()


def wait_until(condition, timeout_s: float = 5.0, every=None) -> bool:
    """Poll ``condition`` (calling ``every`` before each try) until it holds or the
    deadline passes; whether it held."""
    end = time.monotonic() + timeout_s
    while True:
        if every is not None:
            every()
        if condition():
            return True
        if time.monotonic() > end:
            return False
        time.sleep(0.01)


def wait_heard(bus: ZenohBus, n: int, now_s: float = 0.0, resend=None) -> list[Envelope]:
    got: list[Envelope] = []

    def enough() -> bool:
        got[:] = bus.heard((0.0, 0.0), now_s)
        return len(got) >= n

    wait_until(enough, every=resend)
    return got


def meet(*buses: ZenohBus, timeout_s: float = 10.0) -> None:
    """Announce and take announcements until every bus has verified every other's
    incarnation (``coopnav.transport.handshake``)."""

    def everyone() -> bool:
        return all(
            set(bus.verified()) == {b.robot_id for b in buses if b is not bus} for bus in buses
        )

    def step() -> None:
        for bus in buses:
            bus.announce()
            bus.poll(0.0)

    assert wait_until(everyone, timeout_s, every=step), [bus.verified() for bus in buses]


def wait_route(session, bus: ZenohBus, key_of) -> ZenohBus:
    """Robot 2 on ``session`` meets ``bus`` and publishes a probe until ``bus`` has taken
    it: the sessions have found each other and the bus's subscriptions are in place."""
    probe = ZenohBus(session, "t", 2, 33, BusConfig(beacon_period_s=0.0), key=KEY)
    meet(probe, bus)
    key = key_of("t", 2)
    data = env(2, 1, inc=33).encode()
    assert wait_until(
        lambda: bus.stats.received >= 1,
        every=lambda: (session.put(key, seal(KEY, key, data)), bus.poll(0.0)),
    ), "the sessions did not find each other"
    return probe


def test_two_sessions_negotiate_and_a_bye_is_a_departure(sessions) -> None:
    sa, sb = sessions
    a = ZenohBus(sa, "t", 0, 11, key=KEY)
    b = ZenohBus(sb, "t", 1, 22, key=KEY)
    # Until b has verified a's incarnation, a's messages are not taken. (Sent until one
    # arrives: the sessions may not have found each other yet.)
    assert wait_until(
        lambda: b.stats.dropped["unverified"] > 0,
        every=lambda: (a.publish(env(0, 1, inc=11)), b.poll()),
    )
    assert b.stats.received == 0 and b.heard((0.0, 0.0), 0.0) == []
    meet(a, b)
    assert b.verified() == {0: 11} and a.verified() == {1: 22}
    got = wait_heard(b, 1, resend=lambda: a.publish(env(0, 2, time.monotonic(), inc=11)))
    assert [(m.robot_id, m.seq, m.state.theta_social_rad) for m in got] == [(0, 2, 0.25)]
    assert b.teammates_heard() == 1 and a.teammates_heard() == 0
    a.close()  # says bye: b forgets robot 0 at once
    assert wait_until(lambda: b.heard((0.0, 0.0), 0.0) == [])
    assert b.teammates_heard() == 0  # a departed teammate no longer counts
    assert b.stats.dropped["departed"] == 1 and b.verified() == {}
    b.close()


@pytest.mark.parametrize("beacon_period_s", [0.0, 0.1])
def test_each_bad_sample_is_dropped_under_its_reason(sessions, beacon_period_s) -> None:
    # Without beacons a robot hears every state key; with them, every beacon key.
    sa, sb = sessions
    b = ZenohBus(sb, "t", 1, 22, BusConfig(beacon_period_s=beacon_period_s), key=KEY)
    key_of = keys.beacon_key if beacon_period_s else keys.state_key
    probe = wait_route(sa, b, key_of)
    k0, k2 = key_of("t", 0), key_of("t", 2)
    good = env(0, 5).encode()
    # Robot 2 (the probe, incarnation 33) is verified: its key's messages are decoded.
    probe_next = env(2, 5, inc=33).encode()
    cases = {
        "unauthenticated": (k0, good + b"\0" * 16, False),
        "malformed": (k0, b"{not json", None),
        "wrong_version": (k0, good.replace(b'"v":3', b'"v":2'), None),
        "foreign_team": (k0, env(0, 5, team="u").encode(), None),
        "oversized": (k0, b" " * 5000, False),
        # A cheap check: well formed and signed, from no announced start (read before
        # any decoding).
        "unverified": (k0, good, None),
        # Past the cheap checks: decoded, then dropped.
        "non_finite": (k2, probe_next.replace(b'"t_s":0.0', b'"t_s":1e999'), None),
        "key_mismatch": (k2, env(0, 6, inc=33).encode(), None),
    }
    for reason, (key_expr, data, sign) in cases.items():
        sa.put(key_expr, seal(KEY, key_expr, data) if sign is None else data)
        wait_until(lambda: b.stats.dropped[reason] > 0, every=b.poll)  # noqa: B023
        assert b.stats.dropped[reason] == 1, (reason, b.stats.as_dict())
    # Only the probe was taken.
    assert [m.robot_id for m in b.heard((0.0, 0.0), 0.0)] == [2] and b.stats.received == 1
    b.close()
    probe.close()


def test_accept_checks_without_a_network(sessions) -> None:
    _, sb = sessions
    b = ZenohBus(sb, "t", 1, 22)  # no team key: unsigned messages are accepted
    k0 = keys.state_key("t", 0)
    good = env(0, 5).encode()
    # Robot 0's start is not verified: dropped before any decoding.
    assert b.accept(k0, good) is None
    b._handshake.verified[0] = (1, 3)  # as its announcement would: incarnation 1, seq 3 on
    assert b.accept(k0, good) is not None
    assert b.accept(k0, env(0, 2).encode()) is None  # numbered below what it announced
    assert b.accept(k0, env(0, 6, inc=2).encode()) is None  # another start
    assert b.accept(keys.state_key("t", 1), good) is None  # our own key: ignored
    # The start and the number are read at their places in the canonical encoding: the
    # same fields in another order, or a number that is not one, go no further.
    newer = env(0, 7).encode()
    assert b'"incarnation":1,"seq":7,"t_s":0.0,' in newer
    assert b.accept(k0, newer.replace(b'"seq":7,"t_s":0.0', b'"t_s":0.0,"seq":7')) is None
    assert b.accept(k0, newer.replace(b'"seq":7', b'"seq":-7')) is None
    b.poll(0.0)
    assert dict(b.stats.dropped) == {"unverified": 2, "replayed": 1, "malformed": 2}, (
        b.stats.as_dict()
    )
    assert b.stats.received == 1
    b.close()


@pytest.mark.parametrize(("rate_hz", "taken"), [(1000.0, 200), (3000.0, 600)])
def test_a_keys_burst_is_a_fifth_of_a_second_at_its_rate(sessions, rate_hz, taken) -> None:
    """What a stalled receiver's queue delivers at once: a teammate negotiating three
    rounds a period (rate limit 3000/s for its agent) may send three times the default's
    burst without one message rate limited."""
    _, sb = sessions
    b = ZenohBus(sb, "t", 1, 22, cfg=BusConfig(rate_limit_hz=rate_hz))
    b._handshake.verified[0] = (1, 1)
    k0 = keys.state_key("t", 0)
    frozen = b._state_gate._clock()
    b._state_gate._clock = lambda: frozen  # all at one instant: no refill
    accepted = sum(b.accept(k0, env(0, 1 + i).encode()) is not None for i in range(700))
    assert accepted == taken and b._state_gate.dropped["rate_limited"] == 700 - taken
    b.close()


def test_selector_orders_one_start_and_forgets_departed_robots() -> None:
    stats = BusStats()
    sel = NeighbourSelector(9, "t", BusConfig(), stats)
    assert sel.offer(env(0, 5, inc=100), 0.0)
    assert not sel.offer(env(0, 5, inc=100), 0.0)  # same message again
    assert not sel.offer(env(0, 4, inc=100), 0.0)  # an older one of the same start
    # Another start is taken as a restart, numbered from 1 again (over Zenoh only the
    # start its announcement proved live gets this far).
    assert sel.offer(env(0, 1, inc=50), 0.0)
    assert not sel.offer(env(0, 3, team="u", inc=300), 0.0)
    assert dict(stats.dropped) == {"out_of_order": 2, "foreign_team": 1}
    sel.depart(0, 100)  # an earlier start's bye does not drop the current one
    assert 0 in sel.latest
    sel.depart(0, 50)
    assert 0 not in sel.latest and stats.dropped["departed"] == 1


def test_a_beacon_overtaking_the_state_message_is_not_a_drop() -> None:
    """A robot's state key and its beacons are two streams with no order between them:
    an older message on one after a newer one on the other is ignored, not dropped."""
    stats = BusStats()
    sel = NeighbourSelector(9, "t", BusConfig(), stats)
    sel.copies = True
    assert sel.offer(env(0, 6), 0.0, copy=True)  # the beacon of seq 6 comes first
    assert not sel.offer(env(0, 5), 0.0)  # then the state message of seq 5: superseded
    assert not sel.offer(env(0, 6), 0.0)  # and seq 6's own copy on the state key
    assert sel.offer(env(0, 7), 0.0)
    assert not sel.offer(env(0, 7), 0.0, copy=True)
    assert dict(stats.dropped) == {}
    assert not sel.offer(env(0, 4), 0.0)  # older on the same path as the latest: out of order
    assert dict(stats.dropped) == {"out_of_order": 1}


def test_team_key_signs_key_and_payload(tmp_path: Path) -> None:
    tag = KEY.sign("a/b", b"x")
    assert KEY.verify("a/b", b"x", tag)
    assert not KEY.verify("a/c", b"x", tag)  # bound to the key expression
    assert not KEY.verify("a/b", b"y", tag)
    assert not KEY.verify("a/b", b"x", None)
    assert not TeamKey(b"j" * 32).verify("a/b", b"x", tag)
    assert unseal(KEY, "a/b", seal(KEY, "a/b", b"msg")) == b"msg"
    assert unseal(KEY, "a/b", b"msg") is None  # too short to carry a tag
    assert unseal(None, "a/b", b"msg") == b"msg"
    f = tmp_path / "team.key"
    f.write_text("short\n")
    with pytest.raises(TeamKeyError, match=r"team\.key: a team key needs at least 16 bytes"):
        TeamKey.from_file(f)
    with pytest.raises(TeamKeyError, match="cannot read team key"):
        TeamKey.from_file(tmp_path / "missing.key")
    f.write_text("0123456789abcdef0123456789abcdef\n")
    assert TeamKey.from_file(f).verify(
        "a/b", b"x", TeamKey(f.read_bytes().strip()).sign("a/b", b"x")
    )


def test_zenoh_configuration_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ZenohConfigError, match="not found"):
        open_session(tmp_path / "nope.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{mode: 3")
    with pytest.raises(ZenohConfigError, match=r"bad\.json5: invalid Zenoh configuration"):
        open_session(bad)


def test_key_space_parsing() -> None:
    assert keys.robot_id_of(keys.state_key("t", 7)) == 7
    assert keys.robot_id_of("coopnav/v1/t/robot/x/state") is None
    assert keys.presence_of(keys.agent_presence_key("t", 3, 99)) == (3, 99)
    assert keys.presence_of(keys.world_presence_key("t")) is None


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).parents[2] / "configs/zenoh").glob("*.json5"))
)
def test_shipped_zenoh_configurations_load(path: Path) -> None:
    from coopnav.transport.zenoh_session import make_config

    conf = make_config(path)
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 2000


def test_full_rate_messages_come_only_from_the_robots_a_bus_may_use(tmp_path: Path) -> None:
    # Robots at x = 0, 1, 2 and 6 m; range 3 m, one neighbour. Robot 0 uses robot 1,
    # keeps robot 2 (the next nearest in range) at full rate too, and hears robot 3
    # only by its beacons.
    port = free_port()
    confs = []
    for k in range(4):
        c = tmp_path / f"s{k}.json5"
        c.write_text(loopback_config_text(port if k == 0 else 0, [] if k == 0 else [port]))
        confs.append(c)
    sessions = [open_session(c) for c in confs]
    cfg = BusConfig(comm_range_m=3.0, max_neighbours=1, beacon_period_s=0.1)
    got: dict[int, int] = {}

    def count(e: Envelope) -> None:
        got[e.robot_id] = got.get(e.robot_id, 0) + 1

    buses = [
        ZenohBus(s, "t", k, 1, cfg, KEY, listener=count if k == 0 else None)
        for k, s in enumerate(sessions)
    ]
    x_m = [0.0, 1.0, 2.0, 6.0]
    try:
        used: list[list[int]] = []

        def tick(seq: int) -> None:
            t = seq / 60.0
            for k, bus in enumerate(buses):
                bus.publish(Envelope("t", 1, seq, t, NeighbourState(k, 0.1, None), (x_m[k], 0.0)))
            used.append([m.robot_id for m in buses[0].heard((0.0, 0.0), t)])
            for bus in buses[1:]:
                bus.poll(t)  # take the others' announcements
            time.sleep(1.0 / 60.0)

        # Until robot 0 hears all three others (the sessions have found each other).
        warmup = iter(range(1, 10**6))
        assert wait_until(lambda: buses[0].teammates_heard() == 3, every=lambda: tick(next(warmup)))
        first = next(warmup)
        got.clear()
        for seq in range(first, first + 120):
            tick(seq)
        assert buses[0].subscribed() == [1, 2]
        assert used[-1] == [1]
        beacons_of_3 = 2.0 / 0.1 + 1  # 2 s of ticks, one beacon per 0.1 s at most
        assert 0 < got.get(3, 0) <= beacons_of_3, got
        assert got[1] > 90, got  # nearly every one of robot 1's 120 messages (+ beacons)
        # Robot 1 moves out of range: robot 0 uses robot 2 and lets robot 1's messages go.
        x_m[1] = 10.0
        for seq in range(first + 120, first + 180):
            tick(seq)
        assert buses[0].subscribed() == [2]
        assert used[-1] == [2]
    finally:
        for bus in buses:
            bus.close()
        for s in sessions:
            s.close()


def test_beacons_must_come_more_often_than_neighbours_go_stale() -> None:
    with pytest.raises(ValueError, match="beacon_period_s"):
        BusConfig(beacon_period_s=0.5, stale_after_s=0.5)


def test_a_listener_answers_on_arrival_without_the_agents_thread(sessions) -> None:
    """An echo: b's listener publishes from Zenoh's thread as each ping arrives (the bus
    calls it outside its lock), and a's listener sees each pong; neither bus's own thread
    polls, and nothing is queued for one."""
    sa, sb = sessions
    got: list[Envelope] = []
    a = ZenohBus(sa, "t", 0, 11, BusConfig(beacon_period_s=0.0), KEY, listener=got.append)
    b: ZenohBus

    def echo(m: Envelope) -> None:
        b.publish(env(1, m.seq, inc=22))

    b = ZenohBus(sb, "t", 1, 22, BusConfig(beacon_period_s=0.0), KEY, listener=echo)
    meet(a, b)
    for seq in range(1, 6):
        a.publish(env(0, seq, inc=11))
        assert wait_until(lambda s=seq: bool(got) and got[-1].seq == s, 2.0), f"pong {seq} lost"
    assert [m.seq for m in got] == [1, 2, 3, 4, 5]
    assert not a.wait(0.05) and not b.wait(0.0)  # decoded on arrival, not queued
    assert b.stats.received == 5 and not b.stats.dropped
    a.close()
    b.close()


def test_beyond_its_decode_budget_a_listeners_bus_queues_and_wakes_its_thread(sessions) -> None:
    """On arrival a bus decodes at most ``decode_budget`` messages between two polls; the
    rest wait in its queue (``wait`` returns), and the poll decodes only what is left of
    the tick's budget: a flood costs the listener's bus no more than a poll would."""
    sa, sb = sessions
    seen: list[int] = []
    a = ZenohBus(sa, "t", 0, 11, BusConfig(beacon_period_s=0.0), KEY)
    cfg = BusConfig(beacon_period_s=0.0, decode_budget=3)
    b = ZenohBus(sb, "t", 1, 22, cfg, KEY, listener=lambda m: seen.append(m.seq))
    meet(a, b)
    b.poll(0.0)  # a new tick: the whole budget
    for seq in range(1, 9):
        a.publish(env(0, seq, inc=11))
    assert b.wait(2.0), "what came beyond the budget was not queued"
    assert wait_until(lambda: len(seen) == 3, 2.0)
    assert wait_until(lambda: b.queued() == 5, 5.0), b.queued()  # the rest, queued
    assert seen == [1, 2, 3]
    b.poll(0.0)  # the tick's budget is spent: the queued five are dropped, counted
    assert seen == [1, 2, 3] and b.stats.dropped["over_budget"] == 5
    a.publish(env(0, 9, inc=11))  # the next tick decodes on arrival again
    assert wait_until(lambda: seen[-1] == 9, 2.0)
    a.close()
    b.close()


def test_a_relay_round_waits_for_the_neighbours_next_message_and_no_longer(sessions) -> None:
    # negotiation.rounds: between two rounds an agent waits until each neighbour it heard
    # has sent its next message; a silent one costs the wait, not the period.
    sa, sb = sessions
    a = ZenohBus(sa, "t", 0, 11, BusConfig(beacon_period_s=0.0), key=KEY)
    b = ZenohBus(sb, "t", 1, 22, BusConfig(beacon_period_s=0.0), key=KEY)
    meet(a, b)
    heard = wait_heard(b, 1, resend=lambda: a.publish(env(0, 1, inc=11)))
    assert [m.seq for m in heard] == [1]
    t0 = time.monotonic()
    assert not b.await_round(heard, 0.2)  # robot 0 says nothing more
    assert time.monotonic() - t0 >= 0.2
    threading.Timer(0.05, lambda: a.publish(env(0, 2, inc=11))).start()
    t0 = time.monotonic()
    assert b.await_round(heard, 5.0)  # returns once seq 2 is in, well before 5 s
    assert time.monotonic() - t0 < 2.0
    assert [m.seq for m in b.heard((0.0, 0.0), 0.0)] == [2]
    assert b.await_round([], 1.0)  # nobody to wait for
    a.close()
    b.close()
