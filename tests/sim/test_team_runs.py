"""Integration tests in real pybullet: teams driven by the agents through the sim HAL."""

import math

import numpy as np
import pytest

from sim_harness.episode.metrics import compute_metrics
from sim_harness.episode.record import load_record
from sim_harness.episode.run import run_team
from sim_harness.episode.spec import RunSpec


def run(tmp_path, arena, **kw):
    result = run_team(RunSpec(arena=arena, out_dir=tmp_path, plot=False, **kw))
    return result, load_record(tmp_path / "record.mcap")


def test_team_drives_straight_to_a_visible_goal(tmp_path, make_arena):
    r, rec = run(tmp_path, make_arena(goal=(12.0, 5.0)))
    assert r["reached"]
    assert r["collisions"] == {"major": 0, "minor": 0}
    ys = np.array([p["y_m"] for p in rec["/payload"]])
    assert np.max(np.abs(ys - 5.0)) < 0.3  # it went straight
    assert r["completion_time_s"] < 10.0 / 0.2  # at least 0.2 m/s on average
    assert r["closest_to_goal_m"] <= 1.0  # the goal radius
    assert r["heading_error_deg"] < 5.0
    assert r["cooperation"] > 0.95
    # Where the wall time went: every part measured, together the whole run.
    parts = r["wall_breakdown_s"]
    assert set(parts) == {"agents", "physics", "collisions", "record", "other"}
    assert all(v >= 0.0 for v in parts.values()), parts
    assert parts["physics"] > 0.0 and parts["agents"] > 0.0 and parts["record"] > 0.0
    assert sum(parts.values()) == pytest.approx(r["wall_time_s"], abs=5e-3)


def test_team_avoids_an_obstacle_on_the_straight_line(tmp_path, make_arena):
    r, rec = run(tmp_path, make_arena(obstacles=[(8.0, 5.05, 0.6)], goal=(14.0, 5.0)))
    assert r["reached"]
    assert r["collisions"]["major"] == 0
    # The result is what the record file says: the metrics recomputed from it agree.
    again = compute_metrics(rec)
    assert again == {k: r[k] for k in again}
    # The payload centre passed the obstacle with room to spare.
    pts = np.array([[p["x_m"], p["y_m"]] for p in rec["/payload"]])
    clearance = np.min(np.hypot(pts[:, 0] - 8.0, pts[:, 1] - 5.05)) - 0.6
    assert clearance > 0.5


def test_only_the_robot_facing_the_obstacle_sees_it_and_the_team_turns(tmp_path, make_arena):
    r, rec = run(tmp_path, make_arena(obstacles=[(7.0, 5.3, 0.5)], goal=(14.0, 5.0)))
    first_seen = {}
    for msg in rec["/robots"]:
        for rob in msg["robots"]:
            if rob["d_obs_m"] is not None:
                first_seen.setdefault(rob["id"], msg["t_s"])
    assert 0 in first_seen  # the front robot
    t0 = first_seen[0]
    # For the first second after the front robot saw it, nobody else did.
    assert all(t > t0 + 1.0 for k, t in first_seen.items() if k != 0)
    # Yet every robot's negotiated heading turned away (right, since it is left of the line).
    k0 = next(i for i, m in enumerate(rec["/robots"]) if m["t_s"] >= t0 + 1.0)
    for rob in rec["/robots"][k0]["robots"]:
        assert rob["theta_social_rad"] < math.radians(-5), rob
    assert r["reached"]
    assert r["collisions"]["major"] == 0


def test_a_failed_robot_is_dragged_and_the_team_still_arrives(tmp_path, make_arena):
    r, rec = run(tmp_path, make_arena(goal=(10.0, 5.0)), robots=3, fail=[1])
    assert r["reached"]
    assert r["failed"] == 1
    failed_rows = [m["robots"][1] for m in rec["/robots"]]
    assert all(row["failed"] and row["theta_social_rad"] is None for row in failed_rows)
    # The failed robot moved with the payload (dragged), though it never drove.
    assert failed_rows[-1]["x_m"] - failed_rows[0]["x_m"] > 6.0
    healthy, _ = run(tmp_path / "h", make_arena(goal=(10.0, 5.0)), robots=3)
    assert r["completion_time_s"] > healthy["completion_time_s"]  # drag slows the team


def test_runs_are_reproducible(tmp_path, make_arena):
    a = make_arena(obstacles=[(8.0, 5.4, 0.5)], goal=(12.0, 5.0))
    r1, rec1 = run(tmp_path / "1", a, seed=3)
    r2, rec2 = run(tmp_path / "2", a, seed=3)
    assert r1["completion_time_s"] == r2["completion_time_s"]
    assert rec1["/payload"][-1] == rec2["/payload"][-1]


def test_time_limit_grows_with_distance(make_arena):
    from sim_harness.episode.spec import default_time_limit_s

    assert default_time_limit_s(40.0) > default_time_limit_s(10.0) >= 40.0 / 0.25


