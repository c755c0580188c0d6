import math

from hypothesis import given, settings
from hypothesis import strategies as st

from coopnav.core import NeighbourState
from coopnav.transport.bus import BusConfig
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.messages import Envelope


def env(rid, seq, t, pos, team="t"):
    return Envelope(team, 1, seq, t, NeighbourState(rid, 0.1 * rid, None), pos)


def test_range_limit_and_nearest_first():
    net = InMemoryNetwork("t", 5, BusConfig(comm_range_m=2.0, max_neighbours=2))
    eps = [net.endpoint(k) for k in range(5)]
    positions = [(0.0, 0.0), (1.5, 0.0), (0.5, 0.0), (1.0, 0.0), (3.0, 0.0)]
    for k, ep in enumerate(eps):
        ep.publish(env(k, 1, 0.0, positions[k]))
    net.step()
    heard = eps[0].heard(positions[0], 0.0)
    assert [m.robot_id for m in heard] == [2, 3]  # nearest two within 2 m
    heard4 = eps[4].heard(positions[4], 0.0)
    assert [m.robot_id for m in heard4] == [1, 3]  # robot 0 and 2 are beyond 2 m
    # Every teammate that talks is counted, used or not; a silent one is not.
    assert eps[0].teammates_heard() == 4
    eps[3].publish(env(3, 2, 1.0, positions[3]))
    net.step()
    eps[0].heard(positions[0], 1.0)  # the others' messages are now stale
    assert eps[0].teammates_heard() == 1


def test_latency_in_ticks():
    net = InMemoryNetwork("t", 2, latency_ticks=3)
    a, b = net.endpoint(0), net.endpoint(1)
    a.publish(env(0, 1, 0.0, (0.0, 0.0)))
    for k in range(3):
        assert b.heard((0.0, 0.0), 0.0) == [], k
        net.step()
    assert [m.seq for m in b.heard((0.0, 0.0), 0.0)] == [1]


def test_loss_is_seeded_and_counted():
    def run(seed):
        net = InMemoryNetwork("t", 2, loss=0.3, seed=seed)
        a, b = net.endpoint(0), net.endpoint(1)
        got = []
        for k in range(200):
            a.publish(env(0, k + 1, k / 60, (0.0, 0.0)))
            net.step()
            h = b.heard((0.0, 0.0), k / 60)
            got.append(h[0].seq if h else None)
        return got, b.stats.dropped["lost"]

    g1, lost1 = run(5)
    g2, lost2 = run(5)
    g3, _ = run(6)
    assert g1 == g2 and lost1 == lost2
    assert g1 != g3
    assert 30 < lost1 < 90
    # A receiver keeps the last message it did get.
    assert all(x is not None for x in g1[5:])


def test_stale_and_foreign_messages_are_dropped_and_counted():
    net = InMemoryNetwork("t", 3, BusConfig(stale_after_s=0.5))
    a, b = net.endpoint(0), net.endpoint(1)
    a.publish(env(0, 1, 0.0, (0.0, 0.0)))
    net.endpoint(2).publish(env(2, 1, 0.0, (0.0, 0.0), team="other"))
    net.step()
    assert [m.robot_id for m in b.heard((0.0, 0.0), 0.1)] == [0]
    assert b.stats.dropped["foreign_team"] == 1
    assert b.heard((0.0, 0.0), 0.7) == []
    assert b.stats.dropped["stale"] == 1
    assert math.isfinite(b.stats.received)


def test_ring_selection_takes_one_neighbour_on_each_side():
    # Five robots on a circle round (0, 0); robot 0 at angle 0. The two nearest
    # are both counter-clockwise, so "nearest" picks them; "ring" picks one per side.
    import math as m

    angles = [0.0, 0.5, 1.0, -1.6, 3.0]
    pos = [(m.cos(a), m.sin(a)) for a in angles]
    for selection, expected in (("nearest", [1, 2]), ("ring", [1, 3])):
        net = InMemoryNetwork("t", 5, BusConfig(comm_range_m=5.0, selection=selection))
        eps = [net.endpoint(k) for k in range(5)]
        for k, ep in enumerate(eps):
            ep.publish(env(k, 1, 0.0, pos[k]))
        net.step()
        heard = eps[0].heard(pos[0], 0.0, centre_m=(0.0, 0.0))
        assert sorted(x.robot_id for x in heard) == expected, selection


@settings(max_examples=150, deadline=None)
@given(
    points=st.lists(
        st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)) | st.none(),
        min_size=1,
        max_size=12,
    ),
    limit=st.integers(0, 5),
    comm_range=st.floats(0.5, 6.0),
)
def test_ring_selection_is_the_angularly_nearest_each_side_then_the_nearest(
    points, limit, comm_range
):
    """Robot 0 at (1, 0.5), the centre at the origin: it hears ``limit`` robots, the
    angularly nearest in range on each side first, then the nearest others, and they
    come nearest first (ties by id); robots without a position are heard last."""
    me, centre = (1.0, 0.5), (0.0, 0.0)
    n = len(points) + 1
    cfg = BusConfig(comm_range_m=comm_range, max_neighbours=limit, selection="ring")
    net = InMemoryNetwork("t", n, cfg)
    eps = [net.endpoint(k) for k in range(n)]
    for k, pos in enumerate([me, *points]):
        eps[k].publish(env(k, 1, 0.0, pos))
    net.step()
    got = [m.robot_id for m in eps[0].heard(me, 0.0, centre_m=centre)]

    def dist(k):
        p = points[k - 1]
        return math.inf if p is None else math.hypot(p[0] - me[0], p[1] - me[1])

    in_range = sorted(
        (dist(k), k) for k in range(1, n) if points[k - 1] is None or dist(k) <= comm_range
    )
    a0 = math.atan2(me[1], me[0])
    sides = {}
    for d, k in in_range:
        if points[k - 1] is None:
            continue
        da = math.remainder(math.atan2(points[k - 1][1], points[k - 1][0]) - a0, 2 * math.pi)
        side = da > 0.0
        if side not in sides or abs(da) < sides[side][0]:
            sides[side] = (abs(da), (d, k))
    first = sorted(dk for _, dk in sides.values())[:limit]
    rest = [dk for dk in in_range if dk not in first]
    expected = sorted(first + rest[: limit - len(first)])
    assert got == [k for _, k in expected]


def test_jitter_delays_each_message_within_its_bounds_and_overtaken_ones_are_not_delivered():
    net = InMemoryNetwork("t", 2, latency_ticks=2, jitter_ticks=4, seed=3)
    a, b = net.endpoint(0), net.endpoint(1)
    delivered: dict[int, int] = {}  # seq -> tick first heard
    for tick in range(400):
        a.publish(env(0, tick + 1, tick / 60, (0.0, 0.0)))
        for m in b.heard((0.0, 0.0), tick / 60):
            delivered.setdefault(m.seq, tick)
        net.step()
    delays = [t - (seq - 1) for seq, t in delivered.items()]
    assert min(delays) >= 2 and max(delays) <= 6, (min(delays), max(delays))
    assert len(set(delays)) >= 3  # the delay varies: jitter, not a fixed latency
    seqs = sorted(delivered)
    # Newer messages overtake older ones, which are then never delivered.
    assert len(seqs) < 400 and seqs == sorted(delivered, key=delivered.get)


def test_jitter_must_not_be_negative():
    import pytest

    with pytest.raises(ValueError, match="jitter_ticks"):
        InMemoryNetwork("t", 2, jitter_ticks=-1)