@pytest.mark.parametrize("n", [6, 15])
def test_large_teams_are_built_and_move(tmp_path, make_arena, n):
    r, rec = run(
        tmp_path, make_arena(goal=(12.0, 5.0), size=(18.0, 10.0)), robots=n, max_time_s=8.0
    )
    assert r["robots"] == n and len(rec["/robots"][0]["robots"]) == n
    assert rec["/payload"][-1]["x_m"] > 3.0  # moving toward the goal


@pytest.mark.parametrize(("selection", "connected"), [("nearest", False), ("ring", True)])
def test_ring_selection_connects_a_large_team_in_a_real_run(
    tmp_path, make_arena, selection, connected
):
    """Who actually heard whom, read back from the record of a 9-robot run."""
    import networkx as nx

    from coopnav.core import ControllerConfig

    # Who a robot negotiates with is its controller's choice; its bus picks them.
    cfg = ControllerConfig.model_validate({"negotiation": {"neighbour_selection": selection}})
    _, rec = run(tmp_path, make_arena(goal=(12.0, 5.0)), robots=9, max_time_s=2.0, config=cfg)
    g = nx.DiGraph()
    g.add_nodes_from(range(9))
    for m in rec["/neighbours"][-10:]:
        for h in m["heard"]:
            g.add_edge(h["sender"], h["receiver"])
    assert all(g.in_degree(n) <= 2 for n in g)  # never more than two neighbours
    assert nx.is_strongly_connected(g) is connected


def test_the_controllers_max_neighbours_is_how_many_its_bus_picks(tmp_path, make_arena):
    """negotiation.max_neighbours reaches the bus: with 4, robots of a 9-robot team use
    up to 4 neighbours each (the bus's own default is 2), read back from the record."""
    from coopnav.core import ControllerConfig

    cfg = ControllerConfig.model_validate({"negotiation": {"max_neighbours": 4}})
    _, rec = run(tmp_path, make_arena(goal=(12.0, 5.0)), robots=9, max_time_s=2.0, config=cfg)
    used: dict[int, int] = {}
    for m in rec["/neighbours"][-10:]:
        per: dict[int, int] = {}
        for h in m["heard"]:
            per[h["receiver"]] = per.get(h["receiver"], 0) + 1
        for k, n in per.items():
            used[k] = max(used.get(k, 0), n)
    assert max(used.values()) == 4, used
    assert all(n <= 4 for n in used.values())


def test_a_batch_run_negotiates_as_many_rounds_a_tick_as_configured(tmp_path, make_arena):
    """negotiation.rounds = 3 in an in-process run: each robot publishes three messages a
    tick (its first round, two relays), so the numbers of the messages it hears from a
    neighbour advance by three a tick; the team still drives to the goal."""
    from coopnav.core import ControllerConfig

    cfg = ControllerConfig.model_validate({"negotiation": {"rounds": 3}})
    r, rec = run(tmp_path, make_arena(goal=(12.0, 5.0)), robots=6, config=cfg)
    assert r["reached"] and r["collisions"]["major"] == 0
    steps: set[int] = set()
    last: dict[tuple[int, int], int] = {}
    for m in rec["/neighbours"][5:200]:
        for h in m["heard"]:
            pair = (h["receiver"], h["sender"])
            if pair in last:
                steps.add(h["seq"] - last[pair])
            last[pair] = h["seq"]
    assert steps == {3}, steps


def test_recorded_rows_follow_the_schema_generated_from_the_tick_report(tmp_path, make_arena):
    """/robots and /neighbours rows have exactly the schema's fields, of its types; the
    controller's fields are TickReport's (the schema is generated, not listed by hand)."""
    from coopnav.transport.world_messages import HeardWire, TickReport
    from sim_harness.episode.record import SCHEMAS

    _r, rec = run(tmp_path, make_arena(goal=(12.0, 5.0)), max_time_s=3.0, fail=[2])
    py_types = {
        "number": (float, int),
        "integer": (int,),
        "string": (str,),
        "boolean": (bool,),
        "null": (type(None),),
    }

    def check(rows, props):
        assert rows
        for row in rows:
            assert list(row) == list(props)
            for k, v in row.items():
                kinds = props[k]["type"]
                kinds = kinds if isinstance(kinds, list) else [kinds]
                assert isinstance(v, tuple(t for kind in kinds for t in py_types[kind])), (k, v)

    robot_props = SCHEMAS["/robots"]["properties"]["robots"]["items"]["properties"]
    assert set(TickReport.model_fields) - {"heard"} < set(robot_props)
    rows = [r for step in rec["/robots"] for r in step["robots"]]
    check(rows, robot_props)
    assert any(r["state"] is None for r in rows) and any(r["state"] for r in rows)
    heard_props = SCHEMAS["/neighbours"]["properties"]["heard"]["items"]["properties"]
    assert set(heard_props) == {"receiver", *HeardWire.model_fields}
    check([h for step in rec["/neighbours"] for h in step["heard"]], heard_props)
